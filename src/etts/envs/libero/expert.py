"""Scripted LIBERO experts: pick-and-place (and a few goal-suite skills) from privileged state.

The expert reads `Observation.privileged` (object poses and extents, region sites, the BDDL goal)
and drives the OSC_POSE delta controller with a saturated P-law towards waypoints. A plan is a
list of skills (`skills.py`), one per goal predicate; each skill is a small state machine whose
phase names are the move primitives the reasoning labels report.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from etts.envs.libero.plan import plan_for
from etts.envs.libero.skills import Command, Skill, rot_angle
from etts.types import Observation

POS_SCALE = 0.05  # metres per unit of action (OSC_POSE output_max)
ROT_SCALE = 0.5  # radians per unit of action
OPEN, CLOSE = -1.0, 1.0


def rot_log(r: np.ndarray) -> np.ndarray:
    """Axis-angle vector of rotation matrix `r`."""
    angle = rot_angle(r)
    if angle < 1e-6:
        return np.zeros(3)
    axis = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    if np.pi - angle < 1e-3:  # near pi: axis from the symmetric part
        w, v = np.linalg.eigh((r + r.T) / 2.0)
        axis = v[:, np.argmax(w)]
        return axis * angle
    return axis / (2.0 * np.sin(angle)) * angle


def down_frame(closing_axis: np.ndarray, current: np.ndarray) -> np.ndarray:
    """Gripper pointing down whose finger-closing axis (site x) is `closing_axis` (sign nearest current)."""
    a = np.array([closing_axis[0], closing_axis[1], 0.0])
    a /= np.linalg.norm(a) + 1e-12
    if a @ current[:, 0] < 0:
        a = -a
    z = np.array([0.0, 0.0, -1.0])
    return np.stack([a, np.cross(z, a), z], axis=1)


def osc_action(priv: dict[str, Any], cmd: Command, kp: float = 1.6, kr: float = 1.2) -> np.ndarray:
    """7-D OSC_POSE delta action driving the end effector towards `cmd`'s pose."""
    err = cmd.pos - priv["eef_pos"]
    dpos = err / POS_SCALE * kp
    dpos *= min(1.0, cmd.speed / (np.abs(dpos).max() + 1e-9))
    cur = priv["eef_mat"]
    target = down_frame(cmd.axis, cur) if cmd.axis is not None else cmd.mat if cmd.mat is not None else cur
    drot = np.clip(rot_log(target @ cur.T) / ROT_SCALE * kr, -1.0, 1.0)
    return np.concatenate([dpos, drot, [cmd.gripper]])


@dataclass
class ExpertInfo:
    """What the expert is doing at one step (the reasoning labels' source).

    Attributes:
        plan: the subtasks of the whole task, in order.
        subtask: the current subtask.
        phase: the current skill phase (`approach`, `descend`, `grasp`, `lift`, ...).
        target: the waypoint the end effector is driven to (world, metres).
        done: every skill finished.
    """

    plan: list[str] = field(default_factory=list)
    subtask: str = ""
    phase: str = ""
    target: np.ndarray | None = None
    done: bool = False


class LiberoExpert:
    """A scripted policy for LIBERO tasks (a `Policy`: `reset()`, `act(obs)`).

    The plan is built from `obs.privileged["goal"]` at the first `act` after `reset`; `info`
    describes the current step (the reasoning labels' source).
    """

    def __init__(self, resume: bool = False) -> None:
        self.skills: list[Skill] = []
        self.index = 0
        self.info = ExpertInfo()
        self.resume = resume  # taking over mid-task: the first skill starts from the state it finds

    def reset(self) -> None:
        self.skills, self.index, self.info = [], 0, ExpertInfo()

    def act(self, obs: Observation) -> np.ndarray:
        priv = dict(obs.privileged)
        if not self.skills:
            self.skills = plan_for(priv)
            self.index = 0
            if self.resume and self.skills and hasattr(self.skills[0], "resume"):
                self.skills[0].resume(priv)
        plan = [sub for s in self.skills for sub in s.subtasks()]
        while self.index < len(self.skills) and self.skills[self.index].done:
            self.index += 1
        if self.index >= len(self.skills):
            self.info = ExpertInfo(plan=plan, subtask="done", phase="stop", target=priv["eef_pos"], done=True)
            return np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, self.skills[-1].last_gripper if self.skills else OPEN])
        skill = self.skills[self.index]
        cmd = skill.step(priv)
        self.info = ExpertInfo(plan=plan, subtask=skill.subtask(), phase=cmd.phase, target=cmd.pos)
        return osc_action(priv, cmd)


def run_episode(
    env: Any, task: str, episode: int, seed: int, record: bool = False, noise: float = 0.0, prefix: Any = None,
    max_steps: int = 0,
) -> dict[str, Any]:
    """Runs the expert for one episode of `task` in `env`; returns success, steps and (optionally) the trace.

    With `record`, also returns `observations`, `actions` and `infos` per step (for demos and labels).
    With `noise` > 0 the *executed* translation is perturbed by temporally correlated Gaussian noise
    of that standard deviation (action units) while the recorded action stays the expert's (DART):
    demonstrations then show how the expert recovers from the small errors a learned policy makes.
    With `prefix(env, obs) -> (obs, done)`, another controller (a learned policy) drives first and the
    expert takes over from wherever it left the robot (carrying on with an object the policy already
    holds: `PickPlace.resume`); only the expert's part is recorded (recovery demonstrations from the
    states that policy visits, DAgger-style). `max_steps` > 0 stops the
    expert after that many steps (`success` stays False unless the task finished by then).
    """
    expert = LiberoExpert(resume=prefix is not None)
    obs = env.reset(task, episode, seed)
    if prefix is not None:
        obs, done = prefix(env, obs)
        if done:
            return {"task": task, "episode": episode, "seed": seed, "success": False, "steps": 0, "prefix_done": True}
    observations, actions, infos = [], [], []
    success, steps = False, 0
    rng, drift = np.random.default_rng([seed, episode, 7]), np.zeros(3)
    while True:
        action = expert.act(obs)
        if record:
            observations.append(obs)
            actions.append(action)
            infos.append(expert.info)
        executed = action
        if noise > 0:
            drift = 0.8 * drift + 0.6 * rng.normal(0.0, noise, 3)
            executed = action.copy()
            executed[:3] = np.clip(executed[:3] + drift, -1.0, 1.0)
        result = env.step(executed)
        steps += 1
        obs = result.observation
        if result.done:
            success = result.success
            break
        if max_steps and steps >= max_steps:
            break
    out: dict[str, Any] = {"task": task, "episode": episode, "seed": seed, "success": bool(success), "steps": steps}
    if record:
        out.update(observations=observations, actions=np.array(actions), infos=infos)
    return out
