"""The Ray runner: real Ray (one local session shared by this module), same results as local."""

from __future__ import annotations

import os
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import pytest
import ray

from etts.eval.ray_runner import InfrastructureError, run_ray
from etts.eval.runner import EpisodeWorker, Job, run_local
from etts.eval.store.reader import read_run
from etts.eval.store.results import ResultsStore
from etts.policies.tabletop import TabletopScriptedConfig, TabletopScriptedPolicy
from etts.registry import POLICIES
from etts.spec.plan import load_plan
from etts.types import Observation, Prompt, Reasoning, TaskSpec


@pytest.fixture(scope="module")
def ray_session():
    started = not ray.is_initialized()
    if started:
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    yield ray
    if started:
        ray.shutdown()


def _episodes(store):
    return [(e.arm, e.task, e.episode, e.seed, e.success, e.steps, e.status) for e in read_run(store).episodes()]


def _steps(store):
    return [replace(d, timings={}) for d in read_run(store).steps(decisions_only=False)]


def test_ray_gives_the_same_results_as_local(tmp_path, ray_session):
    plan = load_plan("tabletop_table", ["tasks=[tabletop/3]", "videos=1"], episodes=2)
    with ResultsStore(tmp_path / "l" / "results.sqlite") as a, ResultsStore(tmp_path / "r" / "results.sqlite") as b:
        run_local(plan, a, progress=False)
        seen = []
        results = run_ray(plan, b, workers=2, progress=False, on_result=lambda r: seen.append(r.key))
        assert len(results) == len(seen) == 20 and ray_session.is_initialized()  # session left running
        assert _episodes(a) == _episodes(b)
        assert _steps(a) == _steps(b)  # every candidate, score, mode and feedback text
        assert all(e.ok for e in read_run(b).episodes())
        videos = [e.video for e in read_run(b).episodes() if e.video]
        assert len(videos) == 10 and all((tmp_path / "r" / v).stat().st_size > 0 for v in videos)
        assert [e.video for e in read_run(a).episodes()] == [e.video for e in read_run(b).episodes()]
        # resume on ray: nothing left to do
        assert run_ray(plan, b, workers=2, resume=True, progress=False) == []


def test_ray_records_errors_and_goes_on(tmp_path, ray_session):
    # a policy made for another env fails at every step: an error inside every episode of that arm
    cfg = tmp_path / "c.yaml"
    cfg.write_text("include: tabletop.yaml\ntasks: [tabletop/0]\narms:\n  - {name: ok}\n"
                   "  - {name: broken, set: {policy: {type: tabletop_buttons_scripted}}}\n")
    plan = load_plan(cfg, episodes=2)
    with ResultsStore(tmp_path / "results.sqlite") as store:
        run_ray(plan, store, workers=2, progress=False)
        by_arm = {(e.arm, e.episode): e for e in read_run(store).episodes()}
    assert len(by_arm) == 4
    assert all(by_arm[("ok", k)].status == "ok" for k in (0, 1))
    assert all(by_arm[("broken", k)].status == "error" and "KeyError" in str(by_arm[("broken", k)].error)
               for k in (0, 1))


@POLICIES.register("test_dying")
@dataclass
class DyingConfig(TabletopScriptedConfig):
    """The scripted tabletop policy; the worker process exits on tasks whose instruction has `die_on`."""

    die_on: str = "\x00never"

    def build(self, **context: Any) -> DyingPolicy:
        return DyingPolicy(self)


class DyingPolicy(TabletopScriptedPolicy):
    config: DyingConfig

    def sample_reasoning(self, obs: Observation, prompt: Prompt, n: int, rng: np.random.Generator) -> list[Reasoning]:
        if self.config.die_on in obs.instruction and obs.step >= 2:
            os._exit(3)  # a segfaulting simulator, an OOM kill
        return super().sample_reasoning(obs, prompt, n, rng)


@pytest.mark.slow
def test_a_dying_worker_is_replaced_and_only_its_episode_fails(tmp_path, ray_session):
    plan = load_plan("tabletop", ["policy.type=test_dying", "tasks=[tabletop/0, tabletop/1]"], episodes=3)
    bad = "put the orange block in the red bowl"
    assert bad in [t.instruction for _, t in EpisodeWorker(plan.arms).tasks("etts")]
    plan = load_plan("tabletop", ["policy.type=test_dying", "tasks=[tabletop/0, tabletop/1]",
                                  f"policy.die_on='{bad}'"], episodes=3)
    with ResultsStore(tmp_path / "results.sqlite") as store:
        run_ray(plan, store, workers=2, progress=False)
        eps = read_run(store).episodes()
    assert len(eps) == 6
    for e in eps:
        if e.instruction == bad:
            assert e.status == "error" and "ray worker failed" in str(e.error)
        else:
            assert e.ok, e.error


class _FakeRay:
    """Just enough of `ray` for `_Pool`: refs never finish, and `get` raises what it is given."""

    exceptions = ray.exceptions

    def __init__(self, raises: BaseException | None = None) -> None:
        self.raises, self.waits = raises, 0

    def wait(self, refs, num_returns=1, timeout=None):
        self.waits += 1
        return (refs[:1], []) if self.raises else ([], refs)

    def get(self, ref, timeout=None):
        raise self.raises


class _FakeHealth:
    def __init__(self, problem: str | None) -> None:
        self.problem_text = problem

    def check(self) -> None:
        if self.problem_text:
            raise InfrastructureError(self.problem_text)


def _pool(fake, health):
    from collections import deque

    from etts.eval.ray_runner import _Pool

    class Actor:
        class run:  # an actor method handle
            @staticmethod
            def remote(job):
                return object()

    pool = _Pool(fake, lambda *_: None, {}, 0, health)
    pool.actors = [Actor()]
    jobs = deque([Job("etts", 0, TaskSpec("t/0", "do it", 10), 0)])
    pool.fill(jobs)
    return pool, jobs


@pytest.mark.faults
def test_a_wait_on_a_cluster_that_went_down_ends_with_an_infrastructure_error():
    fake = _FakeRay()
    pool, jobs = _pool(fake, _FakeHealth("the raylet died"))
    with pytest.raises(InfrastructureError, match="the raylet died"):
        pool.next(jobs)
    assert fake.waits == 1 and len(pool.pending) == 1  # one bounded wait; the job is still unrecorded


@pytest.mark.faults
def test_an_actor_that_died_with_its_cluster_is_not_blamed_on_the_episode():
    died = ray.exceptions.RayActorError()
    pool, jobs = _pool(_FakeRay(raises=died), _FakeHealth("no node of the Ray cluster is alive"))
    for _ in range(2):  # twice: what would make it an error episode on a healthy cluster
        with pytest.raises(InfrastructureError):
            pool.next(jobs)
    assert pool.strikes == {}


class _BrokenWait(_FakeRay):
    """A `ray.wait` whose connection to the raylet breaks (what a killed raylet can do mid-wait)."""

    def wait(self, refs, num_returns=1, timeout=None):
        raise OSError("Connection reset by peer")


@pytest.mark.faults
@pytest.mark.parametrize("fake", [_BrokenWait(), _FakeRay(raises=OSError("Connection reset by peer"))])
def test_a_broken_connection_to_the_raylet_is_an_infrastructure_error_not_a_traceback(fake):
    """A wait or get whose connection breaks ends the run as the cluster's failure (exit 3), even
    when the health check does not see it yet, and records nothing for the job in flight."""
    pool, jobs = _pool(fake, _FakeHealth(None))
    with pytest.raises(InfrastructureError, match="Connection reset by peer"):
        pool.next(jobs)
    assert len(pool.pending) == 1


def _count(db) -> int:
    import sqlite3

    try:
        con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
        try:
            return con.execute("SELECT COUNT(*) FROM episodes").fetchone()[0]
        finally:
            con.close()
    except sqlite3.Error:
        return 0


@pytest.mark.faults
@pytest.mark.slow
def test_a_dead_raylet_stops_the_run_with_exit_3_and_a_resume_finishes_it_exactly(tmp_path):
    import subprocess
    import sys
    import time

    import psutil

    args = ["run", "tabletop_table", "--episodes", "20", "--set", "tasks=[tabletop/0]", "--no-report",
            "--no-progress"]
    out, ref = tmp_path / "ray", tmp_path / "local"
    proc = subprocess.Popen([sys.executable, "-m", "etts.cli", *args, "--runner", "ray", "--workers", "2",
                             "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 300
    while _count(out / "results.sqlite") < 10 and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.1)
    (raylet,) = [c for c in psutil.Process(proc.pid).children(recursive=True) if c.name() == "raylet"]
    raylet.kill()
    killed = time.monotonic()
    try:
        _, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert time.monotonic() - killed < 60
    assert proc.returncode == 3, err
    assert "Traceback" not in err and "the Ray cluster failed during the run" in err and "--resume" in err
    written = _count(out / "results.sqlite")
    assert 10 <= written < 200
    with read_run(out) as run:
        assert all(e.ok for e in run.episodes())  # no episode blamed for the dead raylet
    from etts.cli import main

    assert main([*args, "--runner", "ray", "--workers", "2", "--out", str(out), "--resume"]) == 0
    assert main([*args, "--out", str(ref)]) == 0
    with ResultsStore(out / "results.sqlite") as a, ResultsStore(ref / "results.sqlite") as b:
        assert len(_episodes(a)) == 200 and _episodes(a) == _episodes(b)
        assert _steps(a) == _steps(b)


@pytest.mark.faults
def test_an_address_where_no_cluster_answers_is_refused_at_once_with_a_message(tmp_path):
    import subprocess
    import sys

    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "etts.cli", "run", "tabletop", "--runner", "ray", "--address",
                        "127.0.0.1:1", "--out", str(out), "--no-report", "--no-progress"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stderr
    assert "cannot reach the Ray cluster at --address 127.0.0.1:1" in r.stderr and "Traceback" not in r.stderr
    assert not out.exists()  # nothing written
