"""JSON-ready forms of the engine's records (for the results store and reports)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from etts.eval.labels import reasoning_label
from etts.types import Candidate, Observation, StepRecord


def _num(x: float | None) -> float | None:
    if x is None:
        return None
    x = float(x)
    return None if math.isnan(x) else (x if math.isfinite(x) else (1e308 if x > 0 else -1e308))


def candidate_dict(c: Candidate, label: bool | None = None) -> dict[str, Any]:
    """One scored candidate; `label` is the reasoning's ground-truth correctness when known."""
    out = {
        "batch": c.pair.batch,
        "index": c.pair.index,
        "reasoning": c.pair.reasoning.text,
        "reasoning_complete": c.pair.reasoning.complete,
        "action": np.asarray(c.pair.action, dtype=float).round(6).tolist(),
        "s_c": _num(c.s_c),
        "s_a": _num(c.s_a),
        "s_a_hat": _num(c.s_a_hat),
        "score": _num(c.score),
    }
    if label is not None:
        out["label"] = bool(label)
    return out


def record_dict(rec: StepRecord, obs: Observation | None = None) -> dict[str, Any]:
    """Everything in a StepRecord, as plain JSON data.

    With `obs` (the observation the decision was taken on), decision-step candidates carry the
    ground-truth `label` of their reasoning where a labeler exists (`etts.eval.labels`).
    """
    d = rec.decision
    labels: dict[int, bool | None] = {}
    if obs is not None and rec.is_decision_step:
        for c in d.candidates:
            key = id(c.pair.reasoning)
            if key not in labels:
                labels[key] = reasoning_label(obs, c.pair.reasoning)
    return {
        "step": rec.step,
        "is_decision_step": rec.is_decision_step,
        "mode": d.mode,
        "executed": d.executed,
        "batches": d.batches,
        "candidates": [candidate_dict(c, labels.get(id(c.pair.reasoning))) for c in d.candidates],
        "feedback": [{"batch": f.batch, "text": f.text, "raw": f.raw} for f in d.feedback],
        "calls": dict(rec.calls),
        "timings": {k: round(v, 7) for k, v in rec.timings.items()},
    }
