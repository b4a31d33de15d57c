import numpy as np
import pytest

from etts.envs.libero import LiberoConfig


@pytest.mark.sim
@pytest.mark.slow
def test_dart_noise_perturbs_execution_but_records_the_experts_actions():
    from etts.envs.libero.expert import run_episode

    env = LiberoConfig(suite="libero_object", cameras=("agentview",), image_size=32).build()
    try:
        clean = run_episode(env, "libero_object/0", 0, 0, record=True)
        noisy = run_episode(env, "libero_object/0", 0, 0, record=True, noise=0.2)
    finally:
        env.close()
    assert clean["success"] and noisy["success"]
    path = lambda r: np.stack([o.privileged["eef_pos"] for o in r["observations"]])  # noqa: E731
    n = min(len(clean["actions"]), len(noisy["actions"]))
    assert np.abs(path(clean)[:n] - path(noisy)[:n]).max() > 0.01  # the executed motion was perturbed
    # recorded actions are the expert's own commands: saturated P-law outputs, no noise on top
    assert np.abs(noisy["actions"][:, :3]).max() <= 1.0 + 1e-9
    steps = np.diff(noisy["actions"][:, :3], axis=0)
    assert np.median(np.abs(steps)) < 0.05  # smooth, unlike the correlated noise (std 0.2 per step)


@pytest.mark.sim
@pytest.mark.slow
def test_an_expert_taking_over_a_held_object_carries_it_on_instead_of_grasping_again():
    from etts.envs.libero.expert import LiberoExpert, run_episode

    def grasp_first(env, obs):  # another controller that got as far as lifting the object
        driver = LiberoExpert()
        for _ in range(400):
            result = env.step(driver.act(obs))
            obs = result.observation
            if driver.info.phase == "lift" and driver.skills[0].t > 5:
                return obs, False
        raise AssertionError("the driver never lifted the object")

    env = LiberoConfig(suite="libero_object", cameras=("agentview",), image_size=32).build()
    try:
        fresh = LiberoExpert(resume=True)
        fresh.act(env.reset("libero_object/0", 0, 0))
        assert fresh.info.phase == "approach"  # nothing held at the start
        r = run_episode(env, "libero_object/0", 0, 0, record=True, prefix=grasp_first, max_steps=8)
        whole = run_episode(env, "libero_object/0", 0, 0, prefix=grasp_first)
    finally:
        env.close()
    assert r["infos"][0].phase == "lift" and r["infos"][0].subtask == "pick up the alphabet soup"
    assert (r["actions"][:, 6] > 0).all()  # the gripper stays closed
    assert whole["success"]  # and the resumed expert finishes the task


@pytest.mark.sim
@pytest.mark.slow
def test_an_expert_taking_over_mid_descent_keeps_descending():
    from etts.envs.libero.expert import LiberoExpert, run_episode

    def descend_first(env, obs):  # another controller that got the open gripper down over the object
        driver = LiberoExpert()
        for _ in range(200):
            result = env.step(driver.act(obs))
            obs = result.observation
            if driver.info.phase == "descend" and driver.skills[0].t > 4:
                return obs, False
        raise AssertionError("the driver never descended")

    env = LiberoConfig(suite="libero_object", cameras=("agentview",), image_size=32).build()
    try:
        r = run_episode(env, "libero_object/0", 0, 0, record=True, prefix=descend_first, max_steps=3)
        whole = run_episode(env, "libero_object/0", 0, 0, prefix=descend_first)
    finally:
        env.close()
    assert r["infos"][0].phase == "descend" and r["infos"][0].subtask == "pick up the alphabet soup"
    assert r["actions"][0, 2] < 0  # down, not back up to the approach height
    assert whole["success"]
