"""The paper's "representative batches" table, from the results store.

For chosen decisions of every E-TTS arm (by default its first fallback, its first accept after
more than one batch and its first exploration, preferring episodes with a recorded video so that
the frame can be shown), one row per sampled batch: the trace's S_c, the batch-best action's S_a
and Ŝ_a, the joint score S, whether it passed η, what happened, and the feedback written after
it — the columns of the paper's table (appendix, "Representative batches showing CoT scores,
action rewards, joint scores, and two-line feedback summaries").
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from etts.eval.report.tables import Table
from etts.eval.store.reader import Run, read_run
from etts.eval.store.rows import StepRow

HEADERS = ["Step-Batch", "S_c (reasoning)", "best action S_a", "Ŝ_a", "joint S", "passed η", "outcome", "feedback"]

#: (label, selection mode, least batches) of the decisions picked per arm, in order.
PICKS = (
    ("first fallback", "fallback", 1),
    ("first multi-batch accept", "greedy", 2),
    ("first exploration", "explore", 1),
)


@dataclass
class BatchTable:
    """One decision's batch table, and its frame (an RGB array) when the episode has a video."""

    arm: str
    label: str
    caption: str
    table: Table
    frame: np.ndarray | None = None
    slug: str = ""


def _f(x: Any) -> str:
    return "–" if x is None else f"{float(x):.4f}"


def batch_rows(record: StepRow, threshold: float, joint: bool = True) -> list[list[str]]:
    """One row per batch of a decision step."""
    cands = record.candidates
    feedback = {f.batch: f for f in record.feedback}
    executed = cands[record.executed]
    rows = []
    for b in sorted({c.batch for c in cands}):
        idx = [k for k, c in enumerate(cands) if c.batch == b]
        best = max(idx, key=lambda k: (cands[k].score if cands[k].score is not None else -np.inf, -k))
        c = cands[best]
        gate = c.score if joint else c.s_c
        passed = gate is not None and float(gate) > threshold
        if executed.batch == b:
            outcome = {"greedy": "accepted", "explore": "explored: random pair executed",
                       "fallback": "executed as the best of all batches"}.get(record.mode, record.mode)
        else:
            outcome = "rejected" if not passed else "not executed"
        fb = feedback.get(b)
        text = "–" if fb is None else (fb.text or "(unusable output)")
        rows.append([f"{record.step}-{b}", _f(c.s_c), _f(c.s_a), _f(c.s_a_hat), _f(c.score),
                     "yes" if passed else "no", outcome, text])
    return rows


def _etts_arms(run: Run) -> list[tuple[str, Mapping[str, Any]]]:
    return [(a.name, a.strategy) for a in run.arms() if a.strategy.get("type") == "etts"]


def _frame(run_dir: Path, video: str | None, step: int) -> np.ndarray | None:
    if not video or not (run_dir / video).is_file():
        return None
    from etts.eval.videos import read_mp4

    frames = read_mp4(run_dir / video)
    return frames[step] if step < len(frames) else None


def representative_batches(run: Any, run_dir: str | Path, max_arms: int = 12) -> list[BatchTable]:
    """The batch tables of the picked decisions of the run's E-TTS arms (at most `max_arms` arms)."""
    run = run if isinstance(run, Run) else read_run(run)
    out = []
    for arm, strategy in _etts_arms(run)[:max_arms]:
        threshold = float(strategy.get("threshold", 0.0))
        joint = bool(strategy.get("joint_scoring", True))
        for label, mode, min_batches in PICKS:
            found = run.first_step(arm, mode, min_batches)
            if found is None:
                continue
            record, video = found
            caption = (f"{arm}, {label}: {record.task} episode {record.episode} (seed {record.seed}), step {record.step}, "
                       f"{record.batches} batch(es), η = {threshold:g}" + ("" if joint else ", accepted on S_c (joint_scoring off)"))
            note = "" if video else "No video of this episode in the store (record with --videos K to see the frame)."
            table = Table(HEADERS, batch_rows(record, threshold, joint), note=note)
            slug = f"{arm}_{label}".replace(" ", "_").replace("[", "_").replace("]", "").replace("=", "")
            out.append(BatchTable(arm, label, caption, table, _frame(Path(run_dir), video, record.step), slug))
    return out
