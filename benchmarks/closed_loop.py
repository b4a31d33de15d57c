"""Closed-loop LIBERO episodes of an `embedded_ecot` checkpoint.

One reasoning and one action per step (the `base` arm), on bundled evaluation init states (demos
use random placements, so these states were never trained on).

    python benchmarks/closed_loop.py --checkpoint RUN/model --tasks 0,1 --episodes 3
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--checkpoint", required=True)
    p.add_argument("--suite", default="libero_object")
    p.add_argument("--tasks", default="0,1")
    p.add_argument("--episodes", type=int, default=3)
    p.add_argument("--start", type=int, default=0)
    p.add_argument("--reasoning-temperature", type=float, default=0.0)
    p.add_argument("--action-temperature", type=float, default=0.0)
    p.add_argument("--max-steps", type=int, default=0)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)

    from etts.envs.libero import LiberoConfig
    from etts.policies.embedded import EmbeddedECoTConfig
    from etts.types import Prompt

    policy = EmbeddedECoTConfig(checkpoint=args.checkpoint, reasoning_temperature=args.reasoning_temperature,
                                action_temperature=args.action_temperature).build()
    env = LiberoConfig(suite=args.suite, image_size=128, init="bundled", max_steps=args.max_steps).build()
    rng = np.random.default_rng(args.seed)
    rows = []
    for t in [int(x) for x in args.tasks.split(",")]:
        for ep in range(args.start, args.start + args.episodes):
            t0 = time.perf_counter()
            obs = env.reset(f"{args.suite}/{t}", ep, args.seed)
            policy.reset()
            prompt, steps, success = Prompt(obs.instruction), 0, False
            phases: list[tuple[int, object]] = []
            while True:
                trace = policy.sample_reasoning(obs, prompt, 1, rng)[0]
                action = policy.sample_actions(obs, prompt, trace, 1, rng)[0]
                sub = trace.fields.get("subtask")
                if not phases or phases[-1][1] != sub:
                    phases.append((steps, sub))
                res = env.step(action)
                obs, steps = res.observation, steps + 1
                if res.done:
                    success = res.success
                    break
            rows.append({"task": t, "episode": ep, "success": success, "steps": steps,
                         "wall_s": round(time.perf_counter() - t0, 1), "subtasks": phases[:12]})
            print(json.dumps(rows[-1]), flush=True)
    env.close()
    print(json.dumps({"successes": sum(r["success"] for r in rows), "episodes": len(rows)}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
