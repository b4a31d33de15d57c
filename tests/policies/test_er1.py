"""`er1`: Embodied-R1 points lifted to 3-D with depth + camera model, executed as end-effector deltas."""

from __future__ import annotations

import numpy as np
import pytest

from etts.policies.er1 import ER1Config, PointExecutor, lift_points
from etts.reasoning.er1 import ER1
from etts.types import Prompt
from tests.policies.common import INSTRUCTION, observation, pinhole

W, H = 256, 192


def table_camera(height: float = 0.0):
    """Pinhole 1 m above a table at z = `height`, looking down: depth is 1 - height everywhere."""
    return pinhole(W, H, depth=np.full((H, W), 1.0 - height))


def to_256px(uv):
    return [[u * 256 / W, v * 256 / H] for u, v in uv]


def test_lift_inverts_the_projection():
    cam = table_camera(height=0.1)
    world = np.array([[0.05, -0.03, 0.1], [-0.02, 0.04, 0.1]])
    lifted = lift_points(to_256px(cam.project(world)), cam, (W, H), window=0)
    np.testing.assert_allclose(lifted, world, atol=2e-3)  # pixel rounding only


def test_lift_skips_points_without_valid_depth():
    depth = np.full((H, W), np.nan)
    assert lift_points([[128, 128]], pinhole(W, H, depth=depth), (W, H)).shape == (0, 3)
    with pytest.raises(ValueError, match="no depth image"):
        lift_points([[1, 1]], pinhole(W, H), (W, H))


def test_executor_approaches_from_above_then_grasps():
    ex = PointExecutor(ER1Config(target_noise=0.0))
    target = np.array([[0.1, 0.0, 0.05]])
    far = ex.actions(target, np.array([0.0, 0.0, 0.2]), 1, np.random.default_rng(0))[0]
    assert far[0] > 0 and far[2] < 0 and far[6] == -1.0  # towards the approach point, open
    above = ex.actions(target, np.array([0.1, 0.0, 0.13]), 1, np.random.default_rng(0))[0]
    assert above[2] < 0 and abs(above[0]) < 1e-9 and above[6] == -1.0  # straight down
    at = ex.actions(target, np.array([0.1, 0.0, 0.055]), 1, np.random.default_rng(0))[0]
    assert at[6] == 1.0  # close
    assert np.all(np.abs(far[:3]) <= 1.0)


def test_executor_trace_mode_follows_waypoints():
    ex = PointExecutor(ER1Config(mode="trace", target_noise=0.0))
    pts = np.array([[0.0, 0.0, 0.1], [0.1, 0.0, 0.1]])
    a = ex.actions(pts, np.array([0.0, 0.0, 0.1]), 1, np.random.default_rng(0))[0]
    assert a[0] > 0 and a[6] == 1.0  # first waypoint reached: head to the second, gripper closed


def test_points_from_the_model_become_actions_towards_the_lifted_target(checkpoint, image):
    cam = pinhole(256, 256, depth=np.full((256, 256), 0.9))  # the table top is 0.1 m high
    obs = observation(image, state=[0.2, 0.2, 0.3, 0, 0, 0, 0, 0], cameras={"agentview": cam})
    pol = ER1Config(checkpoint=str(checkpoint), dtype="float32", device="cpu", temperature=0.0,
                    max_new_tokens=60, target_noise=0.002, max_step=0.5).build()
    [trace] = pol.sample_reasoning(obs, Prompt(INSTRUCTION), 1, np.random.default_rng(0))
    assert trace.complete and trace.fields["points"] == [[128, 128]]
    assert trace.fields["think"] == "The spoon is in the middle; grasp it."
    acts = pol.sample_actions(obs, Prompt(INSTRUCTION), trace, 4, np.random.default_rng(0))
    assert acts.shape == (4, 7)
    # the image centre lifts to the world origin at z = 0.1: from (0.2, 0.2, 0.3) head for the point
    # 0.08 m above it, gripper open, in units of max_step
    expected = (np.array([0.0, 0.0, 0.18]) - [0.2, 0.2, 0.3]) / 0.5
    np.testing.assert_allclose(acts[:, :3], np.tile(expected, (4, 1)), atol=0.03)
    assert np.all(acts[:, 6] == -1.0)
    assert len({tuple(a) for a in acts}) == 4  # executor noise differs per sample


def test_missing_camera_model_is_a_clear_error(checkpoint, image):
    pol = ER1Config(checkpoint=str(checkpoint), dtype="float32", device="cpu").build()
    with pytest.raises(ValueError, match="no camera model"):
        pol.sample_actions(observation(image), Prompt(INSTRUCTION), ER1.parse("<think>x</think>"), 1,
                           np.random.default_rng(0))


def test_on_a_tiny_qwen2_5_vl_points_are_read_in_its_resized_grid(tmp_path, image):
    """Embodied-R1 is a Qwen2.5-VL: the real class, random weights, from the tiny-model factory."""
    from etts.models import tiny as factory

    model, proc = factory.build_tiny_vlm(hidden=32, layers=1)
    folder = factory.save_tiny(model, proc, tmp_path / "qwen")
    pol = ER1Config(checkpoint=str(folder), dtype="float32", device="cpu", max_new_tokens=8).build()
    obs = observation(image)
    traces = pol.sample_reasoning(obs, Prompt(INSTRUCTION, feedback="Grasp the handle.", previous_reasoning="x"),
                                  2, np.random.default_rng(0))
    assert len(traces) == 2 and all(t.format == "er1" and not t.complete for t in traces)
    from etts.policies._hf import chat_inputs

    inputs, _ = chat_inputs(pol.processor, pol.model, [image], "hi", True)
    w, h = pol.model_image_size(inputs, image)
    grid = inputs["image_grid_thw"][0].tolist()
    assert (w, h) == (grid[2] * 14, grid[1] * 14) and w < 256
