"""Running episodes: the worker (shared by the local and Ray runners) and the serial `local` runner.

An `EpisodeWorker` holds one env per distinct env config and builds each model once, sharing it
between arms whose sections are identical; a job names an arm, a task and an episode. Seeds come
from (seed, task, episode) only, so which worker runs a job, and in what order, does not change
its result. The driver (`run_local`, `etts.eval.ray_runner.run_ray`) plans jobs, writes every
result to the store as it arrives and shows progress.
"""

from __future__ import annotations

import json
import sys
import time
import traceback
from collections import Counter
from collections.abc import Callable, Collection, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from etts.config import to_dict
from etts.engine.chunks import Fill, StateModel, chunk_of, fill_chunk, resolve_fill
from etts.engine.tts_policy import TTSPolicy
from etts.eval.progress import Progress, size_line
from etts.eval.store import provenance
from etts.eval.store.binding import check_resume, write_config_yaml
from etts.eval.store.records import record_dict
from etts.eval.store.results import EpisodeKey, EpisodeResult, ResultsStore
from etts.policies.conventions import env_rollout
from etts.protocols import Env
from etts.spec.build import build_policy
from etts.spec.plan import RunConfig, RunPlan, episode_seeds
from etts.types import Observation, TaskSpec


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


def _frame(obs: Observation) -> np.ndarray:
    return np.asarray(obs.images.get("agentview", obs.image))


@dataclass(frozen=True)
class Chunking:
    """The chunked protocol of `replan` > 1: each query's chunk of `need` actions, filled as
    `etts serve` fills a reply (`etts.engine.chunks`), runs open loop."""

    need: int
    fill: Fill
    advance: StateModel | None = None


def run_episode(
    env: Env, tts: TTSPolicy, key: EpisodeKey, spec: TaskSpec, task_index: int, max_steps: int | None,
    frames: list[np.ndarray] | None = None, chunking: Chunking | None = None,
) -> EpisodeResult:
    """Runs one episode; any exception is caught and recorded as `status='error'`.

    Each query executes the policy's action (the rows of its chunk), or with `chunking` the first
    `need` rows of the query's filled chunk, before the next query.
    With `frames`, the agentview image of every observation (reset included) is appended to it.
    The episode's `info` is its task's `TaskSpec.info` plus the `episode_info` mapping of the last
    `StepResult.info` that has one (an env's per-episode outcome beyond success, e.g. SimplerEnv's
    partial success).
    """
    env_seed, policy_seed = episode_seeds(key.seed, task_index, key.episode)
    t0 = time.perf_counter()
    calls: Counter[str] = Counter()
    decisions: list[dict] = []
    steps, success = 0, False
    outcome: dict[str, Any] = {}
    limit = max_steps or spec.max_steps
    try:
        obs = env.reset(spec.name, key.episode, env_seed)
        if frames is not None:
            frames.append(_frame(obs))
        tts.reset(policy_seed)
        done = False
        while not done and steps < limit:
            if chunking is None:
                recs = [tts.step(obs)]
                rows = chunk_of(recs[0])
            else:
                recs, rows, _ = fill_chunk(tts, obs, chunking.need, chunking.fill, chunking.advance)
                rows = rows[: chunking.need]
            for rec in recs:
                calls.update(rec.calls)
                decisions.append(record_dict(rec, obs))
            for action in rows:
                res = env.step(action)
                obs, steps = res.observation, steps + 1
                if frames is not None:
                    frames.append(_frame(obs))
                success = success or res.success
                if isinstance(extra := res.info.get("episode_info"), Mapping):
                    outcome = dict(extra)
                done = res.done or steps >= limit
                if done:
                    break
        status, error = "ok", None
    except Exception:
        status, error = "error", traceback.format_exc()
    return EpisodeResult(
        key=key, success=success, steps=steps, status=status, wall_s=time.perf_counter() - t0,
        calls=dict(calls), instruction=spec.instruction, error=error, decisions=decisions,
        info={**spec.info, **outcome} or None,
    )


@dataclass(frozen=True)
class Job:
    """One episode to run: an arm, a task (with its index in the env) and an episode number."""

    arm: str
    task_index: int
    spec: TaskSpec
    episode: int
    seed: int = 42
    record_video: bool = False
    video_fps: int = 10

    @property
    def key(self) -> EpisodeKey:
        return EpisodeKey(self.arm, self.spec.name, self.episode, self.seed)


def _cache_key(section: str, cfg: Any) -> str:
    return section + ":" + json.dumps(to_dict(cfg), sort_keys=True, default=str)


class EpisodeWorker:
    """Runs jobs in one process (the local runner's, or one Ray actor).

    Args:
        arms: the plan's resolved arms by name.
    """

    def __init__(self, arms: Mapping[str, RunConfig]) -> None:
        self.arms = dict(arms)
        self._envs: dict[str, Env] = {}
        self._components: dict[str, Any] = {}
        self._policies: dict[str, TTSPolicy] = {}

    def env(self, arm: str) -> Env:
        key = _cache_key("env", self.arms[arm].env)
        if key not in self._envs:
            self._envs[key] = self.arms[arm].env.build()
        return self._envs[key]

    def _component(self, section: str, cfg: Any) -> Any:
        key = _cache_key(section, cfg)
        if key not in self._components:
            self._components[key] = cfg.build()
        return self._components[key]

    def policy(self, arm: str) -> TTSPolicy:
        if arm not in self._policies:
            self._policies[arm] = build_policy(self.arms[arm], self._component)
        return self._policies[arm]

    def chunking(self, arm: str) -> Chunking | None:
        """The arm's chunked protocol (`replan` > 1), its fill resolved for its policy."""
        cfg = self.arms[arm]
        if cfg.replan <= 1:
            return None
        rollout = env_rollout(cfg.env.type)
        advance = rollout.advance if rollout is not None else None
        return Chunking(cfg.replan, resolve_fill(cfg.chunk_fill, cfg.replan, self.policy(arm).policy, advance), advance)

    def tasks(self, arm: str) -> list[tuple[int, TaskSpec]]:
        """(index, spec) of the arm's tasks."""
        return select_tasks(self.env(arm), self.arms[arm].tasks)

    def run(self, job: Job) -> EpisodeResult:
        """Runs one job; a failure to build the arm's components is an error episode too."""
        cfg = self.arms[job.arm]
        frames: list[np.ndarray] | None = [] if job.record_video else None
        try:
            env, tts, chunking = self.env(job.arm), self.policy(job.arm), self.chunking(job.arm)
        except Exception:
            return EpisodeResult(job.key, False, 0, "error", 0.0, {}, job.spec.instruction, traceback.format_exc())
        res = run_episode(env, tts, job.key, job.spec, job.task_index, cfg.max_steps, frames, chunking)
        res.encode_steps()
        if frames:
            from etts.eval.videos import encode_mp4

            try:
                res.video = encode_mp4(frames, job.video_fps)
            except Exception:  # a broken encoder must not lose the episode
                res.error = (res.error or "") + "video encoding failed:\n" + traceback.format_exc()
        return res

    def close(self) -> None:
        for env in self._envs.values():
            env.close()
        self._envs.clear()


# ----------------------------------------------------------------------------- driver side


def plan_jobs(
    plan: RunPlan, tasks: Callable[[str], list[tuple[int, TaskSpec]]], done: set[EpisodeKey]
) -> list[Job]:
    """Every (arm, task, episode) not yet in `done`, episode-major so that every arm advances together."""
    jobs = []
    for arm, cfg in plan.arms.items():
        for ti, spec in tasks(arm):
            for r, seed in enumerate(cfg.repeat_seeds()):
                for k in range(cfg.episodes):
                    ep = cfg.first_episode + k
                    job = Job(arm, ti, spec, ep, seed, r == 0 and k < cfg.videos, cfg.video_fps)
                    if job.key not in done:
                        jobs.append(job)
    order = {a: i for i, a in enumerate(plan.arms)}
    return sorted(jobs, key=lambda j: (j.episode, j.task_index, order[j.arm]))


def start_run(
    plan: RunPlan, store: ResultsStore, tasks: Callable[[str], list[tuple[int, TaskSpec]]],
    resume: bool, retry_errors: bool = False, reset: Collection[str] = (),
) -> list[Job]:
    """Checks the plan against the store, then records the arms, the plan and `config.yaml`, and
    returns the jobs still to run.

    Nothing is written before every check passed: the arms' tasks exist, the store holds no
    episodes unless `resume`, and every arm it holds episodes of was recorded with the same
    episode config (`etts.eval.store.binding`). Arms in `reset` lose their episodes first.

    Raises:
        StoreMismatch: see `etts.eval.store.binding.check_resume`.
        KeyError: an arm names a task its env does not have.
    """
    for arm in plan.arms:
        tasks(arm)
    configs = {arm: to_dict(cfg) for arm, cfg in plan.arms.items()}
    check = check_resume(store.recorded_configs(), store.episode_counts(), configs, resume, reset, str(store.path))
    for line in check.warnings:
        print(f"etts: warning: {line}", file=sys.stderr)
    for arm in reset:
        for rel in store.reset_arm(arm):
            (store.path.parent / rel).unlink(missing_ok=True)
    if changed := provenance.record(store):
        print(f"etts: warning: {store.path} was started under other package versions ({'; '.join(changed)}); "
              "episodes run now may differ from the same episodes run then", file=sys.stderr)
    for pos, (arm, cfg) in enumerate(configs.items()):
        meta = plan.meta.get(arm)
        store.save_arm(arm, cfg, meta.__dict__ if meta else None, position=plan.positions.get(arm, pos))
    store.set_meta("plan", {
        "name": plan.base.name, "arms": list(plan.arms), "baseline": plan.baseline,
        "reference": plan.reference,
    })
    write_config_yaml(plan, store)
    jobs = plan_jobs(plan, tasks, store.finished(include_errors=not retry_errors))
    print(size_line(plan, tasks, len(plan_jobs(plan, tasks, set())), len(jobs)), file=sys.stderr, flush=True)
    return jobs


def record_result(store: ResultsStore, res: EpisodeResult) -> None:
    """Writes the episode's video (if any) under the run directory, then its rows, atomically."""
    if res.video:
        from etts.eval.videos import video_relpath

        rel = video_relpath(res.key)
        path = store.path.parent / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".part")
        tmp.write_bytes(res.video)
        tmp.replace(path)
        res.video_path = rel
    store.write(res)


def run_local(
    plan: RunPlan, store: ResultsStore, resume: bool = False, progress: bool = True,
    on_result: Callable[[EpisodeResult], None] | None = None, retry_errors: bool = False,
    reset: Collection[str] = (),
) -> list[EpisodeResult]:
    """Runs every unfinished episode serially in this process, writing each result as it ends.

    `reset` names arms whose recorded episodes are deleted and run again (`--reset-arm`).
    """
    worker = EpisodeWorker(plan.arms)
    try:
        jobs = start_run(plan, store, worker.tasks, resume, retry_errors, reset)
        results: list[EpisodeResult] = []
        with Progress(len(jobs), list(plan.arms), enabled=progress) as bar:
            for job in jobs:
                res = worker.run(job)
                record_result(store, res)
                res.video = None  # written; do not keep every video in memory
                results.append(res)
                bar.update(res)
                if on_result:
                    on_result(res)
        return results
    finally:
        worker.close()
