"""Per-embodiment conventions of robot clients: image orientation and episode boundaries.

Light (numpy only): adapters that send images to remote models (`etts.policies.openpi`) use the
same transforms as the server's observation mapping (`etts.serve.mapping`), which sits above the
policies and imports them from here.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

ImageTransform = Literal["none", "hflip", "vflip", "rot180"]
IMAGE_TRANSFORMS: dict[str, str] = {
    "none": "upright (row 0 is the top of the scene, column 0 its left)",
    "hflip": "upright mirrored left-right (img[:, ::-1])",
    "vflip": "upright flipped upside down (img[::-1]; raw OpenGL / LIBERO renders)",
    "rot180": "upright rotated by 180 degrees (img[::-1, ::-1])",
}
"""Each transform -> what the client's images are; every one is its own inverse."""


def transform_image(image: np.ndarray, transform: str) -> np.ndarray:
    """Applies (and so undoes, as each is an involution) one of `IMAGE_TRANSFORMS` to HxWx3 `image`."""
    if transform not in IMAGE_TRANSFORMS:
        raise ValueError(f"unknown image transform {transform!r} (allowed: {', '.join(IMAGE_TRANSFORMS)})")
    if transform == "hflip":
        image = image[:, ::-1]
    elif transform == "vflip":
        image = image[::-1]
    elif transform == "rot180":
        image = image[::-1, ::-1]
    return np.ascontiguousarray(image)


@dataclass
class EpisodeBoundary:
    """When a frame starts a new episode, for clients that never send a reset control frame.

    openpi's example loops keep one connection for every episode and send no reset. Once a client
    has sent a `reset`/`episode_start` control frame, the server leaves episodes to it.

    Attributes:
        prompt: a prompt that differs from the previous frame's starts an episode.
        state_jump: a change of the state between consecutive frames larger than this (Euclidean,
            over `state_dims`) starts an episode; 0 disables it. Pick it above what one reply's
            actions can move the robot.
        state_dims: indices of the state entries compared (empty: all).
    """

    prompt: bool = True
    state_jump: float = 0.0
    state_dims: list[int] = field(default_factory=list)

    def describe(self) -> dict[str, Any]:
        return {"prompt_change": self.prompt, "state_jump": self.state_jump or None,
                "state_dims": list(self.state_dims) or "all"}


@dataclass
class ChunkRollout:
    """A linear model of how an action moves the state, to fill chunks by open-loop rollout.

    Row k+1 of a chunk is the policy's action on the observation of row k with its state advanced
    by `gain * action[action_dims]` in `state_dims` (the image stays the last one received).

    Attributes:
        state_dims: state entries an action moves.
        action_dims: the action entries that move them, one per state entry.
        gain: state change per unit action per control step.
    """

    state_dims: list[int] = field(default_factory=list)
    action_dims: list[int] = field(default_factory=list)
    gain: float = 0.0

    def check(self) -> str | None:
        """Why this model cannot be used, or None."""
        if not self.state_dims or len(self.state_dims) != len(self.action_dims) or self.gain <= 0:
            return "rollout needs state_dims and action_dims of the same non-zero length and gain > 0"
        return None

    def advance(self, state: np.ndarray, action: np.ndarray) -> np.ndarray:
        """The state one control step after `action` (float32)."""
        out = np.array(state, dtype=np.float32)
        out[self.state_dims] += self.gain * np.asarray(action, dtype=np.float32)[self.action_dims]
        return out

    def describe(self) -> dict[str, Any]:
        return {"state_dims": list(self.state_dims), "action_dims": list(self.action_dims), "gain": self.gain}


LIBERO_ROLLOUT = ChunkRollout(state_dims=[0, 1, 2], action_dims=[0, 1, 2], gain=0.013)
"""LIBERO's OSC_POSE moves the end effector ~1.3 cm per unit xyz action per step, in the state's world frame."""
ENV_ROLLOUTS: dict[str, ChunkRollout] = {"libero": LIBERO_ROLLOUT, "libero_plus": LIBERO_ROLLOUT}
"""Env types whose chunks can be filled by rollout (the tabletop envs cannot: their scripted
policies read the simulator's gripper position, which a state model does not advance)."""


def env_rollout(env_type: str) -> ChunkRollout | None:
    """The state model of an env type's chunk rollout (`chunk_fill: rollout`), or None."""
    return ENV_ROLLOUTS.get(env_type)
