"""`etts.load_policy`: a preset's arm, built into a TTSPolicy."""

from __future__ import annotations

import time

import pytest

import etts
from etts.config import ConfigError


def test_load_policy_builds_a_presets_arm_that_acts():
    from etts.envs.tabletop import TabletopConfig

    policy = etts.load_policy("tabletop", arm="etts")
    assert isinstance(policy, etts.TTSPolicy)
    env = TabletopConfig().build()
    obs = env.reset(env.tasks()[0].name, 0, 0)
    policy.reset(0)
    assert policy.step(obs).decision.action.shape == (policy.policy.action_dim,)


def test_load_policy_takes_overrides_and_defaults_to_the_last_arm():
    assert etts.load_policy("tabletop", overrides=["strategy.epsilon=0.0"]).strategy.config.epsilon == 0.0
    last = etts.load_policy("tabletop_table")
    assert last.strategy.config.type == "etts" and last.strategy.config.reasoning_samples == 20  # its last arm: etts
    with pytest.raises(ConfigError, match=r"no arm named 'etss' \(arms: base, best_of_n"):
        etts.load_policy("tabletop_table", arm="etss")


def test_load_policy_builds_the_default():
    start = time.perf_counter()
    policy = etts.load_policy("default", arm="etts_grounded_zero_shot")
    assert isinstance(policy, etts.TTSPolicy) and time.perf_counter() - start < 60
