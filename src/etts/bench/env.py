"""`etts bench env`: env steps/s of a vector of workers; prints a JSON line last.

Example: `etts bench env --suite libero_object --size 128 --steps 200 --workers 2`; LIBERO-Plus:
`etts bench env --env libero_plus --category camera --suite libero_object ...` (its first 10 tasks of
that category); SimplerEnv: `etts bench env --env simpler --size 224 --steps 100 --workers 1`
(`--task` picks the WidowX task, default all four in turn across workers).
"""

from __future__ import annotations

import argparse
import json
import os
import sys


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="etts bench env", description=__doc__)
    p.add_argument("--env", choices=("libero", "libero_plus", "simpler"), default="libero")
    p.add_argument("--task", action="append", default=None, help="simpler: a task to time (repeatable)")
    p.add_argument("--suite", default="libero_object")
    p.add_argument("--category", default="camera", help="libero_plus: the perturbation category to time")
    p.add_argument("--size", type=int, default=128, help="image height and width (px)")
    p.add_argument("--steps", type=int, default=200, help="control steps per worker")
    p.add_argument("--workers", type=int, default=None,
                   help="env processes (default: one per core; simpler: 1)")
    p.add_argument("--cameras", default="agentview,wrist", help="comma-separated; empty = no images")
    p.add_argument("--mode", choices=("lockstep", "free"), default="lockstep")
    p.add_argument("--msaa", type=int, default=0)
    p.add_argument("--shadow-size", type=int, default=0)
    p.add_argument("--shadows", action="store_true")
    p.add_argument("--reflections", action="store_true")
    p.add_argument("--skybox", action="store_true")
    p.add_argument("--mesh-detail", type=float, default=None, help="visual-mesh vertex fraction (1 = original)")
    p.add_argument("--seed", type=int, default=0)
    return p


def main(argv: list[str]) -> int:
    """Runs the benchmark; returns the exit code."""
    args = _parser().parse_args(argv)
    if args.env == "simpler":
        return _simpler(args)
    from etts.bench.libero_env import run_bench
    from etts.envs.libero import LiberoConfig

    extra: dict = {} if args.mesh_detail is None else {"mesh_detail": args.mesh_detail}
    tasks = None
    cls: type = LiberoConfig
    if args.env == "libero_plus":
        from etts.envs.libero import plus_tasks
        from etts.envs.libero.plus import LiberoPlusConfig

        cls, extra = LiberoPlusConfig, {**extra, "category": args.category}
        tasks = [t.task_name for t in plus_tasks.select((args.suite,), (args.category,), 10)]
    config = cls(
        suite=args.suite,
        image_size=args.size,
        cameras=tuple(c for c in args.cameras.split(",") if c),
        msaa=args.msaa,
        shadow_size=args.shadow_size,
        shadows=args.shadows,
        reflections=args.reflections,
        skybox=args.skybox,
        **extra,
    )
    print(f"load average before: {os.getloadavg()}", file=sys.stderr)
    result = run_bench(config, args.workers or os.cpu_count() or 1, args.steps, args.mode, args.seed, tasks)
    print(json.dumps(result))
    return 0


def _simpler(args: argparse.Namespace) -> int:
    from etts.bench.simpler_env import run_bench
    from etts.envs.simpler import SimplerConfig
    from etts.envs.simpler.layout import TASKS

    tasks = args.task or list(TASKS)
    unknown = [t for t in tasks if t not in TASKS]
    if unknown:
        print(f"etts bench env: unknown SimplerEnv task(s) {unknown}; valid: {', '.join(TASKS)}", file=sys.stderr)
        return 2
    workers = args.workers or 1
    print(f"load average before: {os.getloadavg()}", file=sys.stderr)
    try:
        result = run_bench(SimplerConfig(image_size=args.size), tasks, workers, args.steps, args.seed)
    except RuntimeError as e:
        print(f"etts bench env: error: {e}", file=sys.stderr)
        return 2
    print(json.dumps(result))
    return 0
