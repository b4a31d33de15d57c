"""Plan-grounded reasoning verifier and advisor: a judge's language knowledge for the plan.

A reasoning verifier must tell whether a trace's plan is the one the instruction asks for. A 7B VLM
judge reads a paraphrase zero-shot; the embedded tiny VLMs, trained from scratch, cannot (held-out
AUROC 0.61 on plan swaps, docs/experiments/goal-paraphrase-gate.md). These wrappers give any
verifier or advisor that knowledge from a plan-grounding model (`etts.models.plan_grounding`,
trained by `etts train plan-grounding` on paraphrases the policy never saw):

- `verifier: {type: plan_grounded, base: {...}, model: DIR}` scores a trace
  S_c = S_base × (P(plan of the trace | instruction) / max_plan P(plan | instruction))^power: a trace
  with the most likely plan keeps the base's score, one with another plan loses in proportion to
  how much less likely its plan is (`normalize: none` multiplies by the probability itself;
  `base: {type: none}`: the plan factor alone);
- `advisor: {type: plan_grounded, base: {...}, model: DIR}` writes the base advisor's critique with
  its plan sentence replaced: "The plan should be: X; not: Y." when the most likely plan X (at
  least `min_confidence`) is not the rejected trace's plan Y, none otherwise. An embedded policy
  with `feedback_steering: constrain` then fixes X in its next batch;
- `action_verifier: {type: plan_grounded, base: {...}, model: DIR}` asks the base action verifier
  about the canonical instruction of the most likely plan instead of the instruction itself, so a
  verifier trained on canonical instructions judges actions in its own distribution.

All read the instruction and the trace's text only: no privileged state.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from etts.config import knob
from etts.models.critique import plan_sentence, same_plan
from etts.models.plan_grounding import Grounding, load_grounding
from etts.protocols import ActionVerifier, FeedbackAdvisor, ReasoningVerifier
from etts.registry import ACTION_VERIFIERS, ADVISORS, REASONING_VERIFIERS
from etts.types import HistoryEntry, Observation, Reasoning, Rejected, Scores
from etts.verifiers.base import ActionVerifierConfig, AdvisorConfig, ReasoningVerifierConfig
from etts.verifiers.none import NoActionVerifier, NoAdvisor, NoReasoningVerifier

_PLAN_SENTENCE = re.compile(r"The plan should be: [^.]*\.\s*")


class _Wrapper:
    """Forwards what the engine asks a component (`uses_history`, `sends_history_images`, ...) to the base."""

    base: Any

    def __getattr__(self, name: str) -> Any:
        if name == "base" or self.base is None:
            raise AttributeError(name)
        return getattr(self.base, name)


class PlanGroundedVerifier(_Wrapper):
    def __init__(self, config: PlanGroundedVerifierConfig, base: ReasoningVerifier | None, grounding: Grounding) -> None:
        self.config, self.base, self.grounding = config, base, grounding

    @property
    def uses_history(self) -> bool:
        """Whether the base verifier reads H_t (the plan factor does not; False without a base)."""
        return bool(getattr(self.base, "uses_history", True)) if self.base is not None else False

    def plan_factor(self, instruction: str, reasoning: Reasoning) -> float:
        """(P(plan | instruction) / max P)^power (`normalize: none`: P^power); `unknown_plan` for a
        plan the model does not know, 1 for a trace without a plan (nothing to ground)."""
        plan = reasoning.fields.get("plan")
        if not plan:
            return 1.0
        p = self.grounding.prob_of(instruction, str(plan))
        if p is None:
            return self.config.unknown_plan
        if self.config.normalize == "max":
            p /= self.grounding.best(instruction)[1]
        return float(p) ** self.config.power

    def score(
        self, obs: Observation, instruction: str, reasonings: Sequence[Reasoning], history: Sequence[HistoryEntry]
    ) -> Scores:
        """The base's scores times each trace's plan factor; the base's failures stay failures."""
        n = len(reasonings)
        if self.base is None:
            base = Scores.all_ok(np.ones(n))
        else:
            got = self.base.score(obs, instruction, reasonings, history)
            base = got if isinstance(got, Scores) else Scores.all_ok(np.asarray(got, dtype=np.float64))
        factor = np.array([self.plan_factor(instruction, r) for r in reasonings], dtype=np.float64)
        values = np.where(base.ok, np.asarray(base.values, dtype=np.float64) * factor, np.asarray(base.values, dtype=np.float64))
        return Scores(np.clip(values, 0.0, 1.0), np.asarray(base.ok, dtype=bool), tuple(base.notes))


@REASONING_VERIFIERS.register("plan_grounded")
@dataclass
class PlanGroundedVerifierConfig(ReasoningVerifierConfig):
    """A reasoning verifier whose score is multiplied by P(the trace's plan | instruction).

    Attributes:
        base: the verifier of everything else (subtask, move, points...); `{type: none}`: the plan
            factor alone.
        model: the plan-grounding model (a folder written by `etts train plan-grounding`).
        normalize: `max` divides P(plan) by the most likely plan's probability (the likely plan
            keeps the base's score, so η keeps its meaning); `none` uses P(plan) itself.
        power: exponent of the plan factor (0 switches it off).
        unknown_plan: the factor of a plan the model does not know.
    """

    base: ReasoningVerifierConfig = field(default_factory=NoReasoningVerifier)
    model: str = knob("", doc="folder written by `etts train plan-grounding`")
    normalize: Literal["max", "none"] = knob("max", doc="max: P(plan) / max P; none: P(plan)")
    power: float = knob(1.0, ge=0, doc="exponent of the plan factor")
    unknown_plan: float = knob(0.0, ge=0, le=1, doc="factor of a plan the model does not know")

    def build(self, **context: Any) -> PlanGroundedVerifier:
        return PlanGroundedVerifier(self, self.base.build(**context), load_grounding(self.model, "verifier.model"))

    def reads_history(self) -> bool:
        return self.base.reads_history()


class PlanGroundedAdvisor(_Wrapper):
    def __init__(self, config: PlanGroundedAdvisorConfig, base: FeedbackAdvisor | None, grounding: Grounding) -> None:
        self.config, self.base, self.grounding = config, base, grounding

    @property
    def uses_history(self) -> bool:
        """Whether the base advisor's prompt shows H_t (False without a base)."""
        return bool(getattr(self.base, "uses_history", True)) if self.base is not None else False

    def plan_sentence(self, instruction: str, reasoning: Reasoning) -> str:
        """"The plan should be: X; not: Y." or "" (the trace's plan is the likely one, the model is
        unsure, or the trace has no plan)."""
        got = reasoning.fields.get("plan")
        plan, p = self.grounding.best(instruction)
        if not got or p < self.config.min_confidence or same_plan(got, plan):
            return ""
        return plan_sentence(plan, str(got))

    def feedback(self, rejected: Rejected) -> str | None:
        """The base's critique without its own plan sentence, after the grounded one. Without a
        base, None when there is no plan to state ("nothing to add": not an unusable answer)."""
        sentence = self.plan_sentence(rejected.instruction, rejected.pair.reasoning)
        if self.base is None:
            return sentence or None
        text = _PLAN_SENTENCE.sub("", self.base.feedback(rejected) or "")
        return " ".join(s for s in (sentence, text.strip()) if s)


@ADVISORS.register("plan_grounded")
@dataclass
class PlanGroundedAdvisorConfig(AdvisorConfig):
    """An advisor whose critique states the plan a plan-grounding model reads in the instruction.

    Attributes:
        base: the advisor of everything else (subtask, move); `{type: none}`: the plan sentence alone.
        model: the plan-grounding model (a folder written by `etts train plan-grounding`).
        min_confidence: state a plan only when its probability is at least this.
    """

    base: AdvisorConfig = field(default_factory=NoAdvisor)
    model: str = knob("", doc="folder written by `etts train plan-grounding`")
    min_confidence: float = knob(0.5, ge=0, le=1, doc="state the likely plan only above this probability")

    def build(self, **context: Any) -> PlanGroundedAdvisor:
        return PlanGroundedAdvisor(self, self.base.build(**context), load_grounding(self.model, "advisor.model"))

    def reads_history(self) -> bool:
        return self.base.reads_history()


class PlanGroundedActionVerifier(_Wrapper):
    def __init__(self, config: PlanGroundedActionVerifierConfig, base: ActionVerifier, grounding: Grounding) -> None:
        self.config, self.base, self.grounding = config, base, grounding

    def grounded(self, instruction: str) -> str:
        """The canonical instruction of the most likely plan (`instruction` itself when the model is
        unsure or knows no canonical instruction)."""
        return self.grounding.grounded(instruction, self.config.min_confidence)

    def score(self, obs: Observation, instruction: str, reasoning: Reasoning | None, actions: np.ndarray) -> Any:
        """The base's scores, asked about the grounded instruction."""
        return self.base.score(obs, self.grounded(instruction), reasoning, actions)


@ACTION_VERIFIERS.register("plan_grounded")
@dataclass
class PlanGroundedActionVerifierConfig(ActionVerifierConfig):
    """An action verifier asked about the canonical instruction of the plan a plan-grounding model
    reads in the instruction.

    Attributes:
        base: the action verifier (`{type: none}`: no action verifier).
        model: the plan-grounding model (a folder written by `etts train plan-grounding`).
        min_confidence: below this probability of the most likely plan the instruction is kept.
    """

    base: ActionVerifierConfig = field(default_factory=NoActionVerifier)
    model: str = knob("", doc="folder written by `etts train plan-grounding`")
    min_confidence: float = knob(0.0, ge=0, le=1, doc="keep the instruction below this plan probability")

    def build(self, **context: Any) -> PlanGroundedActionVerifier | None:
        base = self.base.build(**context)
        if base is None:
            return None
        return PlanGroundedActionVerifier(self, base, load_grounding(self.model, "action_verifier.model"))
