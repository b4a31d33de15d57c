"""The Ray runner: real Ray (one local session shared by this module), same results as local."""

from __future__ import annotations

import os
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import pytest
import ray

from etts.eval.ray_runner import run_ray
from etts.eval.reader import read_run
from etts.eval.runner import EpisodeWorker, run_local
from etts.eval.spec import load_plan
from etts.eval.store import ResultsStore
from etts.policies.tabletop import TabletopScriptedConfig, TabletopScriptedPolicy
from etts.registry import POLICIES
from etts.types import Observation, Prompt, Reasoning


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
    # a non-finite action noise makes the env refuse the actions: an error inside every episode of that arm
    cfg = tmp_path / "c.yaml"
    cfg.write_text("include: tabletop.yaml\ntasks: [tabletop/0]\narms:\n  - {name: ok}\n"
                   "  - {name: broken, set: {policy.action_noise: .nan}}\n")
    plan = load_plan(cfg, episodes=2)
    with ResultsStore(tmp_path / "results.sqlite") as store:
        run_ray(plan, store, workers=2, progress=False)
        by_arm = {(e.arm, e.episode): e for e in read_run(store).episodes()}
    assert len(by_arm) == 4
    assert all(by_arm[("ok", k)].status == "ok" for k in (0, 1))
    assert all(by_arm[("broken", k)].status == "error" and "ValueError" in str(by_arm[("broken", k)].error)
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
