"""Paired outcomes of one arm against several others in a run: on the episodes both finished, how
many the arm alone solved and how many the other alone solved, with the exact McNemar p, and the
successes of these arms per LIBERO task perturbed (per task elsewhere).

    python scripts/paired_table.py runs/libero_goal_plus_full --arm etts --against base,base_greedy,best_of_n,robomonkey

Prints two Markdown tables (the report's own paired column compares with the baseline only).
"""

from __future__ import annotations

import argparse
from collections import defaultdict

from etts.eval.paired import compare, format_p, outcomes
from etts.eval.reader import read_run


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("run", help="run directory (etts run --out)")
    ap.add_argument("--arm", required=True, help="the arm to compare")
    ap.add_argument("--against", required=True, help="comma-separated arms to compare it with")
    args = ap.parse_args(argv)
    with read_run(args.run) as run:
        eps = [e for e in run.episodes() if e.ok]
    arms = list(dict.fromkeys(e.arm for e in eps))
    others = [a for a in args.against.split(",") if a]
    missing = [a for a in [args.arm, *others] if a not in arms]
    if missing:
        ap.error(f"no finished episodes of {', '.join(missing)} in {args.run}; its arms: {', '.join(arms)}")
    print(f"| {args.arm} against | episodes | {args.arm} | other | {args.arm} alone / other alone | exact McNemar p |")
    print("|---|---|---|---|---|---|")
    mine_by_key = outcomes(eps, args.arm)
    for other in others:
        pr = compare(eps, args.arm, other)
        if pr is None:
            print(f"| {other} | 0 | | | | |")
            continue
        a, b = mine_by_key, outcomes(eps, other)
        shared = a.keys() & b.keys()
        mine, theirs = sum(a[k] for k in shared), sum(b[k] for k in shared)
        print(f"| {other} | {pr.pairs} | {mine} | {theirs} | +{pr.wins} / −{pr.losses} | {format_p(pr.p_value)} |")
    by: dict[tuple[str, str], list[int]] = defaultdict(lambda: [0, 0])
    for e in eps:
        group = str(e.info.get("base", e.task))
        by[(e.arm, group)][0] += int(e.success)
        by[(e.arm, group)][1] += 1
    groups = sorted({g for _, g in by})
    print()
    print("| arm | " + " | ".join(groups) + " |")
    print("|---|" + "---|" * len(groups))
    for arm in [args.arm, *others]:
        print(f"| {arm} | " + " | ".join("{}/{}".format(*by[(arm, g)]) if (arm, g) in by else "–" for g in groups) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
