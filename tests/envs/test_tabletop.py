from __future__ import annotations

import time

import numpy as np
import pytest

from etts.envs.tabletop import COLOURS, TabletopConfig, TabletopEnv, expert_action
from etts.protocols import Env


def test_env_contract():
    env = TabletopEnv()
    assert isinstance(env, Env)
    specs = env.tasks()
    assert len(specs) == 4 and all(s.instruction.startswith("put the ") for s in specs)
    obs = env.reset(specs[0].name, 0, 123)
    img = obs.image
    assert img.shape == (64, 64, 3) and img.dtype == np.uint8
    assert obs.instruction == specs[0].instruction and obs.step == 0
    res = env.step(np.array([0.01, 0.0, -1.0]))
    assert res.observation.step == 1 and not res.done


def test_reset_is_seeded():
    env = TabletopEnv()
    a = env.reset("tabletop/1", 3, 7).privileged
    b = env.reset("tabletop/1", 3, 7).privileged
    c = env.reset("tabletop/1", 4, 7).privileged
    assert all(np.array_equal(a["blocks"][k], b["blocks"][k]) for k in a["blocks"])
    assert any(not np.array_equal(a["blocks"][k], c["blocks"][k]) for k in a["blocks"])


def test_unknown_task_lists_valid():
    with pytest.raises(KeyError, match="tabletop/0"):
        TabletopEnv().reset("tabletop/99", 0, 0)


def test_bad_action_rejected():
    env = TabletopEnv()
    env.reset("tabletop/0", 0, 0)
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([np.nan, 0, 0]))


def test_image_shows_objects_where_they_are():
    env = TabletopEnv(TabletopConfig(image_size=100))
    obs = env.reset("tabletop/0", 0, 0)
    for name, p in obs.privileged["blocks"].items():
        x, y = obs.cameras["agentview"].project(np.array([*p, 0.0]))
        assert tuple(obs.image[int(y), int(x)]) == COLOURS[name]


@pytest.mark.parametrize("task", range(4))
def test_expert_solves_tasks(task):
    env = TabletopEnv()
    wins = 0
    for ep in range(10):
        obs = env.reset(f"tabletop/{task}", ep, 0)
        for _ in range(env.config.max_steps):
            res = env.step(expert_action(obs.privileged))
            obs = res.observation
            if res.done:
                break
        wins += res.success
    assert wins == 10


def test_fast_enough_for_tests():
    env = TabletopEnv()
    obs = env.reset("tabletop/0", 0, 0)
    n, t0 = 0, time.perf_counter()
    while n < 2000:
        res = env.step(expert_action(obs.privileged))
        obs, n = res.observation, n + 1
        if res.done:
            obs = env.reset("tabletop/0", n, 0)
    assert n / (time.perf_counter() - t0) > 300  # loose sanity bound; the benchmark measures the real rate
