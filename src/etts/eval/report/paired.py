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

from etts.eval.store.rows import EpisodeRow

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


def paired_tables(episodes: Iterable[EpisodeRow], arm: str, against: list[str]) -> str:
    """`etts report --paired ARM --against A,B`: two Markdown tables. The first counts, on the
    episodes both finished, the successes of `arm` and of each other arm and the episodes each alone
    solved, with the exact McNemar p (the report's own paired column compares with the baseline
    only); the second gives these arms' successes per LIBERO task perturbed (`info["base"]`), per
    task elsewhere.

    Raises:
        ValueError: an arm with no finished episode (the message names the arms there are).
    """
    eps = [e for e in episodes if e.ok]
    arms = list(dict.fromkeys(e.arm for e in eps))
    missing = [a for a in [arm, *against] if a not in arms]
    if missing:
        raise ValueError(f"no finished episodes of {', '.join(missing)}; its arms: {', '.join(arms)}")
    lines = [f"| {arm} against | episodes | {arm} | other | {arm} alone / other alone | exact McNemar p |",
             "|---|---|---|---|---|---|"]
    mine_by_key = outcomes(eps, arm)
    for other in against:
        pr = compare(eps, arm, other)
        if pr is None:
            lines.append(f"| {other} | 0 | | | | |")
            continue
        a, b = mine_by_key, outcomes(eps, other)
        shared = a.keys() & b.keys()
        mine, theirs = sum(a[k] for k in shared), sum(b[k] for k in shared)
        lines.append(f"| {other} | {pr.pairs} | {mine} | {theirs} | +{pr.wins} / −{pr.losses} | {format_p(pr.p_value)} |")
    by: dict[tuple[str, str], list[int]] = {}
    for e in eps:
        cell = by.setdefault((e.arm, str(e.info.get("base", e.task))), [0, 0])
        cell[0] += int(e.success)
        cell[1] += 1
    groups = sorted({g for _, g in by})
    lines += ["", "| arm | " + " | ".join(groups) + " |", "|---|" + "---|" * len(groups)]
    for name in [arm, *against]:
        lines.append(f"| {name} | " + " | ".join("{}/{}".format(*by[(name, g)]) if (name, g) in by else "–"
                                                for g in groups) + " |")
    return "\n".join(lines)
