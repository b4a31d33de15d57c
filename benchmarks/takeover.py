"""Can the LIBERO oracles judge a task? The expert takeover they judge by, asked at every step and
followed alone (`etts.envs.libero.labels.takeover_succeeds`): which tasks and init states it finishes.

Run: `python benchmarks/takeover.py --suite libero_goal --tasks 1,2,4,6,8,9 --states 40,41,42`
(one JSON line: successes per task, and the total). Where it fails, `libero_oracle` scores for that
task are no upper bound. The check is the command `etts eval oracle` (same settings, and `--set`
and `--config`); this script runs it.
"""

from __future__ import annotations

import sys


def main(argv: list[str] | None = None) -> int:
    from etts.cli.libero import oracle_main

    return oracle_main(sys.argv[1:] if argv is None else argv, prog="python benchmarks/takeover.py")


if __name__ == "__main__":
    sys.exit(main())
