"""`simpler_expert`: the scripted pick-and-place expert on SimplerEnv's WidowX tasks.

A scripted component, not a model: it reads the simulator's privileged state (the env `simpler`
puts the TCP's and both objects' poses there) and follows `etts.envs.simpler.expert`'s phases. Its
reasoning names the plan and the phase; every sample of a step is the same action, plus
`action_noise` when set, so strategies have something to choose between.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from etts.config import knob
from etts.envs.simpler.expert import MOTIONS, PickPlaceExpert
from etts.policies.base import PolicyConfig
from etts.registry import POLICIES
from etts.types import Observation, Prompt, Reasoning

SUBTASKS = {
    "reach": "move above the {src}", "descend": "lower onto the {src}", "close": "grasp the {src}",
    "lift": "lift the {src}", "carry": "carry the {src} above the {tgt}", "lower": "lower the {src} onto the {tgt}",
    "release": "release the {src}",
}
OBJECTS = {
    "widowx_spoon_on_towel": ("spoon", "towel"), "widowx_carrot_on_plate": ("carrot", "plate"),
    "widowx_stack_cube": ("green block", "yellow block"), "widowx_put_eggplant_in_basket": ("eggplant", "basket"),
}


@POLICIES.register("simpler_expert")
@dataclass
class SimplerExpertConfig(PolicyConfig):
    """The scripted pick-and-place expert on SimplerEnv's WidowX tasks (reads privileged state).

    Attributes:
        action_noise: std (metres) of Gaussian noise added to each sampled action's xyz deltas.
    """

    action_noise: float = knob(0.0, ge=0.0, le=0.05, doc="std of the xyz noise per sampled action (m)")

    def build(self, **context: Any) -> SimplerExpertPolicy:
        return SimplerExpertPolicy(self)


class SimplerExpertPolicy:
    """Implements `etts.protocols.ReasoningPolicy` from the env's privileged state."""

    reasoning_format = "text"
    action_dim = 7
    gripper_range = (0.0, 1.0)  # Bridge format: 0 close, 1 open

    def __init__(self, config: SimplerExpertConfig) -> None:
        self.config = config
        self.reset()

    def reset(self) -> None:
        self._expert: PickPlaceExpert | None = None
        self._step = -1
        self._action = np.zeros(7)

    def _advance(self, obs: Observation) -> tuple[np.ndarray, str]:
        """The expert's action at `obs`, computed once per control step (samples share it)."""
        task = obs.privileged.get("task")
        if task not in MOTIONS:
            raise ValueError(f"simpler_expert needs the env `simpler` (privileged task {task!r})")
        if self._expert is None or obs.step < self._step:
            self._expert, self._step = PickPlaceExpert(MOTIONS[task]), -1
        if obs.step != self._step:
            self._action, self._step = self._expert.act(obs.privileged), obs.step
        return self._action, self._expert.phase

    def sample_reasoning(self, obs: Observation, prompt: Prompt, n: int, rng: np.random.Generator) -> list[Reasoning]:
        _, phase = self._advance(obs)
        src, tgt = OBJECTS[str(obs.privileged["task"])]
        text = f"PLAN: pick up the {src}, place it on the {tgt}. SUBTASK: {SUBTASKS[phase].format(src=src, tgt=tgt)}."
        return [Reasoning(text=text, format="text", fields={"phase": phase})] * n

    def sample_actions(self, obs: Observation, prompt: Prompt, reasoning: Reasoning, n: int,
                       rng: np.random.Generator) -> np.ndarray:
        action, _ = self._advance(obs)
        out = np.repeat(action[None], n, axis=0)
        if self.config.action_noise > 0:
            out[:, :3] += rng.normal(0.0, self.config.action_noise, (n, 3))
        return out
