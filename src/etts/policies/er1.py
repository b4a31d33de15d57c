"""`er1`: Embodied-R1 points (a Qwen2.5-VL chat VLM) plus a point-to-action executor.

Reasoning: the model answers the Embodied-R1 prompt (or the paper's ER-1 feedback prompt) with
``<think>...</think><answer><point>[[x, y], ...]</point></answer>``; points are converted from the
pixels of the image the model saw (Qwen2.5-VL: its resized grid) to 256-px coordinates.

Actions: Embodied-R1 hands its points to a motion planner (CuRobo in the paper). `PointExecutor`
is a small reactive stand-in: it lifts the points to 3-D with the camera's depth image and
`CameraModel` (pinhole back-projection, world frame), and moves the end effector towards them
with bounded end-effector delta actions ``[dx, dy, dz, 0, 0, 0, gripper]``: above the target
first, then down, closing the gripper within `grasp_radius` (`grasp` mode); or along the points
in order with the gripper closed (`trace` mode, for visual traces). N action samples per trace
perturb the lifted target with `target_noise` (executor uncertainty).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from etts.config import knob
from etts.policies import _hf
from etts.policies.base import PolicyConfig
from etts.reasoning.base import COORD_SCALE
from etts.reasoning.er1 import ER1Format
from etts.registry import POLICIES
from etts.types import CameraModel, Observation, Prompt, Reasoning


@POLICIES.register("er1")
@dataclass
class ER1Config(PolicyConfig):
    """Embodied-R1 plus the point executor.

    Attributes:
        checkpoint: hub id or local folder of the VLM (`IffYuan/Embodied-R1-3B-v1`).
        camera: the camera whose image the model sees and whose depth + camera model lift points.
        device: `auto`, `cpu`, `cuda:0`...
        dtype: weights dtype.
        temperature: temperature for reasoning samples (0: greedy, as Embodied-R1's own demo).
        max_new_tokens: generation limit for one answer.
        image_in_chat: image entries in the chat turn (Qwen2.5-VL: yes).
        mode: `grasp` (go to the points' centroid and grasp) or `trace` (follow the points).
        ee_slice: [start, stop) of the end-effector position (world frame) in `Observation.state`.
        max_step: metres of end-effector motion per unit of action (actions are clipped to [-1, 1]).
        approach_height: metres above a grasp target to reach before descending.
        reach: horizontal distance (m) below which the descent starts / a waypoint counts as reached.
        grasp_radius: distance (m) below which the gripper closes.
        target_noise: std (m) of the per-sample perturbation of the lifted target.
        gripper_open: gripper command for open; gripper_close: for closed.
    """

    checkpoint: str = "IffYuan/Embodied-R1-3B-v1"
    camera: str | None = None
    device: str = "auto"
    dtype: Literal["bfloat16", "float16", "float32"] = "bfloat16"
    temperature: float = knob(1.0, ge=0.0)
    max_new_tokens: int = knob(512, ge=1)
    image_in_chat: bool = True
    mode: Literal["grasp", "trace"] = "grasp"
    ee_slice: tuple[int, int] = (0, 3)
    max_step: float = knob(0.05, gt=0.0, doc="metres per unit action")
    approach_height: float = knob(0.08, ge=0.0)
    reach: float = knob(0.02, gt=0.0)
    grasp_radius: float = knob(0.015, gt=0.0)
    target_noise: float = knob(0.005, ge=0.0)
    gripper_open: float = -1.0
    gripper_close: float = 1.0
    trust_remote_code: bool = False

    def build(self, **context: Any) -> ER1Policy:
        model, processor = _hf.load_model(
            self.checkpoint, dtype=self.dtype, device=self.device, trust_remote_code=self.trust_remote_code
        )
        return ER1Policy(self, model, processor)


def lift_points(points: Any, camera: CameraModel, image_size: tuple[int, int], window: int = 1) -> np.ndarray:
    """256-px image points -> world points (k, 3) using the camera's depth (median of a small window).

    Args:
        points: [[x, y], ...] in 256-px coordinates.
        camera: pinhole model with a depth image in metres (z along the optical axis).
        image_size: (W, H) of the camera image the points refer to.
        window: half-size of the depth window around each pixel.
    """
    if camera.depth is None:
        raise ValueError("er1: the camera has no depth image; the env must provide CameraModel.depth")
    depth = np.asarray(camera.depth, dtype=np.float64)
    w, h = image_size
    out = []
    for x, y in np.asarray(points, dtype=np.float64).reshape(-1, 2):
        u, v = x * w / COORD_SCALE, y * h / COORD_SCALE
        r, c = int(np.clip(round(v), 0, h - 1)), int(np.clip(round(u), 0, w - 1))
        patch = depth[max(0, r - window) : r + window + 1, max(0, c - window) : c + window + 1]
        valid = patch[np.isfinite(patch) & (patch > 0)]
        if valid.size == 0:
            continue
        z = float(np.median(valid))
        cam = z * (np.linalg.inv(camera.intrinsics) @ np.array([u, v, 1.0]))
        world = np.linalg.inv(camera.extrinsics) @ np.append(cam, 1.0)
        out.append(world[:3])
    return np.asarray(out).reshape(-1, 3)


class PointExecutor:
    """Turns lifted 3-D points into bounded end-effector delta actions (see the module docstring)."""

    action_dim = 7

    def __init__(self, config: ER1Config) -> None:
        self.config = config

    def target(self, world: np.ndarray, ee: np.ndarray) -> tuple[np.ndarray, bool]:
        """(3-D target, close the gripper) for the current end-effector position."""
        c = self.config
        if c.mode == "trace":
            far = [p for p in world if np.linalg.norm(p - ee) > c.reach]
            return (far[0] if far else world[-1]), True
        goal = world.mean(axis=0)
        horizontal = float(np.linalg.norm((goal - ee)[:2]))
        if horizontal > c.reach:
            return goal + np.array([0.0, 0.0, c.approach_height]), False
        return goal, bool(np.linalg.norm(goal - ee) < c.grasp_radius)

    def actions(self, world: np.ndarray, ee: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
        """`n` actions (n, 7); a zero motion with the gripper open when there is no point."""
        c = self.config
        acts = np.zeros((n, self.action_dim))
        acts[:, 6] = c.gripper_open
        if len(world) == 0:
            return acts
        for i in range(n):
            noisy = world + rng.normal(0.0, c.target_noise, size=3) if c.target_noise > 0 else world
            goal, close = self.target(noisy, ee)
            acts[i, :3] = np.clip((goal - ee) / c.max_step, -1.0, 1.0)
            acts[i, 6] = c.gripper_close if close else c.gripper_open
        return acts


class ER1Policy:
    """Implements `etts.protocols.ReasoningPolicy`: Embodied-R1 points, executed by `PointExecutor`."""

    reasoning_format = "er1"
    action_dim = PointExecutor.action_dim

    def __init__(self, config: ER1Config, model: Any, processor: Any) -> None:
        self.config, self.model, self.processor = config, model, processor
        self.tokenizer = _hf.tokenizer_of(processor)
        self.executor = PointExecutor(config)
        self.gripper_range = (config.gripper_open, config.gripper_close)

    def reset(self) -> None:
        pass

    def _camera(self, obs: Observation) -> str:
        return self.config.camera or next(iter(obs.images))

    def model_image_size(self, inputs: dict[str, Any], image: np.ndarray) -> tuple[int, int]:
        """(W, H) of the image as the model saw it: Qwen2.5-VL's patch grid, else the pixels fed."""
        thw = inputs.get("image_grid_thw")
        if thw is not None:
            patch = int(getattr(getattr(self.processor, "image_processor", None), "patch_size", 14) or 14)
            _, gh, gw = (int(v) for v in thw[0].tolist())
            return gw * patch, gh * patch
        return int(image.shape[1]), int(image.shape[0])

    def sample_reasoning(self, obs: Observation, prompt: Prompt, n: int, rng: np.random.Generator) -> list[Reasoning]:
        image = obs.images[self._camera(obs)]
        fmt = ER1Format()
        inputs, _ = _hf.chat_inputs(self.processor, self.model, [image], fmt.render(prompt), self.config.image_in_chat)
        fmt = ER1Format(image_size=self.model_image_size(inputs, image))
        _hf.seed_from(rng)
        outs = _hf.sample(
            self.model, inputs, n, temperature=self.config.temperature,
            max_new_tokens=self.config.max_new_tokens, batched=True,
        )
        return [fmt.parse(self.tokenizer.decode(ids, skip_special_tokens=True).strip()) for ids in outs]

    def sample_actions(
        self, obs: Observation, prompt: Prompt, reasoning: Reasoning, n: int, rng: np.random.Generator
    ) -> np.ndarray:
        name = self._camera(obs)
        if name not in obs.cameras:
            raise ValueError(f"er1: observation has no camera model for {name!r} (cameras: {list(obs.cameras)})")
        image = obs.images[name]
        points = reasoning.fields.get("points") or []
        world = lift_points(points, obs.cameras[name], (image.shape[1], image.shape[0])) if points else np.zeros((0, 3))
        lo, hi = self.config.ee_slice
        ee = np.asarray(obs.state, dtype=np.float64)[lo:hi]
        return self.executor.actions(world, ee, n, rng)
