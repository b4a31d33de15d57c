"""Typed records passed between the layers of etts.

Everything here is a frozen dataclass holding numpy arrays or plain Python values, so that records
can be stored, compared and serialised without knowing which model produced them.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

SelectionMode = Literal["greedy", "explore", "fallback", "base"]
"""How the executed pair was chosen: accepted argmax, ε-exploration, argmax over batch-bests, or a
single base-policy sample (between decision steps and for the `base` strategy)."""


@dataclass(frozen=True)
class CameraModel:
    """Pinhole camera: world points project to pixels of the *upright* image.

    Attributes:
        intrinsics: 3x3 matrix K.
        extrinsics: 4x4 world-to-camera transform.
        depth: optional HxW depth image in metres.
    """

    intrinsics: np.ndarray
    extrinsics: np.ndarray
    depth: np.ndarray | None = None

    def project(self, points: np.ndarray) -> np.ndarray:
        """Projects world points (..., 3) to pixel coordinates (..., 2) as (x right, y down)."""
        pts = np.asarray(points, dtype=np.float64)
        homo = np.concatenate([pts, np.ones((*pts.shape[:-1], 1))], axis=-1)
        cam = homo @ self.extrinsics.T
        uvw = cam[..., :3] @ self.intrinsics.T
        return uvw[..., :2] / uvw[..., 2:3]


@dataclass(frozen=True)
class Observation:
    """What a policy sees at one control step.

    Attributes:
        images: camera name -> HxWx3 uint8 RGB image, upright (row 0 is the top of the scene).
        state: proprioceptive state vector (float32).
        instruction: the task instruction in natural language.
        step: control step index since the episode reset.
        cameras: optional camera models, by the same names as `images`.
        privileged: simulator ground truth (object poses, the expert's target). Only scripted
            components and data synthesis may read it; real models never see it.
    """

    images: Mapping[str, np.ndarray]
    state: np.ndarray
    instruction: str
    step: int = 0
    cameras: Mapping[str, CameraModel] = field(default_factory=dict)
    privileged: Mapping[str, Any] = field(default_factory=dict)

    @property
    def image(self) -> np.ndarray:
        """The primary (first) camera image."""
        return next(iter(self.images.values()))


@dataclass(frozen=True)
class Prompt:
    """The instruction a policy is conditioned on, plus feedback from a rejected batch.

    E-TTS forms I' = Concat(I, F): the original instruction and the *latest* feedback only. Each
    policy renders this in its own feedback prompt format (see `reasoning/`); `text()` is the
    generic rendering.
    """

    instruction: str
    feedback: str | None = None
    previous_reasoning: str | None = None

    def text(self) -> str:
        """Generic Concat(I, F) rendering for policies without a dedicated feedback template."""
        if not self.feedback:
            return self.instruction
        parts = [self.instruction]
        if self.previous_reasoning:
            parts.append(f"Previous reasoning: {self.previous_reasoning}")
        parts.append(f"Supervisor feedback: {self.feedback}")
        return "\n".join(parts)


@dataclass(frozen=True)
class Reasoning:
    """One sampled reasoning trace c.

    Attributes:
        text: the raw text as generated (kept even when it does not parse).
        format: reasoning format name (`ecot`, `molmoact`, `er1`, `text`, `tabletop`).
        fields: parsed fields (format-specific: subtask, boxes, points, target...).
        complete: False when the text is truncated or malformed; such traces are still scored.
        missing: names of fields the parser expected but did not find.
        logprob: sum log-probability of the trace under the policy, when known.
    """

    text: str
    format: str = "text"
    fields: Mapping[str, Any] = field(default_factory=dict)
    complete: bool = True
    missing: tuple[str, ...] = ()
    logprob: float | None = None


@dataclass(frozen=True)
class JointPair:
    """A reasoning-action pair J = (c_i, a_ij) from batch i (1-based), action index j (0-based)."""

    reasoning: Reasoning
    action: np.ndarray
    batch: int
    index: int


@dataclass(frozen=True)
class Candidate:
    """A scored joint pair.

    Attributes:
        pair: the reasoning-action pair.
        s_c: reasoning-verifier score S_c in [0, 1] (None when the strategy does not use it).
        s_a: raw action-verifier score S_a (None when not used).
        s_a_hat: normalised action score Ŝ_a (None when not used).
        score: the score the strategy selected on (S = S_c · Ŝ_a for etts).
        failures: component (`reasoning_verifier`, `action_verifier`) -> a short note, for each
            score of this candidate that is a failure (an unparsable answer, a backend error, a
            non-finite value) rather than a verdict; such a score is the failure value (S_c = 0,
            S_a = -inf) and selection treats it as the worst.
    """

    pair: JointPair
    s_c: float | None
    s_a: float | None
    s_a_hat: float | None
    score: float
    failures: Mapping[str, str] = field(default_factory=dict)

    @property
    def s_c_ok(self) -> bool:
        """False when S_c is a failure, not a verdict."""
        return "reasoning_verifier" not in self.failures

    @property
    def s_a_ok(self) -> bool:
        """False when S_a is a failure, not a verdict."""
        return "action_verifier" not in self.failures


@dataclass(frozen=True)
class Scores:
    """A verifier's scores with a per-item ok flag: what `score` may return instead of an array.

    Attributes:
        values: one score per item (the failure value where not ok).
        ok: one flag per item; False when the value is a failure (no verdict), not a score.
        notes: one short note per item, why it is not ok ("" where ok).
    """

    values: np.ndarray
    ok: np.ndarray
    notes: tuple[str, ...]

    def __array__(self, dtype: Any = None, copy: Any = None) -> np.ndarray:
        """`np.asarray(scores)` is the values, so callers that only want numbers need not unwrap."""
        return np.asarray(self.values, dtype=dtype)

    def __len__(self) -> int:
        return len(self.values)

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(self.values.shape)

    @classmethod
    def all_ok(cls, values: Any) -> Scores:
        v = np.asarray(values, dtype=np.float64)
        return cls(v, np.ones(v.shape, dtype=bool), ("",) * len(v))

    @classmethod
    def failed(cls, n: int, note: str, value: float = 0.0) -> Scores:
        """`n` failures with the same note (a whole batch lost to a backend error)."""
        return cls(np.full(n, value, dtype=np.float64), np.zeros(n, dtype=bool), (note,) * n)


@dataclass(frozen=True)
class FeedbackRecord:
    """Feedback generated after batch `batch` was rejected.

    Attributes:
        batch: the rejected batch (1-based).
        text: the cleaned feedback used for the next batch, or None when the generation was
            empty or unusable (then the next batch is sampled with the plain instruction).
        raw: the advisor's raw output, kept for diagnostics.
    """

    batch: int
    text: str | None
    raw: str


@dataclass(frozen=True)
class Decision:
    """What a strategy decided at one step.

    Attributes:
        executed: index into `candidates` of the pair that ran.
        candidates: every scored candidate, in sampling order.
        mode: how `executed` was chosen.
        batches: number of reasoning batches sampled.
        feedback: feedback generated for rejected batches, in order.
    """

    executed: int
    candidates: tuple[Candidate, ...]
    mode: SelectionMode
    batches: int
    feedback: tuple[FeedbackRecord, ...] = ()

    @property
    def pair(self) -> JointPair:
        """The executed pair."""
        return self.candidates[self.executed].pair

    @property
    def action(self) -> np.ndarray:
        """The executed action (or chunk)."""
        return self.pair.action


@dataclass(frozen=True)
class StepRecord:
    """Everything the engine did at one control step, for stores, reports and diagnostics.

    Attributes:
        step: control step index since reset.
        decision: the decision taken.
        is_decision_step: True on verified decision steps (every Δ), False on in-between steps.
        calls: model-call counts by component: `reasoning_samples`, `action_samples`,
            `reasoning_verifier` (traces scored), `action_verifier` (batched calls),
            `action_verifier_items`, `feedback`.
        timings: wall seconds by component (`policy`, `reasoning_verifier`, `action_verifier`,
            `feedback`, `total`); `engine` is the time spent outside model calls.
        instruction: the original instruction.
    """

    step: int
    decision: Decision
    is_decision_step: bool
    calls: Mapping[str, int]
    timings: Mapping[str, float]
    instruction: str

    @property
    def mode(self) -> SelectionMode:
        return self.decision.mode


@dataclass(frozen=True)
class HistoryEntry:
    """One executed pair with the observation it was chosen at (an element of H_t)."""

    pair: JointPair
    observation: Observation
    step: int


@dataclass(frozen=True)
class Rejected:
    """What a feedback advisor is asked about: the best pair of a rejected batch, the
    f(H_t, J*, O_t, I) of Algorithm 1.

    Attributes:
        obs: O_t, the observation the batch was sampled at.
        instruction: I, the original instruction.
        pair: J*, the batch's best pair.
        score: its joint score S.
        action_score: its raw S_a (None without an action verifier).
        history: H_t, the executed pairs of the window, oldest first.
    """

    obs: Observation
    instruction: str
    pair: JointPair
    score: float
    action_score: float | None = None
    history: Sequence[HistoryEntry] = ()


@dataclass(frozen=True)
class StepResult:
    """What an environment returns from `step`."""

    observation: Observation
    reward: float
    done: bool
    success: bool
    info: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class TaskSpec:
    """A task an environment can reset to.

    Attributes:
        name: unique task name within the env (e.g. `libero_object/3`).
        instruction: natural-language instruction.
        max_steps: episode step limit.
        num_episodes: number of distinct initial states available (None = unlimited, seeded).
        info: JSON-able task metadata stored with each of its episodes (LIBERO-Plus: the
            perturbation's category, level and parameters); empty for most envs.
    """

    name: str
    instruction: str
    max_steps: int
    num_episodes: int | None = None
    info: Mapping[str, Any] = field(default_factory=dict, compare=False)
