"""`etts bench runner`: episodes/s of the local runner against the Ray runner on tabletop.

Both runners run the same plan (one `etts` arm) into separate stores; the JSON (last line) gives
each throughput, the speed-up and whether the episode results are identical. Ray start-up
(`ray.init`) is timed separately and excluded from `speedup`; actor start-up, env and model
construction are included. Tabletop episodes take ~30 ms at the default 64-px images, far too
short to amortise Ray's per-task cost, so the benchmark renders larger images by default
(`--image-size 512`, ~0.4 s per episode; stated in the JSON).
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path
from typing import Any

from etts.eval.store.reader import read_run


def _results(store: Any) -> dict[tuple[Any, ...], tuple[Any, ...]]:
    run = read_run(store)
    eps: dict[tuple[Any, ...], tuple[Any, ...]] = {(e.arm, e.task, e.episode): (e.success, e.steps, e.status)
                                                   for e in run.episodes()}
    for d in run.steps(decisions_only=False):
        cands = tuple((c.reasoning_id, tuple(c.action), c.score) for c in d.candidates)
        eps[(d.arm, d.task, d.episode, d.step)] = (d.mode, d.executed, cands, tuple(r.text for r in d.reasonings))
    return eps


def _cpu_seconds() -> float:
    """CPU time of this process and all its live descendants (Ray's raylet, GCS and workers)."""
    import psutil

    total = 0.0
    me = psutil.Process()
    for proc in [me, *me.children(recursive=True)]:
        try:
            t = proc.cpu_times()
            total += t.user + t.system
        except psutil.Error:
            pass
    return total


class _Meter:
    """Wall and CPU seconds of one run; CPU is sampled at the last result, while workers live."""

    def __init__(self, total: int) -> None:
        self.total, self.seen = total, 0
        self.cpu0 = _cpu_seconds()
        self.cpu1 = self.cpu0
        self.t0 = time.perf_counter()

    def on_result(self, _res: Any) -> None:
        self.seen += 1
        if self.seen == self.total:
            self.cpu1 = _cpu_seconds()

    def done(self) -> tuple[float, float]:
        return time.perf_counter() - self.t0, self.cpu1 - self.cpu0


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="etts bench runner", description=__doc__.split("\n\n")[0])
    p.add_argument("--runner", choices=["ray"], default="ray", help="runner compared against local")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--episodes", type=int, default=12, help="episodes per task (4 tasks)")
    p.add_argument("--image-size", type=int, default=512, help="tabletop image side (episode cost)")
    p.add_argument("--repeat", type=int, default=1, help="alternate local and ray runs; report the fastest of each")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    args = p.parse_args(argv)
    from etts.eval.ray_runner import init_ray, run_ray, usable_cpus
    from etts.eval.runner import run_local
    from etts.eval.store.results import ResultsStore
    from etts.spec.plan import load_plan

    plan = load_plan("tabletop", [f"env.image_size={args.image_size}", *args.overrides], episodes=args.episodes)
    t0 = time.perf_counter()
    started = init_ray(args.workers)
    t_init = time.perf_counter() - t0
    local: list[tuple[float, float]] = []
    remote: list[tuple[float, float]] = []
    identical, n = True, len(plan.arms["etts"].env.build().tasks()) * args.episodes
    try:
        for _ in range(args.repeat):
            with tempfile.TemporaryDirectory() as tmp, \
                    ResultsStore(Path(tmp) / "l.sqlite") as a, ResultsStore(Path(tmp) / "r.sqlite") as b:
                m = _Meter(n)
                run_local(plan, a, progress=False, on_result=m.on_result)
                local.append(m.done())
                m = _Meter(n)
                run_ray(plan, b, workers=args.workers, progress=False, on_result=m.on_result)
                remote.append(m.done())
                identical = identical and _results(a) == _results(b) and n == len(read_run(a).episodes()) == len(read_run(b).episodes())
    finally:
        if started:
            import ray

            ray.shutdown()
    (t_local, cpu_local), (t_ray, cpu_ray) = min(local), min(remote)
    out = {
        "benchmark": "runner", "env": "tabletop", "arm": "etts", "image_size": args.image_size,
        "episodes": n, "workers": args.workers, "cpus": usable_cpus(), "repeat": args.repeat,
        "local_s": round(t_local, 3), "ray_s": round(t_ray, 3), "ray_init_s": round(t_init, 3),
        "local_episodes_per_s": round(n / t_local, 3), "ray_episodes_per_s": round(n / t_ray, 3),
        "speedup": round(t_local / t_ray, 3), "speedup_with_init": round(t_local / (t_ray + t_init), 3),
        "identical_results": identical, "load_average_1min_at_end": round(os.getloadavg()[0], 2),
        "local_cpu_s": round(cpu_local, 3), "ray_cpu_s": round(cpu_ray, 3),
        "ray_cpu_overhead": round(cpu_ray / cpu_local - 1, 3) if cpu_local > 0 else None,
        "note": "ray_s includes actor start-up and env/model builds, not ray.init (ray_init_s); "
                "*_cpu_s: CPU seconds of every process involved (driver, raylet, GCS, workers)",
    }
    print(json.dumps(out))
    return 0 if identical else 1
