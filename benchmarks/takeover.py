"""Can the LIBERO oracles judge a task? The expert takeover they judge by, asked at every step and
followed alone (`etts.envs.libero.labels.takeover_succeeds`): which tasks and init states it finishes.

Run: `python benchmarks/takeover.py --suite libero_goal --tasks 1,2,4,6,8,9 --states 40,41,42`
(one JSON line: successes per task, and the total). Where it fails, `libero_oracle` scores for that
task are no upper bound.
"""

from __future__ import annotations

import argparse
import json


def main(argv: list[str] | None = None) -> None:
    from etts.envs.libero import LiberoConfig, suite_max_steps
    from etts.envs.libero.labels import takeover_succeeds

    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--suite", default="libero_object")
    ap.add_argument("--tasks", default="0,1,2,3,4,5,6,7,8,9", help="comma-separated task indices")
    ap.add_argument("--states", default="40,41", help="comma-separated bundled init states")
    args = ap.parse_args(argv)
    tasks = [int(t) for t in args.tasks.split(",")]
    states = [int(s) for s in args.states.split(",")]
    env = LiberoConfig(suite=args.suite, cameras=()).build()
    try:
        done = {t: [takeover_succeeds(env, f"{args.suite}/{t}", s, suite_max_steps(args.suite)) for s in states]
                for t in tasks}
    finally:
        env.close()
    print(json.dumps({"suite": args.suite, "states": states, "succeeded": {t: sum(d) for t, d in done.items()},
                      "total": f"{sum(map(sum, done.values()))}/{len(tasks) * len(states)}"}))


if __name__ == "__main__":
    main()
