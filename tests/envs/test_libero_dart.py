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


def _random_policy(path):
    """A small random-initialised embedded policy checkpoint at `path` (the takeover driver)."""
    from etts.models.checkpoint import random_model, save_model
    from etts.models.vocab import Vocab
    from tests.models import synthetic

    save_model(random_model(Vocab.from_labels(synthetic.steps().labels), seed=0, **synthetic.SMALL), path)
    return str(path)


@pytest.mark.sim
@pytest.mark.slow
def test_takeover_records_only_the_experts_recovery_after_the_policy_drove(tmp_path):
    from etts.cli.libero import takeover_policy
    from etts.data.demos import policy_prefix
    from etts.envs.libero.expert import run_episode

    checkpoint = _random_policy(tmp_path / "m")
    env = LiberoConfig(suite="libero_object", image_size=64).build()
    try:
        start = env.reset("libero_object/0", 0, 0).privileged["eef_pos"]
        prefix = policy_prefix(checkpoint, 30, attempt=0, seed=0, load_policy=takeover_policy)
        r = run_episode(env, "libero_object/0", 0, 0, record=True, prefix=prefix)
    finally:
        env.close()
    first = r["observations"][0]
    assert r["success"]
    assert np.linalg.norm(first.privileged["eef_pos"] - start) > 1e-3  # recording starts where the policy left it
    assert r["infos"][0].phase == "approach"  # a fresh expert took over


@pytest.mark.sim
@pytest.mark.slow
def test_record_steps_keeps_the_first_expert_steps_after_a_takeover_finished_or_not(tmp_path):
    import h5py

    from etts.cli.libero import takeover_policy
    from etts.data.demos import _write, read_demos, record_attempt
    from etts.envs.libero.labels import FUTURE

    checkpoint = _random_policy(tmp_path / "m")
    env = LiberoConfig(suite="libero_object", image_size=64).build()
    try:
        res = record_attempt(env, "libero_object/0", 0, 0, takeover=checkpoint, takeover_steps=12,
                             takeover_min=10, record_steps=6, load_policy=takeover_policy)
    finally:
        env.close()
    assert not res["success"]  # 6 (+FUTURE) expert steps cannot finish a pick and place
    assert res["partial"] and res["steps"] == 6 + FUTURE
    assert len(res["arrays"]["actions"]) == len(res["reasoning"]) == 6
    assert res["arrays"]["rewards"].sum() == 0 and res["arrays"]["dones"].sum() == 0
    with h5py.File(tmp_path / "d_demo.hdf5", "a") as f:
        _write(f, res, 64)
        assert f["data/demo_0"].attrs["partial"] == 1
    (demo,) = read_demos(str(tmp_path / "d_demo.hdf5"))
    assert demo.actions.shape == (6, 7) and demo.reasoning[0]["subtask_reasoning"].startswith("The gripper is empty")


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


def test_record_steps_without_a_takeover_is_refused_with_the_reason(tmp_path, capsys):
    from etts.cli.libero import demos_main

    with pytest.raises(SystemExit) as e:
        demos_main(["--out", str(tmp_path / "d"), "--record-steps", "5"])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "--record-steps" in err and "needs --takeover CKPT" in err
    assert not (tmp_path / "d").exists()  # nothing was started
