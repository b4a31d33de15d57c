"""Ground-truth E-CoT reasoning for expert LIBERO steps, from privileged state and the camera model.

Fields follow `etts.reasoning.ecot` (task, plan, boxes, subtask_reasoning, subtask,
move_reasoning, move, points): boxes and gripper points are pixel coordinates of the upright
agentview image rescaled to `coord_size` (E-CoT's 256 by default); `points` is the current gripper
position followed by the next `future` ones.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from etts.envs.libero.expert import CLOSE, OPEN, ExpertInfo, osc_action
from etts.envs.libero.plan import plan_for
from etts.envs.libero.scene import display_name
from etts.envs.libero.skills import HELD_WIDTH, PickPlace, _finger_gap
from etts.types import Observation

FUTURE = 4  # gripper positions a label looks ahead (`points`: the current one and the next FUTURE)
AXES = (("forward", "backward"), ("left", "right"), ("up", "down"))  # robot frame: +x, +y, +z

GRIPPER_PHASES = {"grasp": "close gripper", "release": "open gripper"}

PHASE_REASONS = {
    "approach": "The gripper is empty, so it first moves above the {obj}.",
    "descend": "The gripper is above the {obj} and lowers around it.",
    "grasp": "The {obj} is between the fingers, so the gripper closes.",
    "lift": "The {obj} is grasped and is lifted off its support.",
    "transport": "The {obj} is held and is carried towards the {target}.",
    "lower": "The {obj} is above the {target} and is lowered.",
    "release": "The {obj} is at the {target}, so the gripper opens.",
    "retreat": "The {obj} has been placed; the gripper moves away.",
    "stop": "The task is complete.",
}


def move_primitive(action: np.ndarray, prev_gripper: float | None) -> str:
    """E-CoT-style move from a 7-D OSC delta action: `close gripper`, `move forward left`, `stop`..."""
    g = float(action[6])
    if prev_gripper is not None and np.sign(g) != np.sign(prev_gripper):
        return "close gripper" if g > 0 else "open gripper"
    d = np.asarray(action[:3], dtype=np.float64)
    peak = float(np.abs(d).max())
    if peak < 0.05:
        return "rotate" if np.abs(action[3:6]).max() > 0.1 else "stop"
    words = [AXES[i][0 if d[i] > 0 else 1] for i in range(3) if abs(d[i]) >= 0.4 * peak]
    return "move " + " ".join(words)


def visible_boxes(obs: Observation, camera: str = "agentview", coord_size: int = 256) -> dict[str, list[int]]:
    """Name -> [x1, y1, x2, y2] of every object whose projected box meets the image.

    With a segmentation in `obs.privileged`, objects with no segmented pixel (occluded) are left out.
    """
    cam = obs.cameras[camera]
    h, w = obs.images[camera].shape[:2]
    seg = obs.privileged.get("segmentation")
    out: dict[str, list[int]] = {}
    for name, o in obs.privileged["objects"].items():
        corners = np.asarray(o["corners"])
        depth = (np.c_[corners, np.ones(len(corners))] @ cam.extrinsics.T)[:, 2]
        if (depth <= 0.01).any():
            continue
        uv = cam.project(corners)
        x1, y1 = np.clip(uv.min(0), 0, [w, h])
        x2, y2 = np.clip(uv.max(0), 0, [w, h])
        if x2 - x1 < 1 or y2 - y1 < 1:
            continue
        if seg is not None and not (seg["objects"] == seg["names"].index(name)).any():
            continue
        label = display_name(name)
        k = 2
        while label in out:
            label, k = f"{display_name(name)} {k}", k + 1
        sx, sy = coord_size / w, coord_size / h
        out[label] = [round(x1 * sx), round(y1 * sy), round(x2 * sx), round(y2 * sy)]
    return out


def gripper_points(
    observations: Sequence[Observation], t: int, future: int = FUTURE, camera: str = "agentview", coord_size: int = 256
) -> list[list[int]]:
    """Pixel positions of the end effector at steps t, t+1, ..., t+future (clamped at the end)."""
    cam = observations[t].cameras[camera]
    h, w = observations[t].images[camera].shape[:2]
    idx = [min(t + k, len(observations) - 1) for k in range(future + 1)]
    uv = cam.project(np.stack([observations[i].privileged["eef_pos"] for i in idx]))
    return [[round(u * coord_size / w), round(v * coord_size / h)] for u, v in uv]


def label_step(
    observations: Sequence[Observation],
    actions: np.ndarray,
    infos: Sequence[ExpertInfo],
    t: int,
    future: int = FUTURE,
    coord_size: int = 256,
) -> dict[str, Any]:
    """The E-CoT fields of step `t` of a recorded expert episode."""
    obs, info = observations[t], infos[t]
    obj, target = _subjects(info.subtask, obs)
    reason = PHASE_REASONS.get(info.phase, "").format(obj=obj, target=target)
    if info.phase in GRIPPER_PHASES:  # the whole closing/opening phase, not only its first step
        move = GRIPPER_PHASES[info.phase]
    else:
        move = move_primitive(actions[t], actions[t - 1][6] if t > 0 else None)
    return {
        "task": obs.instruction,
        "plan": ", ".join(info.plan),
        "boxes": visible_boxes(obs, coord_size=coord_size),
        "subtask_reasoning": reason,
        "subtask": info.subtask,
        "move_reasoning": f"To {info.subtask}, the gripper should {move}." if move != "stop" else reason,
        "move": move,
        "points": gripper_points(observations, t, future, coord_size=coord_size),
    }


def label_episode(
    observations: Sequence[Observation], actions: np.ndarray, infos: Sequence[ExpertInfo], **kw: Any
) -> list[dict[str, Any]]:
    """E-CoT fields for every step of a recorded episode."""
    return [label_step(observations, actions, infos, t, **kw) for t in range(len(observations))]


def _subjects(subtask: str, obs: Observation) -> tuple[str, str]:
    """(object, target) display names from the goal predicate, for the reasoning templates."""
    goal = obs.privileged.get("goal") or [[]]
    args = goal[0][1:] if goal and len(goal[0]) >= 2 else []
    obj = display_name(args[0]) if args else "object"
    target = display_name(args[1]) if len(args) > 1 else "target"
    return obj, target


def expert_now(obs: Observation) -> dict[str, Any]:
    """What the scripted expert would do from this state: plan, subtask, phase, move and its 7-D action.

    A fresh expert takes over at `obs` (`PickPlace.resume`) (stateless, so any worker and any resume
    gives the same answer); phases the state has already completed (a descent that has arrived, a lift
    that is high enough) are stepped through at once, so the answer is the phase the expert would be
    in now, not the one it starts in. The move is the label's (`move_primitive`), with the gripper as
    it is: a closed, empty gripper that should open reads `open gripper`. Privileged state: for
    oracle verifiers and diagnostics, never a model input. Defined for plans of one pick-and-place
    (LIBERO-Object, LIBERO-Spatial); raises ValueError for others, where a mid-task takeover is not.
    """
    priv = dict(obs.privileged)
    try:
        skills = plan_for(priv)
    except NotImplementedError as e:
        raise ValueError(f"the LIBERO oracle needs a plan of one pick-and-place; {obs.instruction!r}: {e}") from e
    if len(skills) != 1 or not isinstance(skills[0], PickPlace):
        raise ValueError(
            f"the LIBERO oracle needs a plan of one pick-and-place (LIBERO-Object, LIBERO-Spatial); "
            f"{obs.instruction!r} plans {[sub for s in skills for sub in s.subtasks()]}"
        )
    skill = skills[0]
    skill.resume(priv)
    cmd = skill.step(priv)
    for _ in range(6):  # phases already complete at this state: the expert would be past them now
        if skill.phase == cmd.phase or skill.done:
            break
        cmd = skill.step(priv)
    action = osc_action(priv, cmd)
    closed = _finger_gap(priv) < HELD_WIDTH[1]
    if cmd.phase in GRIPPER_PHASES:
        move = GRIPPER_PHASES[cmd.phase]
    else:
        move = move_primitive(action, CLOSE if closed else OPEN)
    plan = ", ".join(skill.subtasks())  # the label's `plan` field (`label_step`)
    return {"plan": plan, "subtask": skill.subtask(), "phase": cmd.phase, "move": move, "action": action}


def takeover_succeeds(env: Any, task: str, state: int, steps: int) -> bool:
    """Drives `env` from init state `state` of `task` with `expert_now`'s action at every step (a
    fresh takeover each time) for at most `steps` steps; True when the task succeeds. The oracle
    verifiers judge by that answer, so where this fails they are no judge of the task."""
    obs = env.reset(task, state, 0)
    for _ in range(steps):
        result = env.step(np.asarray(expert_now(obs)["action"]))
        obs = result.observation
        if result.done:
            return bool(result.success)
    return False

