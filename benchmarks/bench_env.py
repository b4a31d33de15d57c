"""What each LIBERO render option buys: env steps/s of one in-process env, options added one by one.

Run: `python benchmarks/bench_env.py [--steps 30] [--size 128]` (one JSON line per setting). Pin the
rasteriser to one thread (`LP_NUM_THREADS=1`) to measure what one env worker of `EnvVector` gets.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from etts.envs.libero import LiberoConfig

SETTINGS = [
    ("libero defaults (msaa 4, shadow map 4096, flags on, full meshes)", {"msaa": 4, "shadow_size": 4096, "shadows": True, "reflections": True, "skybox": True, "mesh_detail": 1.0}),
    ("msaa 0", {"msaa": 0, "shadow_size": 4096, "shadows": True, "reflections": True, "skybox": True, "mesh_detail": 1.0}),
    ("+ shadow map 0", {"msaa": 0, "shadow_size": 0, "shadows": True, "reflections": True, "skybox": True, "mesh_detail": 1.0}),
    ("+ shadow/reflection/skybox flags off", {"mesh_detail": 1.0}),
    ("+ mesh_detail 0.5", {"mesh_detail": 0.5}),
    ("+ mesh_detail 0.2 (default)", {"mesh_detail": 0.2}),
    ("+ mesh_detail 0.1", {"mesh_detail": 0.1}),
    ("no cameras (physics only)", {"cameras": ()}),
]


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--steps", type=int, default=30)
    p.add_argument("--size", type=int, default=128)
    p.add_argument("--task", default="libero_object/0")
    args = p.parse_args()
    rng = np.random.default_rng(0)
    actions = rng.uniform(-0.3, 0.3, size=(args.steps, 7))
    actions[:, 6] = -1.0
    for name, kw in SETTINGS:
        env = LiberoConfig(suite=args.task.split("/")[0], image_size=args.size, **kw).build()
        env.reset(args.task, 0, 0)
        t0 = time.perf_counter()
        for a in actions:
            env.step(a)
        rate = args.steps / (time.perf_counter() - t0)
        env.close()
        print(json.dumps({"setting": name, "steps_per_s": round(rate, 2), "load_avg_1m": round(os.getloadavg()[0], 2)}), flush=True)


if __name__ == "__main__":
    main()
