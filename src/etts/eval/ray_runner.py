"""The `ray` runner: the same jobs as `run_local`, spread over Ray actors.

Each actor is one `EpisodeWorker`: it builds its env(s) and models once and keeps them for every
episode it is given, so a VLM is loaded once per worker, not once per episode. The driver keeps
two jobs in flight per actor (one running, one queued, so no actor idles while the driver writes
a result), and writes every result to the store as it arrives. Seeds depend only on
(seed, task, episode), so results equal the local runner's.

An actor that dies (a simulator segfault, an out-of-memory kill) is replaced by a fresh one; the
jobs it held run again, and an episode that kills two actors is recorded as an error with the
Ray error.

No wait on Ray is unbounded: the driver waits for results `POLL_S` at a time and, between waits
and before it blames an episode for a dead actor, checks that the cluster is still up (the raylet
of a Ray started here still running, and a node alive in Ray's node table, asked with a deadline
of `CONTROL_S`). When it is not, the run stops with `InfrastructureError`: what was written
stays, nothing in flight is recorded (an episode is never blamed for its cluster), and
`--resume` runs the rest.
"""

from __future__ import annotations

import contextlib
import os
import threading
import traceback
from collections import deque
from collections.abc import Callable, Collection
from typing import Any

from etts.eval.progress import Progress
from etts.eval.runner import EpisodeWorker, Job, record_result, start_run
from etts.eval.store.results import EpisodeResult, ResultsStore
from etts.spec.plan import RunPlan
from etts.types import TaskSpec

IN_FLIGHT = 2
#: Seconds the driver waits for a result before it checks again that the cluster is up.
POLL_S = 2.0
#: Seconds Ray's control plane (its node table) may take to answer before the cluster counts as down.
CONTROL_S = 20.0


class InfrastructureError(RuntimeError):
    """The Ray cluster under a run failed (a dead raylet, no live node, a control plane that does
    not answer): the run stopped, and no episode is to blame."""


def _with_deadline(fn: Callable[[], Any], seconds: float) -> Any:
    """`fn()` run in a daemon thread, so that a call that never returns cannot hold the driver.

    Raises:
        TimeoutError: `fn` did not return within `seconds`.
    """
    out: dict[str, Any] = {}

    def call() -> None:
        try:
            out["value"] = fn()
        except BaseException as e:  # handed to the caller's thread
            out["error"] = e

    t = threading.Thread(target=call, name="etts-ray-deadline", daemon=True)
    t.start()
    t.join(seconds)
    if t.is_alive():
        raise TimeoutError(f"no answer in {seconds:.0f} s")
    if "error" in out:
        raise out["error"]
    return out.get("value")


def _local_raylets() -> list[Any]:
    """The raylet processes of a Ray session this process started (its children), if psutil is there."""
    try:
        import psutil
    except ImportError:  # pragma: no cover - ray[default] brings psutil
        return []
    with contextlib.suppress(psutil.Error):
        return [c for c in psutil.Process().children(recursive=True) if c.name() == "raylet"]
    return []


class _Health:
    """Whether the cluster a run uses is still up; see the module docstring."""

    def __init__(self, ray: Any, started: bool) -> None:
        self.ray = ray
        self.raylets = _local_raylets() if started else []

    def problem(self) -> str | None:
        """What is wrong with the cluster, in words, else None."""
        import psutil

        for proc in self.raylets:
            try:
                dead = proc.status() == psutil.STATUS_ZOMBIE
            except psutil.NoSuchProcess:
                dead = True
            if dead:
                return f"the raylet of the local Ray session (PID {proc.pid}) died"
        try:
            nodes = _with_deadline(self.ray.nodes, CONTROL_S)
        except TimeoutError:
            return f"Ray's control plane did not answer within {CONTROL_S:.0f} s"
        except Exception as e:
            return f"Ray's control plane failed ({type(e).__name__}: {e})"
        if not any(n.get("Alive") for n in nodes or []):
            return "no node of the Ray cluster is alive"
        return None

    def check(self) -> None:
        """Raises `InfrastructureError` when the cluster is down."""
        if (problem := self.problem()) is not None:
            raise InfrastructureError(problem)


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


def _check_reachable(address: str) -> None:
    """Raises `RuntimeError` when nothing answers at a `HOST:PORT` (or `ray://HOST:PORT`) address
    within `CONTROL_S`: Ray itself would wait for it without end."""
    import socket

    hostport = address.split("://", 1)[-1]
    host, _, port = hostport.rpartition(":")
    if not host or not port.isdigit():
        return  # "auto", "local": Ray finds the session itself
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=CONTROL_S).close()
    except OSError as e:
        raise RuntimeError(f"cannot reach the Ray cluster at --address {address} ({e.strerror or e}): start it "
                           "(`ray start --head`), check the address, or drop --address to start a local Ray") from None


def init_ray(workers: int | None = None, address: str | None = None) -> bool:
    """Starts a local Ray (or connects to `address`) unless one is running; True if started here."""
    ray = _ray()
    if ray.is_initialized():
        return False
    if address:
        _check_reachable(address)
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

    def __init__(self, ray: Any, actor_cls: Any, arms: Any, n: int, health: _Health) -> None:
        self.ray, self.actor_cls, self.arms, self.health = ray, actor_cls, arms, health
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

    def ready(self, refs: list[Any]) -> Any:
        """The first of `refs` to finish; checks the cluster every `POLL_S` while none has.

        Raises:
            InfrastructureError: the cluster went down meanwhile.
        """
        while True:
            try:
                done, _ = self.ray.wait(refs, num_returns=1, timeout=POLL_S)
            except OSError as e:  # the connection to a dying raylet broke mid-wait
                self.health.check()
                raise InfrastructureError(f"Ray's wait failed ({type(e).__name__}: {e})") from e
            if done:
                return done[0]
            self.health.check()

    def get(self, ref: Any) -> Any:
        """`ray.get(ref)`, waiting as `ready` does; a dead actor while the cluster is down is the cluster's fault."""
        self.ready([ref])
        try:
            return self.ray.get(ref, timeout=CONTROL_S)
        except self.ray.exceptions.RayError:
            self.health.check()
            raise

    def next(self, jobs: deque[Job]) -> EpisodeResult | None:
        """Waits for any job and returns its result, or None when it was put back in `jobs`.

        Raises:
            InfrastructureError: the cluster went down (checked before an episode is blamed).
        """
        ray = self.ray
        ref = self.ready(list(self.pending))
        slot, job, actor, seq = self.pending.pop(ref)
        try:
            return ray.get(ref, timeout=CONTROL_S)
        except OSError as e:  # the connection to the raylet broke: the cluster's fault, not the episode's
            self.pending[ref] = (slot, job, actor, seq)
            self.health.check()
            raise InfrastructureError(f"Ray's get failed ({type(e).__name__}: {e})") from e
        except ray.exceptions.RayTaskError as e:
            return _error(job, e)
        except ray.exceptions.RayError as e:  # a dead actor or a lost object: the job is not to blame yet
            self.pending[ref] = (slot, job, actor, seq)  # still in flight as far as a resume is concerned
            self.health.check()
            del self.pending[ref]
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
    health = _Health(ray, started)
    n = workers or max(1, int(ray.cluster_resources().get("CPU", 1)))
    actor_cls = ray.remote(num_cpus=1, num_gpus=gpus_per_worker, max_restarts=0)(EpisodeWorker)
    pool = _Pool(ray, actor_cls, plan.arms, n, health)
    written, broken = 0, False
    jobs: deque[Job] = deque()
    try:
        task_cache: dict[str, list[tuple[int, TaskSpec]]] = {}

        def tasks(arm: str) -> list[tuple[int, TaskSpec]]:
            if arm not in task_cache:
                task_cache[arm] = pool.get(pool.actors[0].tasks.remote(arm))
            return task_cache[arm]

        jobs.extend(start_run(plan, store, tasks, resume, retry_errors, reset))
        results: list[EpisodeResult] = []
        with Progress(len(jobs), list(plan.arms), enabled=progress) as bar:
            pool.fill(jobs)
            while pool.pending:
                res = pool.next(jobs)
                pool.fill(jobs)  # before writing, so the actor is never idle while the driver works
                if res is None:
                    continue
                record_result(store, res)
                written += 1
                res.video = None
                results.append(res)
                bar.update(res)
                if on_result:
                    on_result(res)
        return results
    except InfrastructureError as e:
        broken = True
        raise InfrastructureError(
            f"the Ray cluster failed during the run: {e}. {written} episodes were written to {store.path}, "
            f"the {len(pool.pending) + len(jobs)} in flight or queued were not; start Ray again (or check "
            "--address) and rerun with --resume to run them") from None
    finally:
        _stop(ray, pool.actors)
        if started and broken:  # a session whose raylet died: shutting it down may not return
            with contextlib.suppress(Exception):
                _with_deadline(ray.shutdown, CONTROL_S)
        elif started:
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
