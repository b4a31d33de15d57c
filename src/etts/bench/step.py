"""`etts bench step CONFIG --arm A`: where a control step's time goes, as JSON (the last line).

Runs the arm's first episodes in this process, as the runner runs them, and splits each control
step's wall time into: the env step (and, where the env reports them, its physics and each camera's
render), the policy's forward passes, the reasoning verifier, the action verifier, the advisor, the
engine's own work, the rest of the runner's loop (`other`: turning each step into its record), and,
per episode, encoding the steps for the store (`store_encode`), writing them (`store_write`), and
pickling the result as a Ray worker sends it (`ipc`). Times are per control step (ms, mean over
every step of every episode), with each part's share of the step; nothing is written outside a
temporary directory.

    etts bench step default --arm base --episodes 3
    etts bench step tabletop --arm etts --set env.max_steps=40
"""

from __future__ import annotations

import argparse
import json
import pickle
import sys
import tempfile
import time
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

#: the step-record timing keys, under the names the profile reports them by
MODEL_PARTS = {"policy": "policy", "reasoning_verifier": "reasoning_verifier", "action_verifier": "action_verifier",
               "feedback": "advisor", "engine": "engine"}


class TimedEnv:
    """Wraps an env: the wall time of each `step` (and the env's own `last_timings`, if it keeps them)."""

    def __init__(self, env: Any, totals: defaultdict[str, float]) -> None:
        self.env, self.totals = env, totals

    def __getattr__(self, name: str) -> Any:
        return getattr(self.env, name)

    def reset(self, task: str, episode: int, seed: int) -> Any:
        return self.env.reset(task, episode, seed)

    def step(self, action: np.ndarray) -> Any:
        t0 = time.perf_counter()
        res = self.env.step(action)
        self.totals["env_step"] += time.perf_counter() - t0
        for k, v in (getattr(self.env, "last_timings", None) or {}).items():
            self.totals[f"env/{k}"] += float(v)
        return res


def profile(config: str, arm: str | None, episodes: int, overrides: list[str]) -> dict[str, Any]:
    """Runs `episodes` episodes of the arm (its tasks in turn) and returns the step profile."""
    from etts.eval.runner import run_episode
    from etts.eval.store import EpisodeKey, ResultsStore
    from etts.spec.build import build_policy
    from etts.spec.plan import load_plan, select_arm

    # the whole plan: a profiled arm needs no baseline beside it
    name, cfg = select_arm(load_plan(config, overrides), arm, config)
    totals: defaultdict[str, float] = defaultdict(float)
    env = TimedEnv(cfg.env.build(), totals)
    tts = build_policy(cfg)
    specs = [s for s in env.tasks() if not cfg.tasks or s.name in cfg.tasks]
    steps = queries = 0
    successes = 0
    t_all = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp, ResultsStore(Path(tmp) / "results.sqlite") as store:
        for k in range(episodes):
            spec = specs[k % len(specs)]
            key = EpisodeKey(name, spec.name, cfg.first_episode + k // len(specs), cfg.seed)
            t0 = time.perf_counter()
            res = run_episode(env, tts, key, spec, specs.index(spec), cfg.max_steps)
            totals["episode"] += time.perf_counter() - t0
            if res.status != "ok":
                raise RuntimeError(f"episode {key} failed: {(res.error or '').strip().splitlines()[-1:]}")
            steps, queries, successes = steps + res.steps, queries + len(res.decisions), successes + res.success
            _model_times(res.decisions, totals)
            t0 = time.perf_counter()
            res.encode_steps()
            totals["store_encode"] += time.perf_counter() - t0
            t0 = time.perf_counter()
            store.write(res)
            totals["store_write"] += time.perf_counter() - t0
            t0 = time.perf_counter()
            pickle.dumps(res)
            totals["ipc"] += time.perf_counter() - t0
    env.close()
    return _summary(config, name, episodes, steps, queries, successes, totals, time.perf_counter() - t_all)


def _model_times(decisions: Sequence[dict[str, Any]], totals: defaultdict[str, float]) -> None:
    for d in decisions:
        timings = d.get("timings") or {}
        for key, part in MODEL_PARTS.items():
            totals[part] += float(timings.get(key, 0.0))
        totals["tts_total"] += float(timings.get("total", 0.0))


def _summary(config: str, arm: str, episodes: int, steps: int, queries: int, successes: int,
             totals: defaultdict[str, float], wall: float) -> dict[str, Any]:
    per = {k: 1e3 * v / max(steps, 1) for k, v in sorted(totals.items())}
    step_ms = 1e3 * totals["episode"] / max(steps, 1)
    parts = ["env_step", *MODEL_PARTS.values()]
    accounted = sum(per.get(p, 0.0) for p in parts)
    per["other"] = max(step_ms - accounted, 0.0)
    share = {k: round(per.get(k, 0.0) / step_ms, 4) if step_ms else 0.0 for k in [*parts, "other"]}
    return {
        "benchmark": "step", "config": config, "arm": arm, "episodes": episodes, "steps": steps,
        "queries": queries, "successes": successes, "step_ms": step_ms, "per_step_ms": per, "share": share,
        "wall_s": wall,
    }


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="etts bench step", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("config", help="YAML file or bundled config")
    p.add_argument("--arm", default=None, help="the arm to profile (default: the config's last)")
    p.add_argument("--episodes", type=int, default=2, help="episodes to run (the arm's tasks in turn)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--out", default=None, help="also write the JSON to this file")
    return p


def main(argv: list[str]) -> int:
    """`etts bench step`."""
    args = _parser().parse_args(argv)
    if args.episodes < 1:
        print("etts bench step: error: --episodes must be >= 1", file=sys.stderr)
        return 2
    from etts.config import ConfigError

    try:
        out = profile(args.config, args.arm, args.episodes, args.overrides)
    except (ConfigError, KeyError, ValueError) as e:
        print(f"etts bench step: error: {e}", file=sys.stderr)
        return 2
    text = json.dumps(out)
    if args.out:
        Path(args.out).write_text(text + "\n")
    print(text)
    return 0
