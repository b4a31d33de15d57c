"""`tabletop`: a fast pure-numpy 2-D pick-and-place world for tests, tutorials and benchmarks.

The table is the unit square seen from above. Coloured blocks and bowls lie on it; a point
gripper moves by bounded deltas and grasps a block when it closes within reach. The task "put the
<colour> block in the <colour> bowl" succeeds when that block is released inside that bowl.
Images are drawn at `image_size` pixels with the table's (0, 0) at the top-left, so a world
point (x, y) is at pixel (x·W, y·H) — the same 256-px convention reasoning formats use after
scaling.

Action: (dx, dy, grip), dx/dy clipped to ±`max_delta`, grip > 0 closes, ≤ 0 opens.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from etts.config import knob
from etts.envs.base import EnvConfig
from etts.registry import ENVS
from etts.types import CameraModel, Observation, StepResult, TaskSpec

COLOURS: dict[str, tuple[int, int, int]] = {
    "red": (220, 40, 40),
    "green": (40, 180, 60),
    "blue": (40, 80, 220),
    "yellow": (230, 210, 40),
    "purple": (150, 60, 190),
    "orange": (240, 140, 30),
}
TABLE_RGB = (200, 180, 150)
REACH = 0.06  # grasp radius (table units)
BOWL_RADIUS = 0.09


@ENVS.register("tabletop")
@dataclass
class TabletopConfig(EnvConfig):
    """Config of the tabletop env.

    Attributes:
        num_blocks: blocks on the table (one is the target).
        num_bowls: bowls on the table (one is the target).
        image_size: side of the square RGB observation in pixels.
        max_steps: episode step limit.
        max_delta: largest gripper move per step (table units).
        num_tasks: distinct task layouts (task `tabletop/<k>` fixes colours; episodes vary layout).
    """

    num_blocks: int = knob(3, ge=1, le=6)
    num_bowls: int = knob(2, ge=1, le=6)
    image_size: int = knob(64, ge=16, le=512)
    max_steps: int = knob(80, ge=1)
    max_delta: float = knob(0.05, gt=0.0, le=1.0)
    num_tasks: int = knob(4, ge=1, le=30)

    def build(self, **context: Any) -> TabletopEnv:
        return TabletopEnv(self)


@dataclass
class _Layout:
    blocks: dict[str, np.ndarray]
    bowls: dict[str, np.ndarray]
    target_block: str
    target_bowl: str


class TabletopEnv:
    """The tabletop environment (implements `etts.protocols.Env`)."""

    def __init__(self, config: TabletopConfig | None = None) -> None:
        self.config = config or TabletopConfig()
        c = self.config
        self._specs = [self._spec(k) for k in range(c.num_tasks)]
        self._by_name = {s.name: k for k, s in enumerate(self._specs)}
        self._layout: _Layout | None = None
        self.gripper = np.zeros(2)
        self.closed = False
        self.held: str | None = None
        self.t = 0
        self._done = True
        n = c.image_size
        k = np.array([[n, 0.0, 0.0], [0.0, n, 0.0], [0.0, 0.0, 1.0]])
        ext = np.eye(4)
        ext[2, 3] = 1.0  # camera 1 unit above the table looking down: z_cam = 1
        self.camera = CameraModel(intrinsics=k, extrinsics=ext)
        self._canvas = np.empty((n, n, 3), dtype=np.uint8)

    # ------------------------------------------------------------------ tasks
    def _colours_for(self, k: int) -> tuple[list[str], list[str]]:
        names = list(COLOURS)
        rng = np.random.default_rng(1000 + k)
        blocks = list(rng.choice(names, size=self.config.num_blocks, replace=False))
        bowls = list(rng.choice(names, size=self.config.num_bowls, replace=False))
        return blocks, bowls

    def _spec(self, k: int) -> TaskSpec:
        blocks, bowls = self._colours_for(k)
        return TaskSpec(
            name=f"tabletop/{k}",
            instruction=f"put the {blocks[0]} block in the {bowls[0]} bowl",
            max_steps=self.config.max_steps,
        )

    def tasks(self) -> list[TaskSpec]:
        return list(self._specs)

    def _task_index(self, task: str) -> int:
        if task in self._by_name:
            return self._by_name[task]
        raise KeyError(f"unknown tabletop task {task!r} (tasks: {', '.join(self._by_name)})")

    # ------------------------------------------------------------------ episode
    def reset(self, task: str, episode: int, seed: int) -> Observation:
        """Resets to a layout determined by (task, episode, seed)."""
        k = self._task_index(task)
        rng = np.random.default_rng([seed, k, episode])
        blocks, bowls = self._colours_for(k)
        pts = self._separated_points(rng, len(blocks) + len(bowls) + 1, min_dist=0.2)
        self._layout = _Layout(
            blocks={b: pts[i] for i, b in enumerate(blocks)},
            bowls={b: pts[len(blocks) + i] for i, b in enumerate(bowls)},
            target_block=blocks[0],
            target_bowl=bowls[0],
        )
        self.gripper = pts[-1].copy()
        self.closed, self.held, self.t, self._done = False, None, 0, False
        self._instruction = self._specs[k].instruction
        return self._observe()

    @staticmethod
    def _separated_points(rng: np.random.Generator, n: int, min_dist: float) -> list[np.ndarray]:
        pts: list[np.ndarray] = []
        while len(pts) < n:
            p = rng.uniform(0.12, 0.88, size=2)
            if all(np.linalg.norm(p - q) >= min_dist for q in pts):
                pts.append(p)
            elif rng.random() < 0.01:  # keep termination certain for crowded layouts
                min_dist *= 0.95
        return pts

    def _move(self, action: np.ndarray) -> bool:
        """Checks `action` and moves the gripper by its (dx, dy); returns whether it closes."""
        if self._layout is None or self._done:
            raise RuntimeError("step() called before reset() or after the episode ended")
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape[0] != 3 or not np.all(np.isfinite(a)):
            raise ValueError(f"{self._specs[0].name.split('/')[0]} actions are finite (dx, dy, grip), got {action!r}")
        d = self.config.max_delta
        self.gripper = np.clip(self.gripper + np.clip(a[:2], -d, d), 0.0, 1.0)
        return bool(a[2] > 0)

    def step(self, action: np.ndarray) -> StepResult:
        close = self._move(action)
        lay = self._layout
        assert lay is not None
        if close and not self.closed and self.held is None:
            near = [(np.linalg.norm(p - self.gripper), b) for b, p in lay.blocks.items()]
            dist, name = min(near)
            if dist <= REACH:
                self.held = name
        if not close and self.held is not None:
            lay.blocks[self.held] = self.gripper.copy()
            self.held = None
        self.closed = close
        if self.held is not None:
            lay.blocks[self.held] = self.gripper.copy()
        self.t += 1
        success = self.held is None and self._in_bowl(lay.target_block, lay.target_bowl)
        self._done = success or self.t >= self.config.max_steps
        return StepResult(self._observe(), float(success), self._done, success)

    def _in_bowl(self, block: str, bowl: str) -> bool:
        lay = self._layout
        assert lay is not None
        return bool(np.linalg.norm(lay.blocks[block] - lay.bowls[bowl]) <= BOWL_RADIUS)

    def close(self) -> None:
        self._layout = None

    # ------------------------------------------------------------------ observation
    def _observe(self) -> Observation:
        lay = self._layout
        assert lay is not None
        state = np.array([*self.gripper, 1.0 if self.closed else -1.0], dtype=np.float32)
        privileged = {
            "blocks": {k: v.copy() for k, v in lay.blocks.items()},
            "bowls": {k: v.copy() for k, v in lay.bowls.items()},
            "target_block": lay.target_block,
            "target_bowl": lay.target_bowl,
            "gripper": self.gripper.copy(),
            "held": self.held,
            "max_delta": self.config.max_delta,
        }
        return Observation(
            images={"agentview": self.render()},
            state=state,
            instruction=self._instruction,
            step=self.t,
            cameras={"agentview": self.camera},
            privileged=privileged,
        )

    def render(self) -> np.ndarray:
        """Draws the table: bowls as rings, blocks as squares, the gripper as a cross."""
        lay = self._layout
        assert lay is not None
        img = self._canvas
        n = img.shape[0]
        img[:] = TABLE_RGB
        yy, xx = np.ogrid[:n, :n]
        for name, p in lay.bowls.items():
            cx, cy = p * n
            r2 = (xx - cx) ** 2 + (yy - cy) ** 2
            ring = (r2 <= (BOWL_RADIUS * n) ** 2) & (r2 >= (0.6 * BOWL_RADIUS * n) ** 2)
            img[ring] = COLOURS[name]
        half = max(1, int(0.03 * n))
        for name, p in lay.blocks.items():
            cx, cy = (p * n).astype(int)
            img[max(cy - half, 0) : cy + half + 1, max(cx - half, 0) : cx + half + 1] = COLOURS[name]
        gx, gy = (self.gripper * n).astype(int).clip(0, n - 1)
        colour = (20, 20, 20) if self.closed else (250, 250, 250)
        img[gy, max(gx - 2, 0) : gx + 3] = colour
        img[max(gy - 2, 0) : gy + 3, gx] = colour
        return img.copy()


def expert_action(privileged: Mapping[str, Any]) -> np.ndarray:
    """The scripted expert: go to the target block, grasp, carry it to the target bowl, release."""
    return action_towards(privileged, privileged["target_block"], privileged["target_bowl"])


def subgoal(privileged: Mapping[str, Any], block: str, bowl: str) -> tuple[str, np.ndarray]:
    """The current subtask (`pick` or `place`) and its target point for moving `block` to `bowl`."""
    if privileged["held"] == block:
        return "place", np.asarray(privileged["bowls"][bowl])
    return "pick", np.asarray(privileged["blocks"][block])


def action_towards(privileged: Mapping[str, Any], block: str, bowl: str) -> np.ndarray:
    """Expert action for moving `block` into `bowl` from the current state."""
    d = float(privileged["max_delta"])
    grip = np.asarray(privileged["gripper"])
    kind, target = subgoal(privileged, block, bowl)
    delta = np.clip(target - grip, -d, d)
    dist = float(np.linalg.norm(target - grip))
    if kind == "pick":
        if privileged["held"] is not None:  # holding the wrong block: let go first
            return np.array([0.0, 0.0, -1.0])
        g = 1.0 if dist <= REACH * 0.8 else -1.0
        return np.array([*(delta if g < 0 else np.zeros(2)), g])
    g = -1.0 if dist <= BOWL_RADIUS * 0.5 else 1.0
    return np.array([*(delta if g > 0 else np.zeros(2)), g])


_MOVES = {(1, 0): "move right", (-1, 0): "move left", (0, 1): "move down", (0, -1): "move up"}


def move_phrase(delta: np.ndarray) -> str:
    """Primitive move name for a 2-D delta (image convention: +y is down)."""
    if np.linalg.norm(delta) < 1e-3:
        return "stop"
    axis = int(np.argmax(np.abs(delta)))
    sign = int(np.sign(delta[axis]))
    return _MOVES[(sign, 0) if axis == 0 else (0, sign)]
