"""The `ray` runner: the same jobs as `run_local`, spread over Ray actors.

Each actor is one `EpisodeWorker`: it builds its env(s) and models once and keeps them for every
episode it is given, so a VLM is loaded once per worker, not once per episode. The driver keeps
two jobs in flight per actor (one running, one queued, so no actor idles while the driver writes
a result), and writes every result to the store as it arrives. Seeds depend only on
(seed, task, episode), so results equal the local runner's.

An actor that dies (a simulator segfault, an out-of-memory kill) loses the jobs it held: they are
recorded as error episodes with the Ray error, and a fresh actor takes its place.
"""

from __future__ import annotations

import os
import traceback
from collections import deque
from collections.abc import Callable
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


def init_ray(workers: int | None = None, address: str | None = None) -> bool:
    """Starts a local Ray (or connects to `address`) unless one is running; True if started here."""
    ray = _ray()
    if ray.is_initialized():
        return False
    if address:
        ray.init(address=address, log_to_driver=False, configure_logging=False)
    else:
        cpus = max(workers or 0, os.cpu_count() or 1)
        ray.init(num_cpus=cpus, include_dashboard=False, log_to_driver=False, configure_logging=False)
    return True


def _error(job: Job, exc: BaseException) -> EpisodeResult:
    tb = "".join(traceback.format_exception(type(exc), exc, exc.__traceback__))
    return EpisodeResult(job.key, False, 0, "error", 0.0, {}, job.spec.instruction, f"ray worker failed:\n{tb}")


def run_ray(
    plan: RunPlan, store: ResultsStore, resume: bool = False, workers: int | None = None, progress: bool = True,
    on_result: Callable[[EpisodeResult], None] | None = None, retry_errors: bool = False,
    address: str | None = None,
) -> list[EpisodeResult]:
    """Runs every unfinished episode on `workers` Ray actors (default: one per CPU Ray sees).

    Uses the running Ray session if there is one (and leaves it running), else starts a local one
    for this call.
    """
    ray = _ray()
    started = init_ray(workers, address)
    n = workers or max(1, int(ray.cluster_resources().get("CPU", 1)))
    actor_cls = ray.remote(num_cpus=1, max_restarts=0)(EpisodeWorker)
    actors = [actor_cls.remote(plan.arms) for _ in range(n)]
    try:
        task_cache: dict[str, list[tuple[int, TaskSpec]]] = {}

        def tasks(arm: str) -> list[tuple[int, TaskSpec]]:
            if arm not in task_cache:
                task_cache[arm] = ray.get(actors[0].tasks.remote(arm))
            return task_cache[arm]

        jobs = deque(start_run(plan, store, tasks, resume, retry_errors))
        results: list[EpisodeResult] = []
        pending: dict[Any, tuple[int, Job, Any]] = {}

        def submit(slot: int) -> None:
            if jobs:
                job = jobs.popleft()
                pending[actors[slot].run.remote(job)] = (slot, job, actors[slot])

        with Progress(len(jobs), list(plan.arms), enabled=progress) as bar:
            for slot in range(n):
                for _ in range(IN_FLIGHT):
                    submit(slot)
            while pending:
                ready, _ = ray.wait(list(pending), num_returns=1)
                slot, job, actor = pending.pop(ready[0])
                try:
                    res = ray.get(ready[0])
                except (ray.exceptions.RayActorError, ray.exceptions.RayTaskError) as e:
                    res = _error(job, e)
                    if isinstance(e, ray.exceptions.RayActorError) and actors[slot] is actor:
                        actors[slot] = actor_cls.remote(plan.arms)
                record_result(store, res)
                res.video = None
                results.append(res)
                bar.update(res)
                if on_result:
                    on_result(res)
                submit(slot)
        return results
    finally:
        _stop(ray, actors)
        if started:
            ray.shutdown()


def _stop(ray: Any, actors: list[Any]) -> None:
    """Lets every actor close its envs (briefly), then kills it."""
    refs = []
    for a in actors:
        try:
            refs.append(a.close.remote())
        except Exception:  # an actor that already died
            pass
    if refs:
        ray.wait(refs, num_returns=len(refs), timeout=10)
    for a in actors:
        try:
            ray.kill(a)
        except Exception:
            pass
