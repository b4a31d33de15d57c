"""Scripted verifiers and advisors, registered as backends.

- `fixed`: answers from a fixed list (cycled), for tests of the engine's selection logic. It
  records what it was asked, so tests can check instructions, history and call counts.
- `tabletop_oracle`: scores tabletop reasoning and actions against the simulator's privileged
  state with configurable noise; the advisor names the right object and direction. These stand in
  for the VLM verifiers in tutorials and engine benchmarks on `tabletop`.
"""

from __future__ import annotations

import zlib
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from etts.config import knob
from etts.envs.tabletop import action_towards, move_phrase, subgoal
from etts.registry import ACTION_VERIFIERS, ADVISORS, REASONING_VERIFIERS
from etts.types import HistoryEntry, JointPair, Observation, Reasoning, Rejected
from etts.verifiers.base import ActionVerifierConfig, AdvisorConfig, ReasoningVerifierConfig

# ------------------------------------------------------------------------------------ fixed


@REASONING_VERIFIERS.register("fixed")
@dataclass
class FixedReasoningVerifierConfig(ReasoningVerifierConfig):
    """S_c taken in turn from `scores` (cycled), one per trace scored; a null entry answers NaN,
    a score the engine records as a failure (no verdict)."""

    scores: list[float | None] = field(default_factory=lambda: [0.9])

    def build(self, **context: Any) -> FixedReasoningVerifier:
        return FixedReasoningVerifier(self.scores)


class FixedReasoningVerifier:
    """Returns the next scores from a cycled list; logs every call as (instruction, n, history)."""

    def __init__(self, scores: Sequence[float | None]) -> None:
        if not scores:
            raise ValueError("fixed verifier needs at least one score")
        self.scores = list(scores)
        self.i = 0
        self.log: list[tuple[str, int, tuple[HistoryEntry, ...]]] = []

    def score(
        self, obs: Observation, instruction: str, reasonings: Sequence[Reasoning], history: Sequence[HistoryEntry]
    ) -> np.ndarray:
        self.log.append((instruction, len(reasonings), tuple(history)))
        out = [self.scores[(self.i + k) % len(self.scores)] for k in range(len(reasonings))]
        self.i += len(reasonings)
        return np.array([np.nan if v is None else v for v in out], dtype=float)


@ACTION_VERIFIERS.register("fixed")
@dataclass
class FixedActionVerifierConfig(ActionVerifierConfig):
    """Raw S_a taken in turn from `scores` (cycled), one per action."""

    scores: list[float] = field(default_factory=lambda: [0.0])

    def build(self, **context: Any) -> FixedActionVerifier:
        return FixedActionVerifier(self.scores)


class FixedActionVerifier:
    """Returns the next raw scores from a cycled list; counts batched calls."""

    def __init__(self, scores: Sequence[float]) -> None:
        if not scores:
            raise ValueError("fixed action verifier needs at least one score")
        self.scores = list(scores)
        self.i = 0
        self.calls = 0

    def score(self, obs: Observation, instruction: str, reasoning: Reasoning | None, actions: np.ndarray) -> np.ndarray:
        self.calls += 1
        out = [self.scores[(self.i + k) % len(self.scores)] for k in range(len(actions))]
        self.i += len(actions)
        return np.asarray(out, dtype=float)


@ADVISORS.register("fixed")
@dataclass
class FixedAdvisorConfig(AdvisorConfig):
    """Feedback text from `template`, formatted with the call number `{n}` (1-based)."""

    template: str = "Focus on the target object and move towards it (feedback {n})."

    def build(self, **context: Any) -> FixedAdvisor:
        return FixedAdvisor(self.template)

    def reads_history(self) -> bool:
        return False


class FixedAdvisor:
    """Returns `template.format(n=call number)`; logs the pairs it was shown (not the history)."""

    uses_history = False

    def __init__(self, template: str) -> None:
        self.template = template
        self.log: list[JointPair] = []

    def feedback(self, rejected: Rejected) -> str:
        self.log.append(rejected.pair)
        return self.template.format(n=len(self.log))


# -------------------------------------------------------------------------- tabletop oracle


def _correct(obs: Observation, reasoning: Reasoning) -> tuple[bool, float]:
    """Whether the trace targets the right objects and subtask, and its target-point error."""
    priv = obs.privileged
    f = reasoning.fields
    kind, target = subgoal(priv, priv["target_block"], priv["target_bowl"])
    right = f.get("target_object") == priv["target_block"] and f.get("kind") == kind
    if kind == "place":
        right = right and f.get("target_bowl") == priv["target_bowl"]
    err = float(np.linalg.norm(np.asarray(f.get("target_point", (9.0, 9.0))) - target))
    return right, err


@REASONING_VERIFIERS.register("tabletop_oracle")
@dataclass
class TabletopReasoningOracleConfig(ReasoningVerifierConfig):
    """P(yes) high for traces that target the right object and subtask, low otherwise.

    Attributes:
        noise: std of Gaussian noise added to P(yes) (a less reliable verifier).
    """

    noise: float = knob(0.05, ge=0.0)
    seed: int = 0

    def build(self, **context: Any) -> TabletopReasoningOracle:
        return TabletopReasoningOracle(self.noise, self.seed)

    def reads_history(self) -> bool:
        return False


def _noise_rng(seed: int, step: int, payload: bytes) -> np.random.Generator:
    """Noise that depends only on what is scored, never on call order (resume- and worker-safe)."""
    return np.random.default_rng([seed, step, zlib.crc32(payload)])


class TabletopReasoningOracle:
    uses_history = False  # the scene shows everything it judges

    def __init__(self, noise: float, seed: int) -> None:
        self.noise = noise
        self.seed = seed

    def score(
        self, obs: Observation, instruction: str, reasonings: Sequence[Reasoning], history: Sequence[HistoryEntry]
    ) -> np.ndarray:
        out = []
        for r in reasonings:
            right, err = _correct(obs, r)
            p = (0.9 - 3.0 * err) if right else 0.1
            rng = _noise_rng(self.seed, obs.step, r.text.encode())
            out.append(p + rng.normal(0.0, self.noise))
        return np.clip(np.asarray(out), 0.01, 0.99)


@ACTION_VERIFIERS.register("tabletop_oracle")
@dataclass
class TabletopActionOracleConfig(ActionVerifierConfig):
    """Raw score = 2 - 4·‖a - expert‖/max_delta + noise (a reward-model-like logit)."""

    noise: float = knob(0.3, ge=0.0)
    seed: int = 1

    def build(self, **context: Any) -> TabletopActionOracle:
        return TabletopActionOracle(self.noise, self.seed)


class TabletopActionOracle:
    def __init__(self, noise: float, seed: int) -> None:
        self.noise = noise
        self.seed = seed

    def score(self, obs: Observation, instruction: str, reasoning: Reasoning | None, actions: np.ndarray) -> np.ndarray:
        priv = obs.privileged
        expert = action_towards(priv, priv["target_block"], priv["target_bowl"])
        d = float(priv["max_delta"])
        acts = np.asarray(actions, dtype=float).reshape(len(actions), -1)
        err = np.linalg.norm(acts[:, :2] - expert[:2], axis=1) / d + 0.5 * (np.sign(acts[:, 2]) != np.sign(expert[2]))
        rng = _noise_rng(self.seed, obs.step, np.ascontiguousarray(acts, dtype=np.float64).tobytes())
        return 2.0 - 4.0 * err + rng.normal(0.0, self.noise, size=len(acts))


@ADVISORS.register("tabletop_oracle")
@dataclass
class TabletopAdvisorOracleConfig(AdvisorConfig):
    """Names the right object and the direction to move, as a VLM supervisor would."""

    def build(self, **context: Any) -> TabletopAdvisorOracle:
        return TabletopAdvisorOracle()

    def reads_history(self) -> bool:
        return False


class TabletopAdvisorOracle:
    uses_history = False

    def feedback(self, rejected: Rejected) -> str:
        obs, pair = rejected.obs, rejected.pair
        priv = obs.privileged
        kind, target = subgoal(priv, priv["target_block"], priv["target_bowl"])
        move = move_phrase(target - np.asarray(priv["gripper"]))
        f = pair.reasoning.fields
        goal = f"{priv['target_block']} block" if kind == "pick" else f"{priv['target_bowl']} bowl"
        wrong = f.get("target_object") if kind == "pick" else f.get("target_bowl")
        if wrong and f"{wrong} {'block' if kind == 'pick' else 'bowl'}" != goal:
            return f"The robot is heading for the wrong object. The target is the {goal}. It should {move}."
        return f"The plan is right but the motion is imprecise. Aim exactly at the {goal} and {move}."
