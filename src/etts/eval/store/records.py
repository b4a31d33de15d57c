"""JSON-ready forms of the engine's records (for the results store and reports).

Every candidate carries `s_c_ok` / `s_a_ok` (False: the score is a verifier failure, not a
verdict) and, where not ok, a short `s_c_note` / `s_a_note`.

A step record lists each distinct reasoning trace once (`reasonings`: text, format, completeness,
S_c and, where the env can tell, its ground-truth `label`) and every candidate with a
`reasoning_id` into that list: with N actions per trace this keeps stores ~N times smaller than
repeating the text per candidate.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from etts.eval.labels import reasoning_label
from etts.types import Candidate, Observation, Reasoning, StepRecord


def _num(x: float | None) -> float | None:
    """A JSON-safe score: 7 significant digits (plenty for analysis, half the bytes), NaN -> None."""
    if x is None:
        return None
    x = float(x)
    if math.isnan(x):
        return None
    return float(f"{x:.7g}") if math.isfinite(x) else (1e308 if x > 0 else -1e308)


def _action(a: Any) -> Any:
    """Rounded to 6 decimals; non-finite entries (a broken policy) become null, never NaN in JSON."""
    x = np.asarray(a, dtype=float).round(6)
    if np.all(np.isfinite(x)):
        return x.tolist()
    if x.ndim == 0:
        return None
    return [_action(v) for v in x]


#: Failure component -> the score it concerns (the record's `<score>_ok` / `<score>_note` keys).
SCORE_OF = {"reasoning_verifier": "s_c", "action_verifier": "s_a"}
NOTE_CHARS = 200


def candidate_dict(c: Candidate, reasoning_id: int) -> dict[str, Any]:
    """One scored candidate; its trace is `record["reasonings"][reasoning_id]`."""
    return {
        "batch": c.pair.batch,
        "index": c.pair.index,
        "reasoning_id": reasoning_id,
        "action": _action(c.pair.action),
        "s_c": _num(c.s_c),
        "s_a": _num(c.s_a),
        "s_a_hat": _num(c.s_a_hat),
        "score": _num(c.score),
        "s_c_ok": c.s_c_ok,
        "s_a_ok": c.s_a_ok,
        **{f"{SCORE_OF[k]}_note": note[:NOTE_CHARS] for k, note in c.failures.items() if k in SCORE_OF},
    }


def reasoning_dict(r: Reasoning, s_c: float | None, label: bool | None) -> dict[str, Any]:
    out: dict[str, Any] = {"text": r.text, "format": r.format, "complete": r.complete, "s_c": _num(s_c)}
    if label is not None:
        out["label"] = bool(label)
    return out


def record_dict(rec: StepRecord, obs: Observation | None = None) -> dict[str, Any]:
    """Everything in a StepRecord, as plain JSON data.

    With `obs` (the observation the decision was taken on), the traces of decision steps carry
    their ground-truth `label` where a labeler exists (`etts.eval.labels`).
    """
    d = rec.decision
    ids: dict[int, int] = {}
    reasonings: list[dict[str, Any]] = []
    candidates = []
    for c in d.candidates:
        key = id(c.pair.reasoning)
        if key not in ids:
            ids[key] = len(reasonings)
            label = reasoning_label(obs, c.pair.reasoning) if obs is not None and rec.is_decision_step else None
            reasonings.append(reasoning_dict(c.pair.reasoning, c.s_c, label))
        candidates.append(candidate_dict(c, ids[key]))
    return {
        "step": rec.step,
        "is_decision_step": rec.is_decision_step,
        "mode": d.mode,
        "executed": d.executed,
        "batches": d.batches,
        "reasonings": reasonings,
        "candidates": candidates,
        "feedback": [{"batch": f.batch, "text": f.text, "raw": f.raw} for f in d.feedback],
        "calls": dict(rec.calls),
        "timings": {k: round(v, 7) for k, v in rec.timings.items()},
    }
