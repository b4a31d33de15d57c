"""Env throughput: steps per second of a vector of LIBERO workers (used by `etts bench env`)."""

from __future__ import annotations

import os
import time
from typing import Any

import numpy as np

from etts.envs.libero.vector import EnvVector


def _random_actions(rng: np.random.Generator, n: int) -> np.ndarray:
    """Small random OSC deltas with the gripper open: keeps the arm in the workspace for n steps."""
    a = rng.uniform(-0.3, 0.3, size=(n, 7))
    a[:, 3:6] *= 0.2
    a[:, 6] = -1.0
    return a


def _free_run(env: Any, task: str, steps: int, seed: int) -> dict[str, float]:
    """Worker side: reset, then step `steps` times; returns timings measured inside the worker."""
    t0 = time.perf_counter()
    env.reset(task, 0, seed)
    t1 = time.perf_counter()
    for a in _random_actions(np.random.default_rng(seed), steps):
        if env.step(a).done:
            env.reset(task, 0, seed)
    return {"reset_s": t1 - t0, "steps": steps, "step_s": time.perf_counter() - t1}


def run_bench(config: Any, workers: int, steps: int, mode: str = "lockstep", seed: int = 0,
              tasks: list[str] | None = None) -> dict[str, Any]:
    """Measures aggregate and per-worker env steps/s.

    Args:
        config: a `LiberoConfig`.
        workers: number of env processes.
        steps: control steps per worker (timed after the first reset).
        mode: `lockstep` (the parent sends one action to every worker per step and waits for all
            observations, as a batched policy would) or `free` (each worker loops on its own).
        seed: seeds the random actions.
        tasks: the task names the workers cycle through (default: the suite's first 10).

    Returns:
        A JSON-able dict with `steps_per_s`, `per_worker_steps_per_s` and the settings.
    """
    suite_tasks = tasks or [f"{config.suite}/{i}" for i in range(10)]
    t_start = time.perf_counter()
    with EnvVector(config, workers) as vec:
        t_up = time.perf_counter() - t_start
        tasks = [suite_tasks[i % len(suite_tasks)] for i in range(workers)]
        if mode == "free":
            results = dict(vec.map(_free_run, [(tasks[i], steps, seed + i) for i in range(workers)]))
            per = [results[i]["steps"] / results[i]["step_s"] for i in range(workers)]
            wall = max(r["step_s"] for r in results.values())
            reset_s = float(np.mean([r["reset_s"] for r in results.values()]))
        else:
            t0 = time.perf_counter()
            vec.reset({i: (tasks[i], 0, seed + i) for i in range(workers)})
            reset_s = time.perf_counter() - t0
            acts = [_random_actions(np.random.default_rng(seed + i), steps) for i in range(workers)]
            t0 = time.perf_counter()
            for k in range(steps):
                out = vec.step({i: acts[i][k] for i in range(workers)})
                done = {i: (tasks[i], 0, seed + i) for i, r in out.items() if r.done}
                if done:
                    vec.reset(done)
            wall = time.perf_counter() - t0
            per = [steps / wall] * workers
    return {
        "env": config.type,
        "suite": config.suite,
        "tasks": suite_tasks[:workers],
        "workers": workers,
        "mode": mode,
        "size": config.image_size,
        "cameras": list(config.cameras),
        "steps_per_worker": steps,
        "steps_per_s": round(workers * steps / wall, 2),
        "per_worker_steps_per_s": [round(p, 2) for p in per],
        "first_reset_s": round(reset_s, 2),
        "startup_s": round(t_up, 2),
        "render": {
            "msaa": config.msaa,
            "shadow_size": config.shadow_size,
            "shadows": config.shadows,
            "reflections": config.reflections,
            "skybox": config.skybox,
            "mesh_detail": config.mesh_detail,
        },
        "load_avg_1m": round(os.getloadavg()[0], 2),
    }
