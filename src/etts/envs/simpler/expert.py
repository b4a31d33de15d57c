"""A scripted pick-and-place expert for SimplerEnv's WidowX tasks, from the simulator's state.

It reads `Observation.privileged` (the TCP's and both objects' world poses) and returns Bridge-format
actions (the env's default `action_format`): move above the source object while turning the
gripper to the object's yaw, descend, close, lift, move above the target, lower, open. The WidowX
base faces the world's -x, so a world displacement (dx, dy, dz) is the action (-dx, -dy, dz).
It is a scripted component: real policies never see the privileged state.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

#: the phases in order, and the plan sentence each is a step of
PHASES = ("reach", "descend", "close", "lift", "carry", "lower", "release")


@dataclass(frozen=True)
class Motion:
    """Per-task heights (metres, relative to the objects' origins) and limits.

    Attributes:
        hover: height above the source to reach before descending.
        grasp: TCP height above the source's origin to close at.
        lift: height above the grasp to lift to before carrying.
        place: TCP height above the target's origin to open at.
        step: the largest displacement per control step, per axis.
        turn_step: the largest yaw change per control step (rad).
        tol: the xy distance at which a reach or carry counts as arrived.
    """

    hover: float = 0.06
    grasp: float = 0.0
    lift: float = 0.08
    place: float = 0.04
    step: float = 0.02
    turn_step: float = 0.15
    tol: float = 0.01


MOTIONS: dict[str, Motion] = {
    "widowx_spoon_on_towel": Motion(),
    "widowx_carrot_on_plate": Motion(),
    "widowx_stack_cube": Motion(place=0.045),
    "widowx_put_eggplant_in_basket": Motion(lift=0.12, place=0.08),
}


def yaw_of(quat_wxyz: Any) -> float:
    """The rotation about world z of a (w, x, y, z) quaternion."""
    w, x, y, z = (float(v) for v in quat_wxyz)
    return float(np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))


class PickPlaceExpert:
    """One episode's expert: call `act` once per control step (it advances its phase)."""

    def __init__(self, motion: Motion) -> None:
        self.m = motion
        self.phase = PHASES[0]
        self._count = 0
        self._turn: float | None = None
        self._turned = 0.0
        self._z0 = 0.0

    def act(self, privileged: Mapping[str, Any]) -> np.ndarray:
        """The Bridge-format action (dx, dy, dz, droll, dpitch, dyaw, gripper: 1 open) for this state."""
        m = self.m
        tcp = np.asarray(privileged["tcp_pose"][:3], dtype=np.float64)
        src = np.asarray(privileged["source_obj_pose"][:3], dtype=np.float64)
        tgt = np.asarray(privileged["target_obj_pose"][:3], dtype=np.float64)
        if self._turn is None:
            # a parallel gripper grasps the same at yaw and yaw + pi: turn by the least
            self._turn = (yaw_of(privileged["source_obj_pose"][3:]) + np.pi / 2) % np.pi - np.pi / 2
        gripper, dyaw = 1.0, 0.0
        goal = tcp
        if self.phase == "reach":
            goal = src + np.array([0.0, 0.0, m.hover])
            dyaw = float(np.clip(self._turn - self._turned, -m.turn_step, m.turn_step))
            self._turned += dyaw
            if np.linalg.norm((goal - tcp)[:2]) < m.tol and abs(self._turn - self._turned) < 1e-9:
                self.phase = "descend"
        if self.phase == "descend":
            goal = src + np.array([0.0, 0.0, m.grasp])
            if abs(goal[2] - tcp[2]) < 0.008:
                self.phase, self._count, self._z0 = "close", 0, float(src[2])
        if self.phase == "close":
            goal, gripper = tcp, 0.0
            self._count += 1
            if self._count >= 3:  # the fingers take a few steps to close
                self.phase = "lift"
        if self.phase == "lift":
            # the grasp height, not the object's (which rises with it)
            goal, gripper = np.r_[tcp[:2], self._z0 + m.lift], 0.0
            if tcp[2] > self._z0 + m.lift - 0.02:
                self.phase = "carry"
        if self.phase == "carry":
            goal, gripper = np.r_[tgt[:2], max(float(tgt[2]), self._z0) + m.lift], 0.0
            if np.linalg.norm((goal - tcp)[:2]) < m.tol:
                self.phase = "lower"
        if self.phase == "lower":
            goal, gripper = tgt + np.array([0.0, 0.0, m.place]), 0.0
            if abs(goal[2] - tcp[2]) < 0.01:
                self.phase = "release"
        if self.phase == "release":
            goal, gripper = tcp, 1.0
        d = np.clip(goal - tcp, -m.step, m.step)
        return np.array([-d[0], -d[1], d[2], 0.0, 0.0, dyaw, gripper])
