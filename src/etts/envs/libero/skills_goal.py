"""Goal-suite skills: open a drawer, turn a stove knob, push an object to a region."""

from __future__ import annotations

from typing import Any

import numpy as np

from etts.envs.libero.skills import CLOSE, OPEN, Command, Skill, _boxes, rot_angle


def _rz(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


class _Phased(Skill):
    """Shared phase bookkeeping."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.phase, self.t = "approach", 0
        self.done = False
        self.last_gripper = OPEN

    def _to(self, phase: str) -> None:
        self.phase, self.t = phase, 0

    def subtasks(self) -> list[str]:
        return [self.name]


def _front_frame(out: np.ndarray, current: np.ndarray) -> np.ndarray:
    """Level gripper pointing along -`out` (into the drawer), fingers closing vertically.

    Of the two such frames (closing axis up or down) the one nearer `current` is returned.
    """
    d = np.array([out[0], out[1], 0.0])
    d /= np.linalg.norm(d) + 1e-12
    frames = []
    for up in (1.0, -1.0):
        x = np.array([0.0, 0.0, up])
        frames.append(np.stack([x, np.cross(-d, x), -d], axis=1))
    return max(frames, key=lambda m: float(np.trace(m @ current.T)))  # larger trace: smaller rotation


def _down_from_front(front: np.ndarray) -> np.ndarray:
    """The down-pointing frame reached from `front` by pitching 90 degrees about the bar.

    Turning back this way (closing axis along the pull) avoids the ambiguous half-turn a
    down frame chosen from a vertical closing axis could ask of the wrist.
    """
    x = front[:, 2] * np.sign(front[2, 0])  # the bar's pitch maps closing axis +z to -out
    z = np.array([0.0, 0.0, -1.0])
    return np.stack([x, np.cross(z, x), z], axis=1)


def _half_open(priv: dict[str, Any], width: float = 0.022) -> float:
    """Gripper command that holds each finger about `width` from the centre (the ramp integrates signs)."""
    q = np.asarray(priv["gripper_qpos"], dtype=np.float64)
    opening = float(q[0] - q[1]) / 2.0
    return CLOSE if opening > width + 0.003 else OPEN if opening < width - 0.003 else 0.0


class OpenDrawer(_Phased):
    """Grasp the drawer's handle bar from the front (gripper level, fingers above and below it), pull.

    From above, a middle drawer's handle is under the top drawer's, and the open fingers straddle
    the drawer front; from the front only the bar is between the fingers. Half-open fingers keep
    clear of the neighbouring drawers' handles, 7 cm above and below. Phases: approach (in front
    of the bar, turning level), reach, grasp, pull, release, retreat (off the bar, then up while
    turning down again).

    Args:
        joint: the drawer's slide joint; `open_sign` is the sign of qpos change that opens it.
    """

    def __init__(self, joint: str, name: str, open_sign: float = -1.0, travel: float = 0.15) -> None:
        super().__init__(name)
        self.joint, self.open_sign, self.travel = joint, open_sign, travel
        self.grasp: np.ndarray | None = None
        self.dir = np.zeros(3)
        self.mat = np.eye(3)

    def _plan(self, priv: dict[str, Any]) -> None:
        j = priv["joints"][self.joint]
        self.dir = np.asarray(j["axis"], dtype=np.float64) * self.open_sign
        centers, _, _ = _boxes(j["corners"])
        self.grasp = centers[int(np.argmax(centers @ self.dir))].copy()  # the bar: the most outward box
        self.mat = _front_frame(self.dir, np.asarray(priv["eef_mat"]))

    def step(self, priv: dict[str, Any]) -> Command:
        self.t += 1
        if self.grasp is None:
            self._plan(priv)
        assert self.grasp is not None
        eef, mat = priv["eef_pos"], self.mat
        g = self.grasp + mat[:, 2] * 0.005  # pads' centre 5 mm past the bar's axis, into the drawer
        opened = self.open_sign * float(priv["joints"][self.joint]["qpos"])
        if self.phase == "approach":
            front = g + self.dir * 0.09
            aligned = rot_angle(mat @ np.asarray(priv["eef_mat"]).T) < 0.15
            if (np.linalg.norm(front - eef) < 0.015 and aligned) or self.t > 80:
                self._to("reach")
            return Command(front, _half_open(priv), "approach", mat=mat)
        if self.phase == "reach":
            if np.linalg.norm(g - eef) < 0.006 or self.t > 40:
                self._to("grasp")
            return Command(g, _half_open(priv), "reach", mat=mat, speed=0.5)
        if self.phase == "grasp":
            if self.t >= 12:
                self._to("pull")
            self.last_gripper = CLOSE
            return Command(g, CLOSE, "grasp", mat=mat)
        if self.phase == "pull":
            if opened > self.travel or self.t > 60:
                self._to("release")
            return Command(g + self.dir * (self.travel + 0.03), CLOSE, "pull", mat=mat, speed=0.6)
        if self.phase == "release":
            if self.t >= 8:
                self._to("back")
            self.last_gripper = OPEN
            return Command(eef.copy(), OPEN, "release", mat=mat)
        off = g + self.dir * (max(opened, 0.0) + 0.08)
        if self.phase == "back":  # off the bar before the fingers turn down
            if np.linalg.norm(off - eef) < 0.02 or self.t > 20:
                self._to("retreat")
            return Command(off, OPEN, "retreat", mat=mat)
        down = _down_from_front(mat)
        up = off + np.array([0.0, 0.0, 0.12])
        if (np.linalg.norm(up - eef) < 0.03 and rot_angle(down @ np.asarray(priv["eef_mat"]).T) < 0.2) or self.t > 40:
            self.done = True
        return Command(up, OPEN, "retreat", mat=down)


class TurnKnob(_Phased):
    """Grasp a knob's bar across its width and turn the gripper about the knob's hinge."""

    def __init__(self, joint: str, name: str, target: float = 0.9) -> None:
        super().__init__(name)
        self.joint, self.target = joint, target
        self.grasp: np.ndarray | None = None
        self.axis = np.zeros(2)
        self.mat0: np.ndarray | None = None

    def _plan(self, priv: dict[str, Any]) -> None:
        j = priv["joints"][self.joint]
        centers, axes, halves = _boxes(j["corners"])
        top = centers[:, 2] + np.abs(axes[:, :, 2] * halves).sum(1)
        k = int(np.argmax(top))  # the knob's handle: the highest box of the moving body
        long_axis = axes[k][int(np.argmax(halves[k] * (1 - np.abs(axes[k][:, 2]))))]
        self.axis = np.array([-long_axis[1], long_axis[0]])  # close across the bar
        self.grasp = np.array([centers[k][0], centers[k][1], top[k] - 0.012])

    def step(self, priv: dict[str, Any]) -> Command:
        self.t += 1
        if self.grasp is None:
            self._plan(priv)
        assert self.grasp is not None
        eef, g = priv["eef_pos"], self.grasp
        j = priv["joints"][self.joint]
        if self.phase == "approach":
            above = g + np.array([0.0, 0.0, 0.08])
            if np.linalg.norm(above - eef) < 0.015 or self.t > 80:
                self._to("descend")
            return Command(above, OPEN, "approach", self.axis)
        if self.phase == "descend":
            if np.linalg.norm(g - eef) < 0.008 or self.t > 30:
                self._to("grasp")
                self.mat0 = np.array(priv["eef_mat"])
            return Command(g, OPEN, "descend", self.axis, speed=0.5)
        if self.phase == "grasp":
            if self.t >= 12:
                self._to("turn")
            self.last_gripper = CLOSE
            return Command(g, CLOSE, "grasp", self.axis)
        if self.phase == "turn":
            assert self.mat0 is not None
            angle = self.target + 0.3
            rot = _rz(angle)
            pos = j["anchor"] + rot @ (g - j["anchor"])
            if j["qpos"] > self.target or self.t > 50:
                self._to("release")
            return Command(pos, CLOSE, "turn", mat=rot @ self.mat0, speed=0.5)
        if self.phase == "release":
            if self.t >= 8:
                self._to("retreat")
            self.last_gripper = OPEN
            return Command(eef.copy(), OPEN, "release", mat=priv["eef_mat"])
        if self.t > 12:
            self.done = True
        return Command(eef + np.array([0.0, 0.0, 0.08]), OPEN, "retreat", mat=priv["eef_mat"])

