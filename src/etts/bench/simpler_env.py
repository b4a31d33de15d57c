"""Env throughput of SimplerEnv (`etts bench env --env simpler`): steps per second per worker.

Each worker is one `SimplerEnv` (its own SimplerEnv process); a thread per worker drives it, so the
workers run in parallel as the runner's workers would. Every step renders the visual-matching image
and resizes it to the policy's input size. Timed after each worker's first reset (which makes the
task's scene); the JSON also reports that reset and the worker's start.
"""

from __future__ import annotations

import os
import threading
import time
from typing import Any

import numpy as np

#: a Bridge-format action that keeps the arm near its start: small random deltas, gripper open
_SCALE = np.array([0.01, 0.01, 0.01, 0.02, 0.02, 0.02])


def _actions(rng: np.random.Generator, n: int) -> np.ndarray:
    a = np.zeros((n, 7))
    a[:, :6] = rng.normal(0.0, 1.0, (n, 6)) * _SCALE
    a[:, 6] = 1.0
    return a


def _worker(config: Any, task: str, steps: int, seed: int, out: dict[str, Any]) -> None:
    try:
        t0 = time.perf_counter()
        env = config.build()
        t1 = time.perf_counter()
        try:
            env.reset(task, 0, seed)
            t2 = time.perf_counter()
            resets = 0
            for a in _actions(np.random.default_rng(seed), steps):
                if env.step(a).done:
                    env.reset(task, 0, seed)
                    resets += 1
            t3 = time.perf_counter()
            spec = next(s for s in env.tasks() if s.name == task)
            out.update(start_s=t1 - t0, first_reset_s=t2 - t1, step_s=t3 - t2, resets=resets,
                       renderer=env.renderer, stand_ins=[s["asset"] for s in spec.info["stand_ins"]])
        finally:
            env.close()
    except Exception as e:  # reported in the JSON, not lost in a thread
        out["error"] = f"{type(e).__name__}: {e}"


def run_bench(config: Any, tasks: list[str], workers: int, steps: int, seed: int = 0) -> dict[str, Any]:
    """Steps/s of `workers` SimplerEnv workers, worker i on `tasks[i % len(tasks)]`.

    Args:
        config: a `SimplerConfig`.
        tasks: task names the workers cycle through.
        workers: parallel envs.
        steps: control steps per worker (episode ends reset inside the timed loop, as in a run).
        seed: seeds the actions and resets.

    Returns:
        A JSON-able dict: `steps_per_s` (all workers), `per_worker_steps_per_s`, per-worker
        `first_reset_s` and `start_s`, the renderer and the stand-ins.
    """
    results: list[dict[str, Any]] = [{} for _ in range(workers)]
    threads = [threading.Thread(target=_worker, args=(config, tasks[i % len(tasks)], steps, seed + i, results[i]))
               for i in range(workers)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    errors = [r["error"] for r in results if "error" in r]
    if errors:
        raise RuntimeError(f"SimplerEnv bench failed: {errors[0]}")
    per = [steps / r["step_s"] for r in results]
    return {
        "env": "simpler",
        "tasks": [tasks[i % len(tasks)] for i in range(workers)],
        "workers": workers,
        "size": config.image_size,
        "camera": "3rd_view_camera (640x480 rendered, resized to size)",
        "steps_per_worker": steps,
        "steps_per_s": round(sum(per), 2),
        "per_worker_steps_per_s": [round(p, 2) for p in per],
        "first_reset_s": [round(r["first_reset_s"], 2) for r in results],
        "start_s": [round(r["start_s"], 2) for r in results],
        "episode_resets": [r["resets"] for r in results],
        "renderer": results[0]["renderer"],
        "stand_ins": sorted({s for r in results for s in r["stand_ins"]}),
        "cpu_count": os.cpu_count(),
        "load_avg_1m": round(os.getloadavg()[0], 2),
    }
