"""Verifier diagnostics: how well S_c and Ŝ_a predict success (AUROC, reliability, ECE).

Two targets: the episode's success for the executed pair of every decision step (does a high
score at the time mean the episode ends well?), and, where the env can label reasoning
(`etts.eval.labels`), each scored trace's correctness (does S_c separate right from wrong plans?).
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from etts.eval.store.rows import StepRow


def auroc(scores: np.ndarray, labels: np.ndarray) -> float | None:
    """Area under the ROC curve (Mann–Whitney, ties count half); None without both classes."""
    s = np.asarray(scores, dtype=float)
    y = np.asarray(labels, dtype=bool)
    keep = np.isfinite(s)
    s, y = s[keep], y[keep]
    n_pos, n_neg = int(y.sum()), int((~y).sum())
    if n_pos == 0 or n_neg == 0:
        return None
    order = np.argsort(s, kind="mergesort")
    ranks = np.empty(len(s))
    sorted_s = s[order]
    i = 0
    while i < len(s):  # average ranks over ties
        j = i
        while j + 1 < len(s) and sorted_s[j + 1] == sorted_s[i]:
            j += 1
        ranks[order[i : j + 1]] = (i + j) / 2 + 1
        i = j + 1
    return float((ranks[y].sum() - n_pos * (n_pos + 1) / 2) / (n_pos * n_neg))


@dataclass
class Reliability:
    """Binned calibration: per bin the mean score, the positive rate and the count."""

    edges: np.ndarray
    mean_score: np.ndarray
    positive_rate: np.ndarray
    counts: np.ndarray

    @property
    def ece(self) -> float:
        """Expected calibration error (count-weighted |rate - score|)."""
        n = self.counts.sum()
        if n == 0:
            return float("nan")
        ok = self.counts > 0
        gap = np.abs(self.positive_rate[ok] - self.mean_score[ok])
        return float((gap * self.counts[ok]).sum() / n)


def reliability(scores: np.ndarray, labels: np.ndarray, bins: int = 10) -> Reliability:
    """Equal-width bins over [0, 1] (scores are clipped into it)."""
    s = np.clip(np.asarray(scores, dtype=float), 0.0, 1.0)
    y = np.asarray(labels, dtype=float)
    keep = np.isfinite(s)
    s, y = s[keep], y[keep]
    edges = np.linspace(0.0, 1.0, bins + 1)
    idx = np.clip(np.digitize(s, edges[1:-1]), 0, bins - 1)
    counts = np.bincount(idx, minlength=bins).astype(float)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.bincount(idx, weights=s, minlength=bins) / counts
        rate = np.bincount(idx, weights=y, minlength=bins) / counts
    return Reliability(edges, mean, rate, counts)


@dataclass
class ScoreDiagnostic:
    """One score against one target, for one arm (or `all`)."""

    arm: str
    score: str  # "S_c" | "Ŝ_a"
    target: str  # "episode success" | "reasoning label"
    n: int
    positives: int
    auroc: float | None
    curve: Reliability = field(repr=False)

    def row(self) -> list[Any]:
        auc = "–" if self.auroc is None else f"{self.auroc:.3f}"
        ece = self.curve.ece
        return [self.arm, self.score, self.target, self.n, self.positives, auc, "–" if np.isnan(ece) else f"{ece:.3f}"]


def _diag(arm: str, score: str, target: str, s: list[float], y: list[bool]) -> ScoreDiagnostic:
    sa, ya = np.asarray(s, dtype=float), np.asarray(y, dtype=bool)
    return ScoreDiagnostic(arm, score, target, len(sa), int(ya.sum()), auroc(sa, ya), reliability(sa, ya))


def verifier_diagnostics(run: Any) -> list[ScoreDiagnostic]:
    """Per arm and pooled (`all`): S_c and Ŝ_a of executed pairs vs episode success, S_c vs labels.

    `run` is a `Run` (`etts.eval.store.reader.read_run`) or an open results store."""
    from etts.eval.store.reader import Run, read_run

    run = run if isinstance(run, Run) else read_run(run)
    series: dict[tuple[str, str, str], tuple[list[float], list[bool]]] = defaultdict(lambda: ([], []))
    for r in run.executed_scores():
        for name, value in (("S_c", r.s_c), ("Ŝ_a", r.s_a_hat)):
            if value is not None:
                for arm in (r.arm, "all"):
                    xs, ys = series[(arm, name, "episode success")]
                    xs.append(float(value))
                    ys.append(r.success)
    for lab in run.candidate_labels():
        for arm in (lab.arm, "all"):
            xs, ys = series[(arm, "S_c", "reasoning label")]
            xs.append(lab.s_c)
            ys.append(lab.label)
    out = [_diag(arm, score, target, xs, ys) for (arm, score, target), (xs, ys) in series.items()]
    return sorted(out, key=lambda d: (d.arm == "all", d.target, d.arm, d.score))


@dataclass
class CritiqueStat:
    """What an arm's critiques asked for, against the traces they criticised.

    `templated` critiques name a subtask and a move in the phrasing of `etts.models.critique`
    (the embedded advisor's); of those, `restate_both` ask for exactly the criticised trace's own
    subtask and move — nothing new for the policy to sample — and `new_subtask` for another subtask.
    """

    arm: str
    decisions: int  # decision steps with at least one critique
    critiques: int
    templated: int
    restate_both: int
    new_subtask: int

    def row(self) -> list[Any]:
        share = (lambda k: f"{100 * k / self.templated:.0f}%") if self.templated else (lambda k: "–")
        return [self.arm, self.decisions, self.critiques, self.templated, share(self.restate_both), share(self.new_subtask)]


def _phrase(text: Any) -> str:
    """A subtask or move for comparison: trimmed, lower case, no final full stop."""
    return str(text or "").strip().rstrip(".").strip().lower()


def critique_stats(rows: Iterable[StepRow]) -> list[CritiqueStat]:
    """Per arm, from decision steps (`Run.steps()`): critiques that restate the criticised trace,
    and critiques that change its subtask. Arms without critiques are left out."""
    from etts.models.critique import parse_critique
    from etts.reasoning.base import format_names, get_format

    known = set(format_names())
    stats: dict[str, CritiqueStat] = {}
    for d in rows:
        if not d.feedback:
            continue
        st = stats.setdefault(d.arm, CritiqueStat(d.arm, 0, 0, 0, 0, 0))
        st.decisions += 1
        first_of: dict[int, int] = {}  # batch -> its first candidate (all of a batch share the trace)
        for k, c in enumerate(d.candidates):
            first_of.setdefault(c.batch, k)
        fmt = next((r.format for r in d.reasonings if r.format), "ecot")
        for fb in d.feedback:
            st.critiques += 1
            asked = {key: None if v is None else _phrase(v) for key, v in parse_critique(fb.text or "").items()}
            first = first_of.get(fb.batch)
            if asked["subtask"] is None or asked["move"] is None or first is None or fmt not in known:
                continue  # not in the template, or a trace no registered format parses (tabletop's)
            fields = get_format(fmt).parse(d.reasoning_text(first)).fields
            st.templated += 1
            sub, move = _phrase(fields.get("subtask")), _phrase(fields.get("move"))
            st.restate_both += asked["subtask"] == sub and asked["move"] == move
            st.new_subtask += asked["subtask"] != sub
    return sorted(stats.values(), key=lambda s: s.arm)
