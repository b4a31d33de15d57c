"""LIBERO expert demos: writing, resuming, reading back, and the expert's recovery after a takeover."""

import numpy as np
import pytest

from etts.envs.libero import LiberoConfig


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
def test_demos_write_resume_and_read_back(tmp_path):
    from etts.data.demos import collect_demos, read_demos

    kw = {"suite": "libero_object", "tasks": [1], "out_dir": str(tmp_path), "workers": 1, "image_size": 64}
    first = collect_demos(episodes=1, **kw)
    assert first["tasks"]["libero_object/1"]["demos"] == 1
    again = collect_demos(episodes=1, **kw)  # resumed: nothing new to do
    assert again["tasks"]["libero_object/1"] == first["tasks"]["libero_object/1"]
    (demo,) = list(read_demos(first["tasks"]["libero_object/1"]["file"]))
    n = len(demo.actions)
    assert demo.actions.shape == (n, 7) and demo.obs["agentview_rgb"].shape == (n, 64, 64, 3)
    assert demo.obs["ee_pos"].shape == (n, 3) and demo.states is not None and len(demo.states) == n
    assert demo.reasoning is not None and len(demo.reasoning) == n
    assert demo.reasoning[0]["task"] == "pick up the cream cheese and place it in the basket"
    from etts.envs.libero.env import get_suite

    bundled = get_suite("libero_object").get_task_init_states(1)
    objects = slice(1 + 9, bundled.shape[1] // 2)  # qpos after time and the robot's 9 joints
    gaps = np.abs(bundled[:, objects] - demo.states[0][objects]).max(axis=1)
    assert gaps.min() > 1e-3  # a random reset, not one of the evaluation init states


def test_a_takeover_without_a_policy_loader_is_refused_with_the_reason():
    from etts.data.demos import policy_prefix

    with pytest.raises(ValueError, match="a takeover needs load_policy"):
        policy_prefix("ckpt", 10, attempt=0, seed=0)
