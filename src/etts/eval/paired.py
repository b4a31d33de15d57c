"""Paired comparison of two arms on the episodes both ran.

Every arm of a plan runs the same episodes: the same task, init state and seeds
(`spec.episode_seeds`). Comparing their success rates as independent samples (two Wilson
intervals) throws that pairing away; on the same episodes only the discordant ones say anything
about which arm is better. `compare` counts them and gives the exact two-sided McNemar p-value
(a binomial test of the discordant episodes against 1/2).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

from etts.eval.rows import EpisodeRow

EpisodeKey = tuple[str, int, int]


@dataclass(frozen=True)
class Paired:
    """One arm against another on their shared episodes.

    Attributes:
        against: the other arm (usually the run's baseline).
        pairs: episodes both arms finished without error.
        wins: episodes this arm solved and `against` did not.
        losses: episodes `against` solved and this arm did not.
        p_value: exact two-sided McNemar p-value of wins against losses (1.0 with none).
    """

    against: str
    pairs: int
    wins: int
    losses: int
    p_value: float

    def cell(self) -> str:
        """`+wins / −losses (p = …)`, the form the tables print."""
        return f"+{self.wins} / −{self.losses} ({format_p(self.p_value)})"


def mcnemar_exact(wins: int, losses: int) -> float:
    """Exact two-sided McNemar test: P(a split at least as uneven | each discordant pair 50/50)."""
    if wins < 0 or losses < 0:
        raise ValueError(f"counts must be non-negative, got {wins} and {losses}")
    n = wins + losses
    if n == 0:
        return 1.0
    tail = sum(math.comb(n, i) for i in range(min(wins, losses) + 1))
    return min(1.0, 2 * tail / 2**n)


def format_p(p: float) -> str:
    """`p = 0.13`, `p = 0.004`, `p < 0.001`."""
    return "p < 0.001" if p < 1e-3 else f"p = {p:.3f}" if p < 0.01 else f"p = {p:.2f}"


def outcomes(episodes: Iterable[EpisodeRow], arm: str) -> dict[EpisodeKey, bool]:
    """(task, episode, seed) → success of `arm`'s episodes that finished without error."""
    return {(e.task, e.episode, e.seed): e.success for e in episodes if e.arm == arm and e.ok}


def compare(episodes: Iterable[EpisodeRow], arm: str, against: str) -> Paired | None:
    """`arm` against `against` on the episodes both ran (`Run.episodes`); None when they share none."""
    rows = list(episodes)
    a, b = outcomes(rows, arm), outcomes(rows, against)
    shared = a.keys() & b.keys()
    if not shared:
        return None
    wins = sum(a[k] and not b[k] for k in shared)
    losses = sum(b[k] and not a[k] for k in shared)
    return Paired(against, len(shared), wins, losses, mcnemar_exact(wins, losses))
