"""`etts expert`, `etts data demos` and `etts eval oracle`: scripted-expert evaluation,
demonstration writing, and where the LIBERO oracles' expert takeover finishes a task.

Each command's settings are one config dataclass (`ExpertConfig`, `DemosConfig`,
`OracleConfig`): a flag per setting, `--config FILE.yaml` and `--set key=value` (`etts.command`).
"""

from __future__ import annotations

import json
import os
import sys
import time
from dataclasses import dataclass, field
from typing import Any, Literal

from etts.command import Indices, index_list, parse_command
from etts.config import ConfigError, knob
from etts.protocols import ReasoningPolicy

#: Tasks `all` stands for: the 10 of a LIBERO suite.
SUITE_TASKS = 10


@dataclass
class ExpertConfig:
    """`etts expert` (flags, `--config FILE.yaml` or `--set`)."""

    suite: str = knob("libero_object", doc="LIBERO suite")
    task: Indices = field(default="0", metadata={"doc": "task index, comma list, or 'all'"})
    episodes: int = knob(50, ge=0, doc="init states 0..N-1 (bundled) per task")
    start: int = knob(0, ge=0, doc="first init state")
    workers: int = knob(1, ge=0, doc="env processes (0: one per core)")
    seed: int = knob(0, doc="env seed")
    render: bool = knob(False, doc="render cameras too (slower; the expert does not need them)")
    order: Literal["task", "episode"] = knob("task", doc="episode: init states 0-4 of every task first, then 5-9, ...")

    def __post_init__(self) -> None:
        index_list(self.task, "task", SUITE_TASKS)


@dataclass
class DemosConfig:
    """`etts data demos` (flags, `--config FILE.yaml` or `--set`)."""

    suite: str = knob("libero_object", doc="LIBERO suite")
    tasks: Indices = field(default="all", metadata={"doc": "task indices (comma list) or 'all'"})
    episodes: int = knob(50, ge=1, doc="successful demos per task")
    out: str = knob("", doc="output folder (one HDF5 file per task)")
    workers: int = knob(0, ge=0, doc="env processes (0: one per core)")
    size: int = knob(128, ge=16, le=1024, doc="image height and width (px)")
    seed: int = knob(0, doc="env seed")
    max_attempts: float = knob(2.0, gt=0, doc="attempts per demo before giving up (x episodes)")
    noise: float = knob(0.0, ge=0, doc="DART: std of correlated noise added to executed translations "
                                        "(recorded actions stay clean)")
    takeover: str = knob("", doc="embedded-policy checkpoint that drives first; the expert's recovery is recorded")
    takeover_steps: int = knob(80, ge=0, doc="the policy drives a random MIN..N steps")
    takeover_min: int = knob(0, ge=0, doc="the fewest steps the policy drives (MIN)")
    record_steps: int = knob(0, ge=0, doc="keep only the first N expert steps after a takeover, finished or not "
                                          "(labelled on-policy states)")

    def __post_init__(self) -> None:
        index_list(self.tasks, "tasks", SUITE_TASKS)
        if self.record_steps and not self.takeover:
            raise ConfigError("--record-steps keeps the expert's first steps after a takeover: it needs --takeover CKPT")


@dataclass
class OracleConfig:
    """`etts eval oracle` (flags, `--config FILE.yaml` or `--set`)."""

    suite: str = knob("libero_object", doc="LIBERO suite")
    tasks: Indices = field(default="0,1,2,3,4,5,6,7,8,9", metadata={"doc": "task indices (comma list) or 'all'"})
    states: Indices = field(default="40,41", metadata={"doc": "bundled init states (comma list)"})

    def __post_init__(self) -> None:
        index_list(self.tasks, "tasks", SUITE_TASKS)
        index_list(self.states, "states")


def _expert_episode(env: Any, task: str, episode: int, seed: int) -> dict[str, Any]:
    from etts.envs.libero.expert import run_episode

    try:
        return run_episode(env, task, episode, seed)
    except NotImplementedError as e:
        return {"task": task, "episode": episode, "success": False, "steps": 0, "error": str(e)}


def expert_args(argv: list[str]) -> ExpertConfig:
    """`etts expert`'s settings from its arguments; exits 2 naming a bad key or value."""
    return parse_command("etts expert", expert_main.__doc__ or "", ExpertConfig, argv)


def expert_main(argv: list[str]) -> int:
    """`etts expert --suite S --task T --episodes N`: success counts of the scripted expert (JSON)."""
    args = expert_args(argv)
    from etts.envs.libero import LiberoConfig
    from etts.envs.libero.vector import EnvVector

    config = LiberoConfig(suite=args.suite, cameras=("agentview", "wrist") if args.render else ())
    tasks = index_list(args.task, "task", SUITE_TASKS)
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


def demos_args(argv: list[str]) -> DemosConfig:
    """`etts data demos`'s settings from its arguments; exits 2 naming a bad key or value."""
    return parse_command("etts data demos", demos_main.__doc__ or "", DemosConfig, argv, required=("out",))


def demos_main(argv: list[str]) -> int:
    """`etts data demos --suite S --tasks ... --episodes N --out DIR`: expert demos in LIBERO's HDF5 layout."""
    args = demos_args(argv)
    from etts.data.demos import collect_demos

    summary = collect_demos(
        suite=args.suite,
        tasks=index_list(args.tasks, "tasks", SUITE_TASKS),
        episodes=args.episodes,
        out_dir=args.out,
        workers=args.workers or os.cpu_count() or 1,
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


def oracle_args(argv: list[str], prog: str = "etts eval oracle") -> OracleConfig:
    """`etts eval oracle`'s settings from its arguments; exits 2 naming a bad key or value."""
    return parse_command(prog, (oracle_main.__doc__ or "").split("\n\n")[0], OracleConfig, argv)


def oracle_main(argv: list[str], prog: str = "etts eval oracle") -> int:
    """`etts eval oracle --suite S --tasks 0,1 --states 40,41`: can the LIBERO oracles judge these
    tasks? Which init states the expert takeover they judge by finishes (JSON).

    The takeover is asked at every step and followed alone (`etts.envs.libero.labels.takeover_succeeds`).
    Printed: one JSON line with the successes per task and the total. Where it fails, the
    `libero_oracle` modules are no judge of that task and an oracle arm's score is no upper bound.
    """
    args = oracle_args(argv, prog)
    from etts.envs.libero import LiberoConfig, suite_max_steps
    from etts.envs.libero.labels import takeover_succeeds

    tasks = index_list(args.tasks, "tasks", SUITE_TASKS)
    states = index_list(args.states, "states")
    env = LiberoConfig(suite=args.suite, cameras=()).build()
    try:
        done = {t: [takeover_succeeds(env, f"{args.suite}/{t}", s, suite_max_steps(args.suite)) for s in states]
                for t in tasks}
    finally:
        env.close()
    print(json.dumps({"suite": args.suite, "states": states, "succeeded": {t: sum(d) for t, d in done.items()},
                      "total": f"{sum(map(sum, done.values()))}/{len(tasks) * len(states)}"}))
    return 0
