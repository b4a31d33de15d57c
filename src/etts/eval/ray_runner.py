"""The `ray` runner: the same jobs as `run_local`, spread over Ray actors.

Each actor is one `EpisodeWorker`: it builds its env(s) and models once and keeps them for every
episode it is given, so a VLM is loaded once per worker, not once per episode. The driver keeps
two jobs in flight per actor (one running, one queued, so no actor idles while the driver writes
a result), and writes every result to the store as it arrives. Seeds depend only on
(seed, task, episode), so results equal the local runner's.

An actor that dies (a simulator segfault, an out-of-memory kill) is replaced by a fresh one; the
jobs it held run again, and an episode that kills two actors is recorded as an error with the
Ray error.
"""

from __future__ import annotations

import contextlib
import os
import traceback
from collections import deque
from collections.abc import Callable, Collection
from typing import Any

from etts.eval.progress import Progress
from etts.eval.runner import EpisodeWorker, Job, record_result, start_run
from etts.eval.spec import RunPlan
from etts.eval.store import EpisodeResult, ResultsStore
from etts.types import TaskSpec

IN_FLIGHT = 2


def _ray() -> Any:
    try:
        import ray
    except ImportError as e:  # pragma: no cover - ray is in the CI extras
        raise RuntimeError("the ray runner needs Ray: pip install 'etts[ray]'") from e
    return ray


def usable_cpus() -> int:
    """CPUs this process may run on (the affinity mask: `taskset`, container limits), else os.cpu_count()."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not on Linux
        return os.cpu_count() or 1


def init_ray(workers: int | None = None, address: str | None = None) -> bool:
    """Starts a local Ray (or connects to `address`) unless one is running; True if started here."""
    ray = _ray()
    if ray.is_initialized():
        return False
    if address:
        ray.init(address=address, log_to_driver=False, configure_logging=False)
    else:
        cpus = max(workers or 0, usable_cpus())
        # Ray nices its workers to 15 by default; episodes are the work here, and niced workers
        # starve (and lose to the local runner) as soon as anything else shares the CPUs.
        ray.init(num_cpus=cpus, include_dashboard=False, log_to_driver=False, configure_logging=False,
                 _system_config={"worker_niceness": 0})
    return True


def _error(job: Job, exc: BaseException) -> EpisodeResult:
    tb = "".join(traceback.format_exception(type(exc), exc, exc.__traceback__))
    return EpisodeResult(job.key, False, 0, "error", 0.0, {}, job.spec.instruction, f"ray worker failed:\n{tb}")


class _Pool:
    """Actors with a per-actor queue depth; a dead actor is replaced.

    An actor runs its jobs in submission order, so of the jobs a dead actor held, the earliest
    submitted one that failed is blamed: the others (only queued behind it) go back to the queue.
    A blamed job is retried once, because a process that exits abruptly can lose the reply of the
    job it had just finished; blamed twice, it is an error episode.
    """

    def __init__(self, ray: Any, actor_cls: Any, arms: Any, n: int) -> None:
        self.ray, self.actor_cls, self.arms = ray, actor_cls, arms
        self.actors = [actor_cls.remote(arms) for _ in range(n)]
        self.pending: dict[Any, tuple[int, Job, Any, int]] = {}  # ref -> (slot, job, actor, seq)
        self.culprit: dict[int, int] = {}  # id(dead actor) -> seq of the job that was running
        self.strikes: dict[Any, int] = {}  # episode -> deaths it was blamed for
        self.seq = 0

    def fill(self, jobs: deque[Job]) -> None:
        """Tops every actor up to IN_FLIGHT jobs; near the end, to one, so no actor idles while
        another still holds a queued job."""
        for slot, actor in enumerate(self.actors):
            held = sum(1 for s, *_ in self.pending.values() if s == slot)
            depth = IN_FLIGHT if len(jobs) > len(self.actors) else 1
            while jobs and held < depth:
                job = jobs.popleft()
                self.pending[actor.run.remote(job)] = (slot, job, actor, self.seq)
                self.seq += 1
                held += 1

    def next(self, jobs: deque[Job]) -> EpisodeResult | None:
        """Waits for any job and returns its result, or None when it was put back in `jobs`."""
        ray = self.ray
        ready, _ = ray.wait(list(self.pending), num_returns=1)
        slot, job, actor, seq = self.pending.pop(ready[0])
        try:
            return ray.get(ready[0])
        except ray.exceptions.RayActorError as e:
            if id(actor) not in self.culprit:
                self.culprit[id(actor)] = self._culprit(actor, seq)
            if self.actors[slot] is actor:
                self.actors[slot] = self.actor_cls.remote(self.arms)
            if seq == self.culprit[id(actor)]:
                self.strikes[job.key] = self.strikes.get(job.key, 0) + 1
                if self.strikes[job.key] >= 2:
                    return _error(job, e)
            jobs.appendleft(job)
            return None
        except ray.exceptions.RayTaskError as e:
            return _error(job, e)

    def _culprit(self, actor: Any, seq: int) -> int:
        """The earliest-submitted job of a dead actor that failed (jobs it had finished succeed)."""
        ray = self.ray
        held = {ref: q for ref, (_, _, a, q) in self.pending.items() if a is actor}
        if held:
            ray.wait(list(held), num_returns=len(held), timeout=60)
        failed = [seq]
        for ref, q in held.items():
            try:
                ray.get(ref, timeout=0)
            except Exception:
                failed.append(q)
        return min(failed)


def run_ray(
    plan: RunPlan, store: ResultsStore, resume: bool = False, workers: int | None = None, progress: bool = True,
    on_result: Callable[[EpisodeResult], None] | None = None, retry_errors: bool = False,
    address: str | None = None, gpus_per_worker: float = 0.0, reset: Collection[str] = (),
) -> list[EpisodeResult]:
    """Runs every unfinished episode on `workers` Ray actors (default: one per CPU Ray sees).

    Uses the running Ray session if there is one (and leaves it running), else starts a local one
    for this call. `gpus_per_worker` reserves GPU share per actor (e.g. 0.5: two workers per GPU).
    """
    ray = _ray()
    started = init_ray(workers, address)
    n = workers or max(1, int(ray.cluster_resources().get("CPU", 1)))
    actor_cls = ray.remote(num_cpus=1, num_gpus=gpus_per_worker, max_restarts=0)(EpisodeWorker)
    pool = _Pool(ray, actor_cls, plan.arms, n)
    try:
        task_cache: dict[str, list[tuple[int, TaskSpec]]] = {}

        def tasks(arm: str) -> list[tuple[int, TaskSpec]]:
            if arm not in task_cache:
                task_cache[arm] = ray.get(pool.actors[0].tasks.remote(arm))
            return task_cache[arm]

        jobs = deque(start_run(plan, store, tasks, resume, retry_errors, reset))
        results: list[EpisodeResult] = []
        with Progress(len(jobs), list(plan.arms), enabled=progress) as bar:
            pool.fill(jobs)
            while pool.pending:
                res = pool.next(jobs)
                pool.fill(jobs)  # before writing, so the actor is never idle while the driver works
                if res is None:
                    continue
                record_result(store, res)
                res.video = None
                results.append(res)
                bar.update(res)
                if on_result:
                    on_result(res)
        return results
    finally:
        _stop(ray, pool.actors)
        if started:
            ray.shutdown()


def _stop(ray: Any, actors: list[Any]) -> None:
    """Lets every actor close its envs (briefly), then kills it."""
    refs = []
    for a in actors:
        with contextlib.suppress(Exception):  # an actor that already died
            refs.append(a.close.remote())
    if refs:
        ray.wait(refs, num_returns=len(refs), timeout=10)
    for a in actors:
        with contextlib.suppress(Exception):
            ray.kill(a)
