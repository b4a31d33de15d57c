"""ε-greedy selection with threshold η within a batch, and the fallback over batch-bests."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np


@dataclass(frozen=True)
class BatchVerdict:
    """The outcome of testing one batch.

    Attributes:
        kind: `explore` (u ≤ ε, a uniformly random pair), `accept` (best > η) or `reject`.
        index: the chosen index in the batch (the random one when exploring, else the best).
        best: index of the best pair in the batch.
        u: the uniform draw.
    """

    kind: Literal["explore", "accept", "reject"]
    index: int
    best: int
    u: float


def judge_batch(
    select_keys: np.ndarray, accept_score: float, epsilon: float, threshold: float, rng: np.random.Generator,
    draw: bool = True,
) -> BatchVerdict:
    """Applies the paper's rule to one batch.

    Args:
        select_keys: per-pair keys; the argmax is the batch's best (first on ties).
        accept_score: the score compared against η for the best pair.
        epsilon: exploration probability ε.
        threshold: acceptance threshold η (strict: accept iff score > η).
        rng: the step's generator (one `random()` draw, plus one `integers()` when exploring).
        draw: draw u for this batch (Algorithm 1: every batch); False skips exploration (u = ∞,
            no draw): `epsilon_scope: decision` draws only at a decision's first batch.
    """
    best = int(np.argmax(select_keys))
    u = float(rng.random()) if draw else float("inf")
    if u <= epsilon:
        return BatchVerdict("explore", int(rng.integers(len(select_keys))), best, u)
    if accept_score > threshold:
        return BatchVerdict("accept", best, best, u)
    return BatchVerdict("reject", best, best, u)


def argmax_lexicographic(keys: list[tuple[float, ...]]) -> int:
    """Index of the largest key tuple (first on ties)."""
    best = 0
    for i, k in enumerate(keys):
        if k > keys[best]:
            best = i
    return best
