"""The exact shortcuts in robosuite's control step (`etts.envs.libero.lean`) change nothing."""

from __future__ import annotations

import numpy as np
import pytest

from etts.envs.libero import LiberoConfig, lean


def _rollout(env, actions):
    env.reset("libero_goal/1", 0, 3)
    data = env.raw.sim.data._data
    rows = []
    for a in actions:
        res = env.step(a)
        rows.append(np.concatenate([
            res.observation.privileged["sim_state"], res.observation.state, data.qacc_warmstart, data.ctrl,
            data.act, data.sensordata, [res.reward, float(res.success), float(res.done)],
        ]))
    return np.stack(rows), np.random.get_state()[1].copy()


@pytest.mark.sim
def test_the_lean_control_step_is_bit_identical_to_robosuites():
    actions = np.random.default_rng(5).uniform(-1.0, 1.0, size=(40, 7))
    actions[:, 6] = np.sign(actions[:, 6])
    env = LiberoConfig(suite="libero_goal", cameras=(), settle_steps=3, max_steps=100).build()
    try:
        env.reset("libero_goal/1", 0, 3)
        raw = env.raw
        assert raw._etts_lean and "_pre_action" in raw.__dict__
        lean_rows, lean_rng = _rollout(env, actions)
        assert raw is env.raw and "forward" not in raw.sim.__dict__  # the no-op is gone after each call
        lean.uninstall(raw)
        assert "_pre_action" not in raw.__dict__ and not raw._etts_lean
        own_rows, own_rng = _rollout(env, actions)
        np.testing.assert_array_equal(lean_rows, own_rows)
        np.testing.assert_array_equal(lean_rng, own_rng)
        assert np.abs(np.diff(own_rows[:, :9], axis=0)).max() > 1e-3  # the arm moved
        lean.install(raw)
        lean.install(raw)  # idempotent: one wrapper, not two
        assert raw._pre_action.__closure__ is not None
        np.testing.assert_array_equal(_rollout(env, actions)[0], own_rows)
    finally:
        env.close()
