"""The serial (`local`) runner: arms × tasks × episodes into a resumable results store."""

from __future__ import annotations

import sys
import time
import traceback
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from etts.config import to_dict
from etts.engine.tts_policy import TTSPolicy
from etts.eval.records import record_dict
from etts.eval.spec import RunConfig, RunPlan, episode_seeds
from etts.eval.store import EpisodeKey, EpisodeResult, ResultsStore
from etts.protocols import Env
from etts.types import TaskSpec


def build_policy(cfg: RunConfig) -> TTSPolicy:
    """Builds the policy, verifiers, advisor and strategy of one arm into a TTSPolicy."""
    return TTSPolicy(
        policy=cfg.policy.build(),
        strategy=cfg.strategy.build(),
        reasoning_verifier=cfg.verifier.build(),
        action_verifier=cfg.action_verifier.build(),
        advisor=cfg.advisor.build(),
        seed=cfg.seed,
    )


def select_tasks(env: Env, names: list[str]) -> list[tuple[int, TaskSpec]]:
    """(index, spec) of the requested tasks, in env order when `names` is empty."""
    specs = env.tasks()
    if not names:
        return list(enumerate(specs))
    by_name = {s.name: (i, s) for i, s in enumerate(specs)}
    missing = [n for n in names if n not in by_name]
    if missing:
        raise KeyError(f"unknown task(s) {missing} (available: {', '.join(by_name)})")
    return [by_name[n] for n in names]


def run_episode(
    env: Env, tts: TTSPolicy, key: EpisodeKey, spec: TaskSpec, task_index: int, max_steps: int | None
) -> EpisodeResult:
    """Runs one episode; any exception is caught and recorded as `status='error'`."""
    env_seed, policy_seed = episode_seeds(key.seed, task_index, key.episode)
    t0 = time.perf_counter()
    calls: Counter[str] = Counter()
    decisions: list[dict] = []
    steps, success = 0, False
    limit = max_steps or spec.max_steps
    try:
        obs = env.reset(spec.name, key.episode, env_seed)
        tts.reset(policy_seed)
        done = False
        while not done and steps < limit:
            rec = tts.step(obs)
            calls.update(rec.calls)
            decisions.append(record_dict(rec))
            chunk = np.asarray(rec.decision.action)
            for action in chunk.reshape(-1, chunk.shape[-1]) if chunk.ndim > 1 else [chunk]:
                res = env.step(action)
                obs, steps = res.observation, steps + 1
                success = success or res.success
                done = res.done or steps >= limit
                if done:
                    break
        status, error = "ok", None
    except Exception:
        status, error = "error", traceback.format_exc()
    return EpisodeResult(
        key=key, success=success, steps=steps, status=status, wall_s=time.perf_counter() - t0,
        calls=dict(calls), instruction=spec.instruction, error=error, decisions=decisions,
    )


@dataclass
class Job:
    arm: str
    task_index: int
    spec: TaskSpec
    episode: int


def plan_jobs(plan: RunPlan, env: Env, done: set[EpisodeKey]) -> list[Job]:
    """Every (arm, task, episode) of the plan not yet in `done`."""
    jobs = []
    for arm, cfg in plan.arms.items():
        for ti, spec in select_tasks(env, cfg.tasks):
            for ep in range(cfg.episodes):
                if EpisodeKey(arm, spec.name, ep, cfg.seed) not in done:
                    jobs.append(Job(arm, ti, spec, ep))
    return jobs


def run_local(
    plan: RunPlan, store: ResultsStore, resume: bool = False, progress: bool = True,
    on_result: Callable[[EpisodeResult], None] | None = None,
) -> list[EpisodeResult]:
    """Runs every unfinished episode serially, one env per arm config, writing each result."""
    env = plan.base.env.build()
    try:
        done = store.finished()
        if not resume and done:
            raise RuntimeError(
                f"{store.path} already holds {len(done)} episodes; pass --resume to continue it "
                "or choose another --out"
            )
        jobs = plan_jobs(plan, env, done)
        for arm, cfg in plan.arms.items():
            store.save_arm(arm, to_dict(cfg))
        policies: dict[str, TTSPolicy] = {}
        results: list[EpisodeResult] = []
        bar = _progress(len(jobs), progress)
        wins: Counter[str] = Counter()
        seen: Counter[str] = Counter()
        for job in jobs:
            cfg = plan.arms[job.arm]
            if job.arm not in policies:
                policies[job.arm] = build_policy(cfg)
            key = EpisodeKey(job.arm, job.spec.name, job.episode, cfg.seed)
            res = run_episode(env, policies[job.arm], key, job.spec, job.task_index, cfg.max_steps)
            store.write(res)
            results.append(res)
            seen[job.arm] += 1
            wins[job.arm] += int(res.success)
            if on_result:
                on_result(res)
            if bar is not None:
                bar.set_postfix_str(" ".join(f"{a}={wins[a]}/{seen[a]}" for a in seen), refresh=False)
                bar.update(1)
        if bar is not None:
            bar.close()
        return results
    finally:
        env.close()


def _progress(total: int, enabled: bool) -> Any:
    if not enabled or total == 0:
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc="episodes", unit="ep", file=sys.stderr, dynamic_ncols=True)
