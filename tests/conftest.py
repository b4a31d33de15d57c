"""Shared test doubles: a synthetic reasoning policy that records every prompt it is given."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # LIBERO renders offscreen on the CPU (Mesa EGL)

from dataclasses import dataclass, field

import numpy as np
import pytest

from etts.types import Observation, Prompt, Reasoning


@dataclass
class RecordingPolicy:
    """A ReasoningPolicy whose traces are numbered ("r0", "r1", ...) and whose actions are random.

    `prompts` records the Prompt of every `sample_reasoning` call, in order.
    """

    action_dim: int = 4
    reasoning_format: str = "text"
    prompts: list[Prompt] = field(default_factory=list)
    action_prompts: list[Prompt] = field(default_factory=list)
    n_traces: int = 0
    resets: int = 0

    def reset(self) -> None:
        self.resets += 1

    def sample_reasoning(self, obs: Observation, prompt: Prompt, n: int, rng: np.random.Generator) -> list[Reasoning]:
        self.prompts.append(prompt)
        out = [Reasoning(text=f"r{self.n_traces + k}", fields={"id": self.n_traces + k}) for k in range(n)]
        self.n_traces += n
        return out

    def sample_actions(
        self, obs: Observation, prompt: Prompt, reasoning: Reasoning, n: int, rng: np.random.Generator
    ) -> np.ndarray:
        self.action_prompts.append(prompt)
        a = rng.normal(size=(n, self.action_dim))
        a[:, -1] = np.where(rng.random(n) < 0.5, -1.0, 1.0)
        return a


def make_obs(step: int = 0, instruction: str = "put the red block in the blue bowl") -> Observation:
    return Observation(
        images={"agentview": np.zeros((8, 8, 3), dtype=np.uint8)},
        state=np.zeros(3, dtype=np.float32),
        instruction=instruction,
        step=step,
    )


@pytest.fixture
def torch_one_thread():
    """Tiny models run fastest single-threaded; restores torch's thread count afterwards."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture
def obs() -> Observation:
    return make_obs()
