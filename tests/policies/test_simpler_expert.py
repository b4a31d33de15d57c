"""The scripted SimplerEnv expert, our side: its phases and action frame from given states, and
its policy (one action per control step, shared by every sample). Its rollouts in the simulator
are in tests/envs/test_simpler_sim.py."""

from __future__ import annotations

import numpy as np
import pytest

from etts.envs.simpler.expert import MOTIONS, Motion, PickPlaceExpert, yaw_of
from etts.policies.simpler_expert import SimplerExpertConfig
from etts.types import Observation, Prompt

DOWN = [0.0, 0.0, 0.0, 1.0]  # any TCP orientation: the expert reads the TCP's position only


def _priv(tcp, src, tgt, src_yaw=0.0, task="widowx_carrot_on_plate"):
    q = [np.cos(src_yaw / 2), 0.0, 0.0, np.sin(src_yaw / 2)]
    return {"tcp_pose": [*tcp, *DOWN], "source_obj_pose": [*src, *q], "target_obj_pose": [*tgt, 1, 0, 0, 0],
            "task": task}


def test_yaw_of_a_quaternion():
    for yaw in (0.0, 0.5, -2.0, np.pi / 2):
        assert yaw_of([np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)]) == pytest.approx(yaw)


def test_a_world_displacement_is_the_action_in_the_robots_frame():
    """The WidowX base faces world -x: world (dx, dy, dz) is the action (-dx, -dy, dz), clipped per step."""
    ex = PickPlaceExpert(Motion(hover=0.05, step=0.02))
    a = ex.act(_priv(tcp=[0.0, 0.0, 1.0], src=[0.1, -0.005, 0.9], tgt=[0.3, 0.3, 0.9]))
    assert a.shape == (7,) and ex.phase == "reach"
    np.testing.assert_allclose(a[:3], [-0.02, 0.005, -0.02])
    assert a[6] == 1.0 and a[3:6].tolist() == [0.0, 0.0, 0.0]


def test_the_gripper_turns_by_the_least_angle_to_the_objects_yaw():
    ex = PickPlaceExpert(Motion(turn_step=0.15))
    turns = [ex.act(_priv([0, 0, 1], [0, 0, 0.94], [0.3, 0, 0.9], src_yaw=-np.pi / 2 + 0.3))[5] for _ in range(20)]
    assert sum(turns) == pytest.approx(0.3 - np.pi / 2)  # within (-pi/2, pi/2]: no half turn
    assert max(abs(t) for t in turns) <= 0.15 + 1e-12
    ex = PickPlaceExpert(Motion())
    assert ex.act(_priv([0, 0, 1], [0, 0, 0.94], [0.3, 0, 0.9], src_yaw=np.pi))[5] == pytest.approx(0.0)


def up(dz: float) -> np.ndarray:
    return np.array([0.0, 0.0, dz])


def test_the_phases_follow_the_state_to_release():
    m = Motion(hover=0.06, grasp=0.0, lift=0.08, place=0.04)
    ex = PickPlaceExpert(m)
    src, tgt = np.array([0.0, 0.0, 0.9]), np.array([0.2, 0.0, 0.9])
    ex.act(_priv(src + up(0.06), src, tgt))
    assert ex.phase == "descend"
    ex.act(_priv(src + up(0.001), src, tgt))
    assert ex.phase == "close"
    for _ in range(2):
        assert ex.act(_priv(src, src, tgt))[6] == 0.0
    assert ex.phase == "lift"
    ex.act(_priv(src + up(0.07), src + up(0.07), tgt))  # the object rises with the gripper
    assert ex.phase == "carry"
    ex.act(_priv(tgt + up(0.08), tgt + up(0.08), tgt))
    assert ex.phase == "lower"
    a = ex.act(_priv(tgt + up(0.04), tgt + up(0.04), tgt))
    assert ex.phase == "release" and a[6] == 1.0
    assert set(MOTIONS) == {"widowx_spoon_on_towel", "widowx_carrot_on_plate", "widowx_stack_cube",
                            "widowx_put_eggplant_in_basket"}


def _obs(step, tcp, src, tgt):
    return Observation(images={"3rd_view_camera": np.zeros((4, 4, 3), np.uint8)}, state=np.zeros(9, np.float32),
                       instruction="put carrot on plate", step=step, privileged=_priv(tcp, src, tgt))


def test_the_policy_advances_once_per_step_and_its_samples_share_the_action():
    policy = SimplerExpertConfig(action_noise=0.0).build()
    rng = np.random.default_rng(0)
    o = _obs(0, [0, 0, 1.0], [0.1, 0, 0.9], [0.3, 0, 0.9])
    traces = policy.sample_reasoning(o, Prompt("put carrot on plate"), 3, rng)
    assert len(traces) == 3 and "SUBTASK: move above the carrot" in traces[0].text
    a = policy.sample_actions(o, Prompt("x"), traces[0], 4, rng)
    assert a.shape == (4, 7) and (a == a[0]).all()
    np.testing.assert_array_equal(policy.sample_actions(o, Prompt("x"), traces[0], 1, rng)[0], a[0])
    noisy = SimplerExpertConfig(action_noise=0.01).build().sample_actions(o, Prompt("x"), traces[0], 4, rng)
    assert not np.allclose(noisy[0, :3], noisy[1, :3]) and (noisy[:, 3:] == a[0, 3:]).all()
    policy.reset()
    with pytest.raises(ValueError, match="env `simpler`"):
        policy.sample_actions(Observation(images={}, state=np.zeros(2), instruction="x"), Prompt("x"), traces[0], 1, rng)
