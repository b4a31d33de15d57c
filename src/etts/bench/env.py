"""`etts bench env`: env steps/s of a vector of workers; prints a JSON line last.

Example: `etts bench env --suite libero_object --size 128 --steps 200 --workers 2`; LIBERO-Plus:
`etts bench env --env libero_plus --category camera --suite libero_object ...` (its first 10 tasks of
that category); SimplerEnv: `etts bench env --env simpler --size 224 --steps 100 --workers 1`
(`--task` picks the WidowX task, default all four in turn across workers).
"""

from __future__ import annotations

import json
import os
import sys
from dataclasses import dataclass, field
from typing import Literal

from etts.command import parse_command
from etts.config import knob


@dataclass
class EnvBenchConfig:
    """`etts bench env` (flags, `--config FILE.yaml` or `--set`)."""

    env: Literal["libero", "libero_plus", "simpler"] = knob("libero", doc="the simulator to time")
    task: list[str] = field(default_factory=list, metadata={"doc": "simpler: a task to time (repeatable; default all four)"})
    suite: str = knob("libero_object", doc="LIBERO suite")
    category: str = knob("camera", doc="libero_plus: the perturbation category to time")
    size: int = knob(128, ge=16, le=1024, doc="image height and width (px)")
    steps: int = knob(200, ge=1, doc="control steps per worker")
    workers: int = knob(0, ge=0, doc="env processes (0: one per core; simpler: 1)")
    cameras: str = knob("agentview,wrist", doc="comma-separated; empty = no images")
    mode: Literal["lockstep", "free"] = knob("lockstep", doc="lockstep: one action to every worker per step; "
                                                          "free: each worker loops on its own")
    msaa: int = knob(0, ge=0, le=16, doc="offscreen MSAA samples")
    shadow_size: int = knob(0, ge=0, le=8192, doc="shadow map size; 0 = off")
    shadows: bool = knob(False, doc="MuJoCo shadow render flag")
    reflections: bool = knob(False, doc="MuJoCo reflection render flag")
    skybox: bool = knob(False, doc="MuJoCo skybox render flag")
    mesh_detail: float | None = knob(None, gt=0.0, le=1.0, doc="visual-mesh vertex fraction (1 = original; "
                                                               "default: the env's)")
    seed: int = knob(0, doc="seeds the random actions")


def bench_args(argv: list[str]) -> EnvBenchConfig:
    """`etts bench env`'s settings from its arguments; exits 2 naming a bad key or value."""
    return parse_command("etts bench env", __doc__ or "", EnvBenchConfig, argv)


def main(argv: list[str]) -> int:
    """Runs the benchmark; returns the exit code."""
    args = bench_args(argv)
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


def _simpler(args: EnvBenchConfig) -> int:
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
