"""Typed rows of a run record: what `etts.eval.store.reader.read_run` returns for the results store.

One type per thing the store holds: an arm (`ArmRow`), an episode (`EpisodeRow`), a control step
with its decision (`StepRow`), and within a step its reasoning traces (`ReasoningRow`), scored
candidates (`CandidateRow`) and feedback (`FeedbackRow`). `StepRow.from_record` is the one place
that knows the JSON layout of a step record (`etts.eval.store.records.record_dict`), including the
fields older stores lack (they read as their defaults: an old store's scores are all ok).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from etts.eval.store.results import EpisodeKey


@dataclass(frozen=True)
class ArmRow:
    """One arm: its resolved config and report metadata (`group`, `family`, `sweep`)."""

    name: str
    config: Mapping[str, Any]
    meta: Mapping[str, Any] = field(default_factory=dict)
    config_hash: str | None = None

    @property
    def group(self) -> str:
        return str(self.meta.get("group", "method"))

    @property
    def family(self) -> str:
        return str(self.meta.get("family", self.name))

    @property
    def sweep(self) -> dict[str, Any]:
        return dict(self.meta.get("sweep", {}))

    @property
    def strategy(self) -> Mapping[str, Any]:
        return self.config.get("strategy", {}) or {}


@dataclass(frozen=True)
class EpisodeRow:
    """One episode (status `ok`, or `error` with its traceback in `error`)."""

    arm: str
    task: str
    episode: int
    seed: int
    success: bool
    steps: int = 0
    status: str = "ok"
    wall_s: float = 0.0
    decisions: int = 0
    calls: Mapping[str, int] = field(default_factory=dict)
    error: str | None = None
    instruction: str = ""
    video: str | None = None  # relative to the run directory
    info: Mapping[str, Any] = field(default_factory=dict)  # the task's `TaskSpec.info` (LIBERO-Plus category...)

    @property
    def key(self) -> EpisodeKey:
        return EpisodeKey(self.arm, self.task, self.episode, self.seed)

    @property
    def ok(self) -> bool:
        """Finished without an error (a failed task is still ok)."""
        return self.status == "ok"


@dataclass(frozen=True)
class ReasoningRow:
    """One distinct reasoning trace of a step, with its S_c and (where known) ground-truth label."""

    text: str
    format: str = "text"
    complete: bool = True
    s_c: float | None = None
    label: bool | None = None


@dataclass(frozen=True)
class CandidateRow:
    """One scored candidate; its trace is `StepRow.reasonings[reasoning_id]`.

    `s_c_ok` / `s_a_ok` are False when that score is a verifier failure (no verdict: an
    unparsable answer, a backend error, a non-finite value), with the reason in the note.
    """

    batch: int
    index: int
    reasoning_id: int | None = None
    action: Any = None
    s_c: float | None = None
    s_a: float | None = None
    s_a_hat: float | None = None
    score: float | None = None
    s_c_ok: bool = True
    s_a_ok: bool = True
    s_c_note: str = ""
    s_a_note: str = ""
    reasoning: str = ""  # the text, in records that kept it per candidate


@dataclass(frozen=True)
class FeedbackRow:
    """Feedback written after batch `batch`; `text` None: the advisor's output was unusable."""

    batch: int
    text: str | None
    raw: str = ""

    @property
    def ok(self) -> bool:
        return self.text is not None


def _fields(cls: type, data: Mapping[str, Any]) -> dict[str, Any]:
    names = cls.__dataclass_fields__  # type: ignore[attr-defined]
    return {k: v for k, v in data.items() if k in names}


@dataclass(frozen=True)
class StepRow:
    """One control step of an episode and the decision taken at it."""

    arm: str
    task: str
    episode: int
    seed: int
    step: int
    is_decision: bool
    mode: str
    executed: int = 0
    batches: int = 1
    reasonings: tuple[ReasoningRow, ...] = ()
    candidates: tuple[CandidateRow, ...] = ()
    feedback: tuple[FeedbackRow, ...] = ()
    calls: Mapping[str, int] = field(default_factory=dict)
    timings: Mapping[str, float] = field(default_factory=dict)

    @classmethod
    def from_record(cls, record: Mapping[str, Any], arm: str = "", task: str = "", episode: int = 0,
                    seed: int = 0) -> StepRow:
        """A row from a step record's JSON data (`etts.eval.store.records.record_dict`)."""
        return cls(
            arm=arm, task=task, episode=int(episode), seed=int(seed), step=int(record.get("step", 0)),
            is_decision=bool(record.get("is_decision_step", False)), mode=str(record.get("mode", "base")),
            executed=int(record.get("executed", 0)), batches=int(record.get("batches", 1)),
            reasonings=tuple(ReasoningRow(**_fields(ReasoningRow, r)) for r in record.get("reasonings", [])),
            candidates=tuple(CandidateRow(**_fields(CandidateRow, c)) for c in record.get("candidates", [])),
            feedback=tuple(FeedbackRow(int(f["batch"]), f.get("text"), f.get("raw", "")) for f in record.get("feedback", [])),
            calls=dict(record.get("calls", {})), timings=dict(record.get("timings", {})),
        )

    @property
    def key(self) -> EpisodeKey:
        return EpisodeKey(self.arm, self.task, self.episode, self.seed)

    @property
    def executed_candidate(self) -> CandidateRow | None:
        return self.candidates[self.executed] if self.candidates else None

    def reasoning_text(self, index: int) -> str:
        """The reasoning text of candidate `index`."""
        c = self.candidates[index]
        if c.reasoning_id is not None and c.reasoning_id < len(self.reasonings):
            return self.reasonings[c.reasoning_id].text
        return c.reasoning

    def failures(self) -> dict[str, int]:
        """Verifier failures of this step per component: reasoning traces whose S_c failed,
        candidates whose S_a failed, feedback that was unusable."""
        traces = {(c.batch, c.reasoning_id) for c in self.candidates if not c.s_c_ok}
        return {"reasoning_verifier": len(traces), "action_verifier": sum(not c.s_a_ok for c in self.candidates),
                "feedback": sum(not f.ok for f in self.feedback)}


@dataclass(frozen=True)
class StepStat:
    """The cheap part of a step row (no candidates): for latency and call counts."""

    is_decision: bool
    total_s: float
    calls: Mapping[str, int] = field(default_factory=dict)
    timings: Mapping[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class ExecutedScore:
    """S_c, Ŝ_a and S of the executed pair of one decision step, with its episode's outcome."""

    arm: str
    task: str
    episode: int
    step: int
    success: bool
    s_c: float | None
    s_a_hat: float | None
    score: float | None


@dataclass(frozen=True)
class LabelledScore:
    """The S_c of one scored reasoning trace with its ground-truth label."""

    arm: str
    s_c: float
    label: bool
