"""`instruction_grounded`: any policy, handed a judge's reading of its instruction before it acts.

The knowledge-matched baseline: what a judge's language knowledge is worth when it is handed to
the policy directly instead of through verification and feedback, and the policy E-TTS composed
with grounding runs over. Every prompt's instruction is replaced by the canonical instruction of
the most likely plan (`model:` a trained plan judge, `etts.models.plan_grounding`, or the zero-shot
one, `etts.models.sentence_grounding`; the instruction is kept below `min_confidence`); feedback,
sampling and everything else are the base policy's.

    policy: {type: instruction_grounded, model: DIR, base: {type: embedded_ecot, checkpoint: ...}}
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from etts.config import knob
from etts.models.plan_grounding import Grounding, load_grounding
from etts.policies.base import PolicyConfig
from etts.policies.embedded import EmbeddedECoTConfig
from etts.protocols import ReasoningPolicy
from etts.registry import POLICIES
from etts.types import Observation, Prompt, Reasoning


class InstructionGroundedPolicy:
    """The base policy with each prompt's instruction grounded (other attributes forwarded)."""

    def __init__(self, base: ReasoningPolicy, grounding: Grounding, min_confidence: float) -> None:
        self.base, self.grounding, self.min_confidence = base, grounding, min_confidence

    def __getattr__(self, name: str) -> Any:
        if name == "base":
            raise AttributeError(name)
        return getattr(self.base, name)

    def grounded(self, instruction: str) -> str:
        """The canonical instruction for `instruction` (itself when unsure or unknown)."""
        return self.grounding.grounded(instruction, self.min_confidence)

    def _prompt(self, prompt: Prompt) -> Prompt:
        return replace(prompt, instruction=self.grounded(prompt.instruction))

    def reset(self) -> None:
        self.base.reset()

    def sample_reasoning(self, obs: Observation, prompt: Prompt, n: int, rng: np.random.Generator) -> list[Reasoning]:
        return self.base.sample_reasoning(obs, self._prompt(prompt), n, rng)

    def sample_actions(self, obs: Observation, prompt: Prompt, reasoning: Reasoning, n: int,
                       rng: np.random.Generator) -> np.ndarray:
        return self.base.sample_actions(obs, self._prompt(prompt), reasoning, n, rng)


@POLICIES.register("instruction_grounded")
@dataclass
class InstructionGroundedConfig(PolicyConfig):
    """The base policy reading the canonical instruction of the plan a plan-grounding model finds.

    Attributes:
        base: the policy that acts.
        model: the plan-grounding model (a folder written by `etts train plan-grounding`).
        min_confidence: below this probability of the most likely plan the instruction is kept.
    """

    base: PolicyConfig = field(default_factory=EmbeddedECoTConfig)
    model: str = knob("", doc="folder written by `etts train plan-grounding`")
    min_confidence: float = knob(0.0, ge=0, le=1, doc="keep the instruction below this plan probability")

    def build(self, **context: Any) -> InstructionGroundedPolicy:
        grounding = load_grounding(self.model, "policy.model")
        if not any(grounding.instructions):
            raise ValueError(f"policy.model: {self.model} has no canonical instructions (retrain it with `etts train plan-grounding`)")
        return InstructionGroundedPolicy(self.base.build(**context), grounding, self.min_confidence)
