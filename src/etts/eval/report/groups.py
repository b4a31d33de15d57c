"""Success broken down by the task metadata stored with each episode (`EpisodeRow.info`).

LIBERO-Plus episodes carry their suite, perturbation category, difficulty level and the LIBERO task
they perturb; the report shows the paper's layout from them (one table of success by suite, one by
category, arms as rows) and, where a run spans several, success by the task perturbed and by level.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Sequence

from etts.eval.report.tables import Table
from etts.eval.store.rows import EpisodeRow

SUITE_LABELS = {"libero_spatial": "Spatial", "libero_object": "Object", "libero_goal": "Goal", "libero_10": "Long"}
CATEGORY_ORDER = ("camera", "robot", "language", "light", "background", "noise", "layout")


def _cell(ok: int, n: int) -> str:
    return f"{100.0 * ok / n:.1f} ({ok}/{n})" if n else "–"


def breakdown(episodes: Sequence[EpisodeRow], key: str, order: Sequence[str], arms: Sequence[str],
              labels: dict[str, str] | None = None) -> Table | None:
    """Success rate (%, successes/episodes) of each arm by `info[key]`, over finished episodes; None if no episode has it."""
    counts: dict[tuple[str, str], list[int]] = defaultdict(lambda: [0, 0])
    seen: set[str] = set()
    errors = 0
    for e in episodes:
        value = e.info.get(key)
        if value is None:
            continue
        if not e.ok:
            errors += 1
            continue
        seen.add(str(value))
        for group in (str(value), "all"):
            c = counts[(e.arm, group)]
            c[0] += int(e.success)
            c[1] += 1
    if not seen and not errors:
        return None
    columns = [v for v in order if v in seen] + sorted(seen - set(order))
    headers = ["Arm", *[(labels or {}).get(c, c) for c in columns], "All"]
    rows = [[arm, *[_cell(*counts[(arm, c)]) for c in columns], _cell(*counts[(arm, "all")])] for arm in arms]
    note = f"{errors} episodes ended in an error and are not counted." if errors else ""
    return Table(headers, rows, note=note)


def group_tables(episodes: Sequence[EpisodeRow]) -> list[tuple[str, Table]]:
    """(title, table) pairs: LIBERO-Plus success by suite and by category, when the run has such episodes."""
    plus = [e for e in episodes if e.info.get("benchmark") == "libero_plus"]
    if not plus:
        return []
    arms = list(dict.fromkeys(e.arm for e in plus))
    out = []
    for title, key, order, labels in (("LIBERO-Plus: success by suite", "suite", list(SUITE_LABELS), SUITE_LABELS),
                                      ("LIBERO-Plus: success by perturbation category", "category", CATEGORY_ORDER, None)):
        if (table := breakdown(plus, key, order, arms, labels)) is not None:
            out.append((title, table))
    for title, key, order in (("LIBERO-Plus: success by the LIBERO task perturbed", "base", []),
                              ("LIBERO-Plus: success by difficulty level", "level", [str(k) for k in range(1, 6)])):
        several = len({e.info.get(key) for e in plus if e.ok and e.info.get(key) is not None}) > 1
        if several and (table := breakdown(plus, key, order, arms)) is not None:
            out.append((title, table))
    return out
