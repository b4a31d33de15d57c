"""`etts expert` and `etts data demos`: scripted-expert evaluation and demonstration writing."""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from typing import Any

from etts.protocols import ReasoningPolicy


def _task_list(spec: str, n: int = 10) -> list[int]:
    if spec == "all":
        return list(range(n))
    return [int(x) for x in spec.split(",") if x != ""]


def _expert_episode(env: Any, task: str, episode: int, seed: int) -> dict[str, Any]:
    from etts.envs.libero.expert import run_episode

    try:
        return run_episode(env, task, episode, seed)
    except NotImplementedError as e:
        return {"task": task, "episode": episode, "success": False, "steps": 0, "error": str(e)}


def expert_main(argv: list[str]) -> int:
    """`etts expert --suite S --task T --episodes N`: success counts of the scripted expert (JSON)."""
    p = argparse.ArgumentParser(prog="etts expert", description=expert_main.__doc__)
    p.add_argument("--suite", default="libero_object")
    p.add_argument("--task", default="0", help="task index, comma list, or 'all'")
    p.add_argument("--episodes", type=int, default=50, help="init states 0..N-1 (bundled) per task")
    p.add_argument("--start", type=int, default=0, help="first init state")
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--render", action="store_true", help="render cameras too (slower; the expert does not need them)")
    p.add_argument("--order", choices=("task", "episode"), default="task", help="episode: init states 0-4 of every task first, then 5-9, ...")
    args = p.parse_args(argv)

    from etts.envs.libero import LiberoConfig
    from etts.envs.libero.vector import EnvVector

    config = LiberoConfig(suite=args.suite, cameras=("agentview", "wrist") if args.render else ())
    tasks = _task_list(args.task)
    episodes = range(args.start, args.start + args.episodes)
    items = [(f"{args.suite}/{t}", e, args.seed) for t in tasks for e in episodes]
    if args.order == "episode":  # blocks of 5 init states per task: few task switches (each reloads the scene)
        blocks = [episodes[i : i + 5] for i in range(0, len(episodes), 5)]
        items = [(f"{args.suite}/{t}", e, args.seed) for b in blocks for t in tasks for e in b]
    per: dict[str, dict[str, Any]] = {f"{args.suite}/{t}": {"successes": 0, "episodes": 0, "failed": [], "steps": []} for t in tasks}
    t0 = time.perf_counter()
    with EnvVector(config, args.workers) as vec:
        for _, r in vec.map(_expert_episode, items):
            row = per[r["task"]]
            row["episodes"] += 1
            row["successes"] += int(r["success"])
            row["steps"].append(r["steps"])
            if not r["success"]:
                row["failed"].append(r["episode"])
            if "error" in r:
                row["error"] = r["error"]
            print(f"{r['task']} ep {r['episode']}: {'ok' if r['success'] else 'FAIL'} ({r['steps']} steps)", file=sys.stderr, flush=True)
            if row["episodes"] == args.episodes:
                print(json.dumps(_row(r["task"], row)), flush=True)
    total = sum(r["successes"] for r in per.values())
    n = sum(r["episodes"] for r in per.values())
    summary = {
        "suite": args.suite,
        "successes": total,
        "episodes": n,
        "success_rate": round(total / max(n, 1), 4),
        "per_task": {k: v["successes"] for k, v in per.items()},
        "wall_s": round(time.perf_counter() - t0, 1),
    }
    print(json.dumps(summary))
    return 0


def _row(task: str, row: dict[str, Any]) -> dict[str, Any]:
    out = {
        "task": task,
        "successes": row["successes"],
        "episodes": row["episodes"],
        "success_rate": round(row["successes"] / max(row["episodes"], 1), 4),
        "mean_steps": round(sum(row["steps"]) / max(len(row["steps"]), 1), 1),
        "failed": sorted(row["failed"]),
    }
    if "error" in row:
        out["error"] = row["error"]
    return out


def takeover_policy(checkpoint: str) -> ReasoningPolicy:
    """The policy that drives before the expert takes over (`--takeover`): the embedded policy at `checkpoint`."""
    from etts.policies.embedded import EmbeddedECoTConfig

    return EmbeddedECoTConfig(checkpoint=checkpoint).build()


def demos_main(argv: list[str]) -> int:
    """`etts data demos --suite S --tasks ... --episodes N --out DIR`: expert demos in LIBERO's HDF5 layout."""
    p = argparse.ArgumentParser(prog="etts data demos", description=demos_main.__doc__)
    p.add_argument("--suite", default="libero_object")
    p.add_argument("--tasks", default="all", help="task indices (comma list) or 'all'")
    p.add_argument("--episodes", type=int, default=50, help="successful demos per task")
    p.add_argument("--out", required=True)
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    p.add_argument("--size", type=int, default=128)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--max-attempts", type=float, default=2.0, help="attempts per demo before giving up (x episodes)")
    p.add_argument("--noise", type=float, default=0.0,
                   help="DART: std of correlated noise added to executed translations (recorded actions stay clean)")
    p.add_argument("--takeover", default="", help="embedded-policy checkpoint that drives first; the expert's recovery is recorded")
    p.add_argument("--takeover-steps", type=int, default=80, help="the policy drives a random MIN..N steps")
    p.add_argument("--takeover-min", type=int, default=0, help="the fewest steps the policy drives (MIN)")
    p.add_argument("--record-steps", type=int, default=0,
                   help="keep only the first N expert steps after a takeover, finished or not (labelled on-policy states)")
    args = p.parse_args(argv)
    if args.record_steps and not args.takeover:
        p.error("--record-steps keeps the expert's first steps after a takeover: it needs --takeover CKPT")

    from etts.data.demos import collect_demos

    summary = collect_demos(
        suite=args.suite,
        tasks=_task_list(args.tasks),
        episodes=args.episodes,
        out_dir=args.out,
        workers=args.workers,
        image_size=args.size,
        seed=args.seed,
        max_attempts=args.max_attempts,
        noise=args.noise,
        takeover=args.takeover,
        takeover_steps=args.takeover_steps,
        record_steps=args.record_steps,
        takeover_min=args.takeover_min,
        load_policy=takeover_policy,
    )
    print(json.dumps(summary))
    return 0
