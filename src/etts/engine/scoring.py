"""Action-score normalisers and the joint score S = S_c · Ŝ_a.

The paper normalises the raw reward S_a to Ŝ_a without saying how. `sigmoid` reads the raw
score as a logit (right only for a reward head whose scale happens to be calibrated), `minmax`
and `rank` are relative to the batch (its best action gets 1, so η then thresholds S_c alone),
`softmax` sums to 1 over the batch, and `calibrated` is σ(a·S_a + b) with (a, b) fitted on
held-out preference data (`etts train calibrate-action-verifier`), saved as `calibration.json`
next to the action verifier's weights: an absolute probability that the action is good.
A failed score (-inf) normalises to 0 under every normaliser; the batch-relative ones are
computed over the batch's other scores.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from etts.calibration import Calibration, sigmoid

Normalizer = Callable[[np.ndarray], np.ndarray]


def _over_finite(fn: Normalizer) -> Normalizer:
    """Applies a batch-relative normaliser to the finite scores alone; a non-finite score (a failed
    action score is -inf, `engine.meter`) maps to 0, so one failure never spoils the batch."""

    def wrapped(x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=np.float64)
        ok = np.isfinite(x)
        if ok.all():
            return fn(x)
        out = np.zeros_like(x)
        if ok.any():
            out[ok] = fn(x[ok])
        return out

    wrapped.__name__, wrapped.__doc__ = fn.__name__, fn.__doc__
    return wrapped


@_over_finite
def softmax(x: np.ndarray) -> np.ndarray:
    """Softmax over the batch (sums to 1 over its finite scores: adapt η when using it)."""
    x = np.asarray(x, dtype=np.float64)
    z = np.exp(x - x.max()) if x.size else x
    return z / z.sum() if x.size else z


@_over_finite
def minmax(x: np.ndarray) -> np.ndarray:
    """Affine map of the batch's finite scores onto [0, 1]; a constant batch maps to 1."""
    x = np.asarray(x, dtype=np.float64)
    if x.size == 0:
        return x
    lo, hi = x.min(), x.max()
    if hi - lo <= 1e-12:
        return np.ones_like(x)
    return (x - lo) / (hi - lo)


@_over_finite
def rank(x: np.ndarray) -> np.ndarray:
    """Rank within the batch's finite scores mapped to [0, 1] (best = 1, ties share their mean rank)."""
    x = np.asarray(x, dtype=np.float64)
    n = x.size
    if n <= 1:
        return np.ones_like(x)
    order = np.argsort(x, kind="stable")
    ranks = np.empty(n)
    ranks[order] = np.arange(n, dtype=np.float64)
    for v in np.unique(x):  # average ranks of ties
        m = x == v
        if m.sum() > 1:
            ranks[m] = ranks[m].mean()
    return ranks / (n - 1)


NORMALIZERS: dict[str, Normalizer] = {"sigmoid": sigmoid, "softmax": softmax, "minmax": minmax, "rank": rank}
ALLOWED = (*NORMALIZERS, "calibrated")


class MissingCalibrationError(ValueError):
    """`normalizer: calibrated` with an action verifier that has no fitted calibration."""


def normalize(name: str, scores: np.ndarray, calibration: Calibration | None = None) -> np.ndarray:
    """Applies the named normaliser (`calibrated` needs `calibration`); unknown names list the allowed ones."""
    if name == "calibrated":
        if calibration is None:
            raise MissingCalibrationError(
                "normalizer 'calibrated' needs an action verifier with a calibration.json next to its weights "
                "(fit one with `etts train calibrate-action-verifier --model DIR --data PAIRS.npz`)")
        return calibration(scores)
    try:
        fn = NORMALIZERS[name]
    except KeyError:
        raise ValueError(f"unknown normalizer {name!r} (allowed: {', '.join(ALLOWED)})") from None
    return fn(scores)


def joint_scores(s_c: float, s_a_hat: np.ndarray) -> np.ndarray:
    """S_ij = S_c(c_i) · Ŝ_a(a_ij) for the N actions of one reasoning trace."""
    return float(s_c) * np.asarray(s_a_hat, dtype=np.float64)
