"""`etts report DIR`: the run's report (DIR/report.md and the self-contained DIR/report.html), or,
with `--paired` or `--plan-share`, one section of analysis printed as Markdown:

    etts report runs/libero_goal_plus_full --paired etts --against base,base_greedy,best_of_n,robomonkey
    etts report runs/libero_goal_plus_full --plan-share etts
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def _fail(e: Exception | str) -> int:
    print(f"etts: error: {e}", file=sys.stderr)
    return 2


def main(argv: list[str]) -> int:
    """`etts report DIR [--max-videos N] [--paired ARM --against A,B] [--plan-share ARM]`."""
    p = argparse.ArgumentParser(prog="etts report", description="Markdown + self-contained HTML report of a run, "
                                "or (--paired, --plan-share) one analysis printed as Markdown.")
    p.add_argument("dir", help="run directory (holds results.sqlite)")
    p.add_argument("--max-videos", type=int, default=12, help="annotated rollouts to include (one per arm)")
    p.add_argument("--paired", metavar="ARM",
                   help="print ARM's paired outcomes against each --against arm (episodes each alone solved, exact "
                        "McNemar p) and these arms' successes per task; writes no report")
    p.add_argument("--against", metavar="A,B", help="comma-separated arms for --paired")
    p.add_argument("--plan-share", metavar="ARM",
                   help="print, per episode of ARM in a LIBERO run, the share of sampled and executed traces that "
                        "plan the task (the scripted expert's plan), the executed traces by selection mode and S_c's "
                        "closed-loop AUROC; needs the LIBERO simulator; writes no report")
    args = p.parse_args(argv)
    if (args.paired is None) != (args.against is None):
        p.error("--paired ARM and --against A,B go together")
    from etts.cli.run import damaged

    try:
        if args.paired is not None or args.plan_share is not None:
            return _sections(p, args)
        from etts.eval.report.page import write_report

        md, page = write_report(args.dir, max_videos=args.max_videos)
    except FileNotFoundError as e:
        return _fail(e)
    except Exception as e:
        if (msg := damaged(e, Path(args.dir) / "results.sqlite")) is None:
            raise
        return _fail(msg)
    print(f"{md}\n{page}")
    return 0


def _sections(p: argparse.ArgumentParser, args: argparse.Namespace) -> int:
    from etts.eval.store.reader import read_run

    if not (Path(args.dir) / "results.sqlite").is_file():
        raise FileNotFoundError(f"{args.dir}: no results.sqlite (the --out of etts run)")
    out = []
    try:
        if args.paired is not None:
            from etts.eval.report.paired import paired_tables

            with read_run(args.dir) as run:
                episodes = run.episodes()
            out.append(paired_tables(episodes, args.paired, [a for a in args.against.split(",") if a]))
        if args.plan_share is not None:
            from etts.eval.report.plan_share import plan_share_tables

            out.append(plan_share_tables(args.dir, args.plan_share))
    except ValueError as e:
        p.error(f"{e} (in {args.dir})")
    print("\n\n".join(out))
    return 0
