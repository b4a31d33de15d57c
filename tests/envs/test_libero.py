"""LIBERO env: config, task names, the Env contract, image orientation, camera projection, depth."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from etts.config import ConfigError, parse_component
from etts.envs.base import EnvConfig
from etts.envs.libero import LiberoConfig, suite_max_steps
from etts.protocols import Env
from etts.registry import ENVS

TASK = "libero_object/0"


def test_registered_and_parsed_from_yaml_data():
    cfg = parse_component(EnvConfig, {"type": "libero", "suite": "libero_spatial", "mesh_detail": 1.0}, "env")
    assert isinstance(cfg, LiberoConfig) and cfg.suite == "libero_spatial" and cfg.mesh_detail == 1.0
    assert "libero" in ENVS.names()
    with pytest.raises(ConfigError, match="env.msaa"):
        parse_component(EnvConfig, {"type": "libero", "msaa": 99}, "env")


def test_unknown_camera_is_rejected_with_allowed_names():
    with pytest.raises(ValueError, match="agentview, wrist"):
        LiberoConfig(cameras=("agentview", "side"))


def test_config_module_is_light():
    code = "import sys, etts.envs.libero; print([m for m in ('mujoco', 'robosuite', 'libero', 'torch') if m in sys.modules])"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_suite_max_steps_follow_the_standard_protocol():
    assert suite_max_steps("libero_spatial") == 220
    assert suite_max_steps("libero_object") == 280
    assert suite_max_steps("libero_goal") == 300
    assert suite_max_steps("libero_10") == 520
    assert suite_max_steps("libero_90") == 400
    assert suite_max_steps("libero_object_swap") == 280  # LIBERO-PRO variants take their base suite's


@pytest.mark.sim
def test_unknown_suite_and_task_list_the_valid_names():
    from etts.envs.libero.env import parse_task

    assert parse_task("libero_goal/9") == ("libero_goal", 9)
    with pytest.raises(ValueError, match="valid suites: .*libero_spatial"):
        parse_task("libero_objects/1")
    with pytest.raises(ValueError, match="valid tasks: libero_object/0, .*libero_object/9"):
        parse_task("libero_object/10")


@pytest.mark.sim
def test_language_perturbations_reach_the_policy_and_canonical_suites_keep_their_text():
    from etts.envs.libero.env import get_suite, task_instruction

    # LIBERO-PRO's `_lan` suites rewrite only the BDDL's (:language ...); the benchmark entry keeps
    # the original text, so the rewrite must come from the BDDL.
    assert task_instruction("libero_goal_lan", 7) == "switch on the stove"
    assert task_instruction("libero_object_lan", 4) == "lift ketchup and put it in basket"
    # canonical suites and non-language perturbations keep the benchmark's language (what LIBERO's
    # and openpi's loops send), even where their BDDL words it differently
    for suite in ("libero_goal", "libero_object", "libero_goal_swap"):
        assert task_instruction(suite, 0) == get_suite(suite).get_task(0).language
    cfg = LiberoConfig(suite="libero_goal_lan", cameras=(), image_size=64)
    env = cfg.build()
    try:
        assert env.reset("libero_goal_lan/7", 0, seed=0).instruction == "switch on the stove"
        assert env.tasks()[7].instruction == "switch on the stove"
    finally:
        env.close()


@pytest.fixture(scope="module")
def env():
    e = LiberoConfig(segmentation=True, depth=True, max_steps=5).build()
    yield e
    e.close()


@pytest.mark.sim
def test_env_contract(env):
    assert isinstance(env, Env)
    tasks = env.tasks()
    assert [t.name for t in tasks] == [f"libero_object/{i}" for i in range(10)]
    assert tasks[0].max_steps == 5 and tasks[0].num_episodes == 50
    obs = env.reset(TASK, 0, 0)
    assert obs.instruction == tasks[0].instruction == "pick up the alphabet soup and place it in the basket"
    assert obs.step == 0 and set(obs.images) == {"agentview", "wrist"} == set(obs.cameras)
    for img in obs.images.values():
        assert img.shape == (128, 128, 3) and img.dtype == np.uint8 and img.std() > 5
    assert obs.state.shape == (8,) and obs.state.dtype == np.float32
    np.testing.assert_allclose(obs.state[:3], obs.privileged["eef_pos"], atol=1e-6)
    results = [env.step(np.array([0.0, 0.0, 0.5, 0.0, 0.0, 0.0, -1.0])) for _ in range(5)]
    assert [r.done for r in results] == [False] * 4 + [True]  # max_steps=5, no success
    assert not any(r.success for r in results) and results[-1].observation.step == 5
    assert results[-1].observation.state[2] > obs.state[2] + 0.02  # +z action moved the gripper up
    with pytest.raises(ValueError, match="7-D"):
        env.step(np.zeros(6))


@pytest.mark.sim
def test_reset_is_reproducible_and_episodes_differ(env):
    a = env.reset(TASK, 3, 0).privileged["sim_state"]
    b = env.reset(TASK, 3, 7).privileged["sim_state"]  # bundled init states ignore the seed
    c = env.reset(TASK, 4, 0).privileged["sim_state"]
    np.testing.assert_allclose(a, b)
    assert np.abs(a - c).max() > 1e-3
    with pytest.raises(ValueError, match="out of range"):
        env.reset(TASK, 50, 0)


def _object_pixels(obs, name):
    seg = obs.privileged["segmentation"]
    return seg["objects"] == seg["names"].index(name)


@pytest.mark.sim
def test_upright_images_and_projection_agree_with_segmentation(env):
    obs = env.reset(TASK, 0, 0)
    cam = obs.cameras["agentview"]
    hits = 0
    for name, o in obs.privileged["objects"].items():
        mask = _object_pixels(obs, name)
        if mask.sum() < 10:
            continue
        ys, xs = np.nonzero(mask)
        u, v = cam.project(o["corners"]).mean(0)
        # The projected box centre lies within the object's segmented extent (mirrored images fail).
        assert xs.min() - 2 <= u <= xs.max() + 2 and ys.min() - 2 <= v <= ys.max() + 2, name
        hits += 1
    assert hits >= 5
    # Upright: the table is below the robot base in the agentview image.
    base = cam.project(env.raw.sim.data.body_xpos[env.raw.sim.model.body_name2id("robot0_base")])
    basket = cam.project(obs.privileged["objects"]["basket_1"]["pos"])
    assert base[1] < basket[1]


@pytest.mark.sim
def test_depth_matches_camera_distance(env):
    obs = env.reset(TASK, 0, 0)
    cam = obs.cameras["agentview"]
    assert cam.depth is not None and cam.depth.shape == (128, 128)
    o = obs.privileged["objects"]["basket_1"]
    u, v = cam.project(o["pos"]).astype(int)
    z_center = (cam.extrinsics @ np.r_[o["pos"], 1.0])[2]
    assert abs(float(cam.depth[v, u]) - z_center) < 0.1


def _task_and_z(env, task):
    obs = env.reset(task, 1, 0)
    return obs.instruction, float(obs.state[2])


@pytest.mark.sim
@pytest.mark.slow
def test_vector_runs_workers_in_parallel_and_reports_worker_errors():
    from etts.envs.libero.vector import EnvVector, WorkerError

    with EnvVector(LiberoConfig(cameras=()), workers=2) as vec:
        assert len(vec) == 2 and len(vec.tasks()) == 10
        obs = vec.reset({0: ("libero_object/0", 0, 0), 1: ("libero_object/1", 0, 0)})
        assert obs[0].instruction != obs[1].instruction
        out = vec.step({0: np.r_[0.0, 0.0, 1.0, 0, 0, 0, -1.0], 1: np.r_[0.0, 0.0, -1.0, 0, 0, 0, -1.0]})
        assert out[0].observation.state[2] > obs[0].state[2] and out[1].observation.state[2] < obs[1].state[2]
        # Tasks the workers already hold: a scene load per new task would dominate this test's time.
        results = dict(vec.map(_task_and_z, [("libero_object/0",), ("libero_object/1",), ("libero_object/0",)]))
        assert sorted(results) == [0, 1, 2] and results[0] == results[2]
        with pytest.raises(WorkerError, match="valid tasks"):
            vec.reset({0: ("libero_object/99", 0, 0)})
