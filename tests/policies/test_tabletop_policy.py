from __future__ import annotations

import numpy as np

from etts.envs.tabletop import TabletopEnv
from etts.policies.tabletop import TabletopScriptedConfig, TabletopScriptedPolicy
from etts.protocols import ReasoningPolicy
from etts.types import Prompt


def test_contract_and_diversity():
    env = TabletopEnv()
    obs = env.reset("tabletop/0", 0, 0)
    pol = TabletopScriptedPolicy()
    assert isinstance(pol, ReasoningPolicy)
    rng = np.random.default_rng(0)
    rs = pol.sample_reasoning(obs, Prompt(obs.instruction), 50, rng)
    assert len({r.fields["target_object"] for r in rs}) > 1  # temperature-like diversity
    assert all(r.text.startswith("TASK: ") and "GRIPPER POSITION: [" in r.text for r in rs)
    acts = pol.sample_actions(obs, Prompt(obs.instruction), rs[0], 8, rng)
    assert acts.shape == (8, 3) and np.std(acts[:, :2]) > 0


def test_feedback_steers_target():
    env = TabletopEnv()
    obs = env.reset("tabletop/0", 0, 0)
    true = obs.privileged["target_block"]
    pol = TabletopScriptedPolicy(TabletopScriptedConfig(p_wrong_object=0.9, feedback_follow=0.9))
    rng = np.random.default_rng(0)
    plain = pol.sample_reasoning(obs, Prompt(obs.instruction), 300, rng)
    fb = Prompt(obs.instruction, feedback=f"The target is the {true} block.", previous_reasoning="x")
    steered = pol.sample_reasoning(obs, fb, 300, rng)
    rate = lambda rs: np.mean([r.fields["target_object"] == true for r in rs])  # noqa: E731
    assert rate(steered) > rate(plain) + 0.5


def test_actions_follow_reasoning():
    env = TabletopEnv()
    obs = env.reset("tabletop/0", 0, 0)
    pol = TabletopScriptedPolicy(TabletopScriptedConfig(action_noise=0.0, p_gripper_flip=0.0, point_noise=0.0))
    rng = np.random.default_rng(0)
    for r in pol.sample_reasoning(obs, Prompt(obs.instruction), 20, rng):
        a = pol.sample_actions(obs, Prompt(obs.instruction), r, 1, rng)[0]
        want = np.asarray(r.fields["target_point"]) - obs.privileged["gripper"]
        if np.linalg.norm(want) > 0.1:
            assert np.dot(a[:2], want) > 0
