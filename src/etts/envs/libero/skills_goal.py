"""Goal-suite skills: open a drawer, turn a stove knob, push an object to a region."""

from __future__ import annotations

from typing import Any

import numpy as np

from etts.envs.libero.scene import display_name
from etts.envs.libero.skills import CLOSE, OPEN, Command, Skill, _boxes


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


class OpenDrawer(_Phased):
    """Grasp the drawer's handle bar from above (fingers across it) and pull it out.

    Args:
        joint: the drawer's slide joint; `open_sign` is the sign of qpos change that opens it.
    """

    def __init__(self, joint: str, name: str, open_sign: float = -1.0, travel: float = 0.17) -> None:
        super().__init__(name)
        self.joint, self.open_sign, self.travel = joint, open_sign, travel
        self.grasp: np.ndarray | None = None
        self.dir = np.zeros(3)

    def _plan(self, priv: dict[str, Any]) -> None:
        j = priv["joints"][self.joint]
        self.dir = j["axis"] * self.open_sign
        centers, _, _ = _boxes(j["corners"])
        bar = centers[int(np.argmax(centers @ self.dir))]
        self.grasp = bar.copy()

    def step(self, priv: dict[str, Any]) -> Command:
        self.t += 1
        if self.grasp is None:
            self._plan(priv)
        assert self.grasp is not None
        eef, g, axis = priv["eef_pos"], self.grasp, self.dir[:2]
        q = priv["joints"][self.joint]["qpos"]
        if self.phase == "approach":
            above = g + np.array([0.0, 0.0, 0.08])
            if np.linalg.norm(above - eef) < 0.015 or self.t > 80:
                self._to("descend")
            return Command(above, OPEN, "approach", axis)
        if self.phase == "descend":
            if np.linalg.norm(g - eef) < 0.008 or self.t > 30:
                self._to("grasp")
            return Command(g, OPEN, "descend", axis, speed=0.5)
        if self.phase == "grasp":
            if self.t >= 12:
                self._to("pull")
            self.last_gripper = CLOSE
            return Command(g, CLOSE, "grasp", axis)
        if self.phase == "pull":
            if (q * self.open_sign) > self.travel - 0.02 or self.t > 60:
                self._to("release")
            return Command(g + self.dir * (self.travel + 0.02), CLOSE, "pull", axis, speed=0.6)
        if self.phase == "release":
            if self.t >= 8:
                self._to("retreat")
            self.last_gripper = OPEN
            return Command(eef.copy(), OPEN, "release", axis)
        if self.t > 12:
            self.done = True
        return Command(eef + np.array([0.0, 0.0, 0.08]) - self.dir * 0.03, OPEN, "retreat", axis)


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


class Push(_Phased):
    """Push `obj` along the table with the closed gripper until its centre is over `site`."""

    def __init__(self, obj: str, site: str, name: str) -> None:
        super().__init__(name)
        self.obj, self.site = obj, site

    def subtasks(self) -> list[str]:
        return [f"move behind the {display_name(self.obj)}", self.name]

    def subtask(self) -> str:
        return self.subtasks()[0 if self.phase in ("approach", "descend") else 1]

    def step(self, priv: dict[str, Any]) -> Command:
        self.t += 1
        eef = priv["eef_pos"]
        o = priv["objects"][self.obj]
        lo, hi = o["aabb"]
        center = (lo + hi) / 2.0
        goal = priv["sites"][self.site]["pos"]
        d = np.r_[goal[:2] - center[:2], 0.0]
        dist = float(np.linalg.norm(d))
        d /= dist + 1e-9
        radius = 0.5 * float(np.linalg.norm((hi - lo)[:2]) / np.sqrt(2))
        behind = np.r_[center[:2] - d[:2] * (radius + 0.025), lo[2] + 0.012]
        self.last_gripper = CLOSE
        if self.phase == "approach":
            above = behind + np.array([0.0, 0.0, 0.08])
            if np.linalg.norm(above - eef) < 0.015 or self.t > 80:
                self._to("descend")
            return Command(above, CLOSE, "approach", d[:2])
        if self.phase == "descend":
            if np.linalg.norm(behind - eef) < 0.01 or self.t > 30:
                self._to("push")
            return Command(behind, CLOSE, "descend", d[:2], speed=0.6)
        if self.phase == "push":
            if dist < 0.015 or self.t > 100:
                self._to("retreat")
            return Command(behind + d * min(0.05, dist + 0.01), CLOSE, "push", d[:2], speed=0.5)
        if self.t > 12:
            self.done = True
        return Command(eef + np.array([0.0, 0.0, 0.08]) - d * 0.02, CLOSE, "retreat", d[:2])
