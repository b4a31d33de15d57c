"""Skills of the scripted LIBERO expert: small state machines over privileged state.

A skill turns the scene into a `Command` (end-effector waypoint, gripper, finger axis) at every
step. `plan_for` maps the BDDL goal predicates to skills.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from etts.envs.libero.scene import display_name

OPEN, CLOSE = -1.0, 1.0
HELD_WIDTH = (0.01, 0.074)  # finger gap (m) of a closed grasp on an object: empty closes to ~0, open is ~0.078
# a grasp on a thin part (the bowl's rim) settles at a gap of 4-5 mm; an empty grip settles below 2 mm
HELD_MIN_GAP = 0.0035
STALL_SPEED = 0.01  # m/s of end-effector speed below which a descent counts as stalled


@dataclass
class Command:
    """One control target. `axis`: horizontal finger-closing direction (None: keep orientation)."""

    pos: np.ndarray
    gripper: float
    phase: str
    axis: np.ndarray | None = None
    mat: np.ndarray | None = None
    speed: float = 1.0


class Skill:
    """Base: `step(priv) -> Command`; `done` once finished; `name` is the plan entry."""

    name = ""
    done = False
    last_gripper = OPEN

    def step(self, priv: dict[str, Any]) -> Command:  # pragma: no cover - abstract
        raise NotImplementedError

    def subtask(self) -> str:
        return self.name

    def subtasks(self) -> list[str]:
        return [self.name]


def rot_angle(r: np.ndarray) -> float:
    """Rotation angle of rotation matrix `r` (radians, in [0, pi])."""
    return float(np.arccos(np.clip((np.trace(r) - 1.0) / 2.0, -1.0, 1.0)))


def _finger_gap(priv: dict[str, Any]) -> float:
    """Distance between the two fingers (m), from the gripper joint positions."""
    q = np.asarray(priv["gripper_qpos"], dtype=np.float64)
    return float(abs(q[0] - q[-1]))


def _gap_speed(priv: dict[str, Any]) -> float:
    """How fast the finger gap grows (m/s; negative while closing); 0 without `gripper_qvel`."""
    v = priv.get("gripper_qvel")
    if v is None:
        return 0.0
    q, v = np.asarray(priv["gripper_qpos"], dtype=np.float64), np.asarray(v, dtype=np.float64)
    return float(np.sign(q[0] - q[-1]) * (v[0] - v[-1]))


FINGER_SPEED = 0.004  # m/s of gap change above which the fingers count as moving (the expert's settled
# test is 2e-4 m per 20 Hz step)
OPENING_SPEED = 0.03  # m/s of gap growth that counts as letting go: an opening gripper widens at ~0.15 m/s,
# while a held object jolting in transit can widen the gap at ~0.01 m/s for a step


def _extent(o: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    return o["aabb"][0], o["aabb"][1]


def _short_axis(corners: np.ndarray) -> np.ndarray | None:
    """Horizontal direction of the object's smallest footprint extent (None when about round)."""
    xy = corners[:, :2] - corners[:, :2].mean(0)
    w, v = np.linalg.eigh(xy.T @ xy / len(xy))
    return v[:, 0] if w[0] < 0.6 * w[1] else None


def _boxes(corners: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Oriented boxes from 8-corner groups: centres (G, 3), unit axes (G, 3, 3), half sizes (G, 3)."""
    c = corners.reshape(-1, 8, 3)
    center = c.mean(1)
    half_vecs = np.stack([(c[:, 4] - c[:, 0]), (c[:, 2] - c[:, 0]), (c[:, 1] - c[:, 0])], axis=1) / 2.0
    half = np.linalg.norm(half_vecs, axis=2)
    axes = half_vecs / np.maximum(half[..., None], 1e-9)
    return center, axes, half


def _box_distance(boxes: list[tuple[np.ndarray, np.ndarray, np.ndarray]], p: np.ndarray) -> float:
    """Distance from point `p` to the nearest of the boxes (0 inside)."""
    best = np.inf
    for center, axes, half in boxes:
        local = np.einsum("gij,gj->gi", axes, p - center)
        out = np.maximum(np.abs(local) - half, 0.0)
        best = min(best, float(np.linalg.norm(out, axis=1).min()))
    return best


@dataclass
class Place:
    """Where a picked object goes: xy of its centre, and the height of its bottom at release."""

    target: str
    xy: np.ndarray
    bottom_z: float
    top_z: float


class PickPlace(Skill):
    """Pick `obj` (top grasp, or rim grasp for bowls) and release it over `place`.

    Phases: approach, descend, grasp, lift, transport, lower, release, retreat. A grasp that did not
    lift the object, or a drop in transit, restarts from `approach` (up to `retries` times).
    """

    def __init__(self, obj: str, place_fn: Any, name: str, target: str, retries: int = 3) -> None:
        self.obj, self.place_fn, self.name, self.retries = obj, place_fn, name, retries
        self.target = target
        self._to("approach")
        self.grasp: np.ndarray | None = None
        self.axis: np.ndarray | None = None
        self.offset = np.zeros(3)  # eef - object centre while held
        self.carry_z = 0.0
        self.obj_z0 = 0.0
        self.planned_at = np.zeros(3)
        self.done = False
        self.last_gripper = OPEN

    def subtasks(self) -> list[str]:
        """The plan entries of this skill, in order."""
        what = display_name(self.obj)
        prep = "in" if " in the " in self.name else "on"
        return [f"move to the {what}", f"pick up the {what}", f"move to the {self.target}", f"place the {what} {prep} the {self.target}"]

    def subtask(self) -> str:
        i = {"approach": 0, "descend": 1, "grasp": 1, "lift": 1, "transport": 2}.get(self.phase, 3)
        return self.subtasks()[i]

    def _plan_grasp(self, priv: dict[str, Any]) -> None:
        o = priv["objects"][self.obj]
        lo, hi = _extent(o)
        center = (lo + hi) / 2.0
        height = hi[2] - lo[2]
        if "bowl" in self.obj or "plate" in self.obj:
            self.grasp, self.axis = self._rim_grasp(priv, o)
        else:
            self.grasp = np.array([center[0], center[1], lo[2] + np.clip(0.6 * height, 0.012, max(0.012, height - 0.025))])
            self.axis = _short_axis(o["corners"])
        self.obj_z0 = float(o["pos"][2])
        self.planned_at = np.array(o["pos"], dtype=np.float64)

    def _rim_grasp(self, priv: dict[str, Any], o: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
        """A point on the bowl's wall just below the rim, on the side with the most clearance.

        The rim comes from the bowl's largest geom box (bowls may sit tilted): its axis nearest
        the world vertical is the bowl's axis, the smaller other half-size its rim radius. Each
        candidate is scored by the outer and inner fingers' distance to other objects' boxes.
        """
        centers, axes, halves = _boxes(o["corners"])
        k = int(np.argmax(np.prod(halves, axis=1)))
        c, ax, h = centers[k], axes[k], halves[k]
        up_i = int(np.argmax(np.abs(ax[:, 2])))
        up = ax[up_i] * np.sign(ax[up_i, 2])
        e1, e2 = (ax[i] for i in range(3) if i != up_i)
        radius = min(h[i] for i in range(3) if i != up_i)
        top = c + up * h[up_i]
        below = min(0.015, h[up_i])  # how far below the rim the fingers close (plates are ~2 cm tall)
        boxes = [_boxes(v["collision_corners"]) for n, v in priv["objects"].items() if n != self.obj]
        best: tuple[float, np.ndarray, np.ndarray] | None = None
        for ang in np.linspace(0, 2 * np.pi, 24, endpoint=False):
            radial = np.cos(ang) * e1 + np.sin(ang) * e2
            p = top + radial * (radius - 0.005) - up * below
            flat = np.array([radial[0], radial[1], 0.0])
            flat /= np.linalg.norm(flat) + 1e-12
            fingers = [p + flat * 0.03 + np.array([0, 0, dz]) for dz in (0.0, 0.03, 0.06)]
            fingers += [p - flat * 0.03 + np.array([0, 0, dz]) for dz in (0.03, 0.06)]
            clear = min((_box_distance(boxes, f) for f in fingers), default=1.0)
            # On a tilted bowl the wall is vertical only where the rim is level (across the tilt):
            # vertical fingers slip off the inclined wall at the rim's high and low points.
            inclined = abs(float(flat[:2] @ up[:2]))
            score = min(clear, 0.03) + 0.2 * p[2] - 0.002 * flat[0] - 0.05 * inclined
            if best is None or score > best[0]:
                best = (score, p, flat[:2])
        assert best is not None
        return best[1], best[2]

    def holding(self, priv: dict[str, Any]) -> bool:
        """True when the object sits between partly closed fingers (a grasp someone else made; a
        thin part such as a bowl's rim leaves only a few millimetres between them)."""
        lo, hi = _extent(priv["objects"][self.obj])
        eef = np.asarray(priv["eef_pos"], dtype=np.float64)
        inside = bool(np.all(eef[:2] > lo[:2] - 0.01) and np.all(eef[:2] < hi[:2] + 0.01) and lo[2] - 0.01 < eef[2] < hi[2] + 0.02)
        return HELD_MIN_GAP < _finger_gap(priv) < HELD_WIDTH[1] and inside

    def resume(self, priv: dict[str, Any]) -> None:
        """Takes over mid-task from the state it finds, instead of always starting at `approach`:
        with the object already in the gripper, at `lift` (carrying it on; `approach` would open the
        gripper and grasp again), at `grasp` while the fingers are still closing on it, and at
        `release` when it is already lowered over the target; with the open gripper already lowered
        over the grasp point, at `descend` (`approach` would first go back up 10 cm)."""
        self._plan_grasp(priv)
        assert self.grasp is not None
        eef, o = np.asarray(priv["eef_pos"], dtype=np.float64), priv["objects"][self.obj]
        gap, speed = _finger_gap(priv), _gap_speed(priv)
        if not self.holding(priv):
            # looser than `approach`'s 12 mm, so that a takeover at every step does not flip between
            # approach and descend on that edge
            off = float(np.linalg.norm((self.grasp - eef)[:2]))
            height = float(eef[2] - self.grasp[2])
            # a descent whose fingers already reach down past the object's top may be pushed a
            # little off its grasp point (a bottle's neck against a finger): 3.5 cm still counts
            around = off < 0.035 and eef[2] < o["aabb"][1][2] - 0.01
            aligned = off < 0.02 or around
            still = float(np.linalg.norm(priv.get("eef_vel", np.ones(3)))) < STALL_SPEED
            is_open = gap >= HELD_WIDTH[1]
            if aligned and -0.03 < height < 0.08 and speed < -FINGER_SPEED and gap >= HELD_MIN_GAP:
                self._grasp_here(eef)  # closing around it already
            elif is_open and aligned and (-0.03 < height < 0.008 or (height < 0.045 and still)):
                # at the grasp point (or a little past it), or stopped on the way down (the descent
                # `step` ends when it stalls): close here
                self._grasp_here(eef)
            elif is_open and aligned and 0.008 <= height < 0.08:
                self._to("descend")
            return
        self.offset = eef - o["pos"]
        self.last_gripper = CLOSE
        # keep the wrist as it holds the object: a finger axis planned from the carried object's
        # pose turns with the wrist, so chasing it spins the wrist for the whole carry
        self.axis = None
        if speed < -FINGER_SPEED:  # still closing on it: finish the grasp where it is
            self._grasp_here(eef)
            return
        if speed > OPENING_SPEED:  # letting go of it: go on opening
            self._to("release")
            return
        place = self.place_fn(priv)
        off_target = float(np.linalg.norm(place.xy - o["pos"][:2]))
        slow = float(np.linalg.norm(priv.get("eef_vel", np.zeros(3)))) < 0.05
        if off_target < 0.015 and o["aabb"][0][2] < place.bottom_z + 0.02 and slow:
            # already lowered over the target (as `lower` leaves it, at rest): let go; not in passing
            # while carried low over a target next to the pick
            self._to("release")
            return
        # high enough to clear the target, as after a grasp; not 12 cm above an object already
        # lifted, and never down from where the policy already carried it
        self.carry_z = max(float(eef[2]), place.top_z + 0.04 + (eef[2] - o["aabb"][0][2]))
        if off_target < 0.03:
            # over the target already (looser than transport's 1 cm, so that a swinging object does
            # not flip lower and transport): go on lowering (lifting first would undo it)
            self._to("lower")
        elif self.carry_z - eef[2] < 0.045:
            self._to("transport")  # near the carry height: transport climbs the rest (no lift/transport flip)
        else:
            self._to("lift")

    def _grasp_here(self, eef: np.ndarray) -> None:
        self.grasp = np.asarray(eef, dtype=np.float64).copy()
        self.last_gripper = CLOSE
        self._to("grasp")

    def _to(self, phase: str) -> None:
        self.phase, self.t = phase, 0
        self.trail: list[np.ndarray] = []
        self.prev_q: np.ndarray | None = None

    def _stalled(self, eef: np.ndarray, window: int = 6, eps: float = 0.002) -> bool:
        """True when the end effector moved less than `eps` over the last `window` steps of this phase."""
        self.trail.append(eef.copy())
        return self.t > window and float(np.linalg.norm(self.trail[-1] - self.trail[-window])) < eps

    def _gripper_settled(self, priv: dict[str, Any]) -> bool:
        q = np.asarray(priv["gripper_qpos"], dtype=np.float64)
        settled = self.prev_q is not None and float(np.abs(q - self.prev_q).max()) < 2e-4
        self.prev_q = q
        return (self.t >= 5 and settled) or self.t >= 20

    def step(self, priv: dict[str, Any]) -> Command:
        self.t += 1
        eef = priv["eef_pos"]
        o = priv["objects"][self.obj]
        if self.grasp is None or (self.phase == "approach" and np.linalg.norm(o["pos"] - self.planned_at) > 0.004):
            self._plan_grasp(priv)  # replanned while the object still settles (a bowl sliding off a ramekin)
        assert self.grasp is not None
        g = self.grasp
        if self.phase == "approach":
            above = g + np.array([0.0, 0.0, 0.10])
            if (np.linalg.norm((above - eef)[:2]) < 0.012 and abs(above[2] - eef[2]) < 0.03) or self.t > 80:
                self._to("descend")
            return Command(above, OPEN, "approach", self.axis)
        if self.phase == "descend":
            if np.linalg.norm(g - eef) < 0.008 or self.t > 40 or self._stalled(eef):
                self._to("grasp")
            return Command(g, OPEN, "descend", self.axis, speed=0.6)
        if self.phase == "grasp":
            if self._gripper_settled(priv):
                self.offset = eef - o["pos"]
                place = self.place_fn(priv)
                obj_bottom = o["aabb"][0][2]
                self.carry_z = max(g[2] + 0.12, place.top_z + 0.04 + (eef[2] - obj_bottom))
                self._to("lift")
            self.last_gripper = CLOSE
            return Command(g, CLOSE, "grasp", self.axis)
        return self._carry(priv, eef, o)

    def _carry(self, priv: dict[str, Any], eef: np.ndarray, o: dict[str, Any]) -> Command:
        held = np.linalg.norm(eef - o["pos"] - self.offset) < 0.04
        if self.phase in ("lift", "transport", "lower") and not held and (self.phase != "lift" or self.t > 15):
            return self._retry(eef)
        place = self.place_fn(priv)
        if self.phase == "lift":
            target = np.array([eef[0], eef[1], self.carry_z])
            if self.carry_z - eef[2] < 0.03:
                self._to("transport")
            return Command(target, CLOSE, "lift", self.axis)
        obj_goal_xy = place.xy
        eef_goal_xy = obj_goal_xy + (eef - o["pos"])[:2]
        if self.phase == "transport":
            target = np.array([*eef_goal_xy, self.carry_z])
            if np.linalg.norm((target - eef)[:2]) < 0.01 or self.t > 120:
                self._to("lower")
            return Command(target, CLOSE, "transport", self.axis)
        if self.phase == "lower":
            release_z = place.bottom_z + (eef[2] - o["aabb"][0][2]) + 0.01
            target = np.array([*eef_goal_xy, release_z])
            if eef[2] - release_z < 0.01 or self.t > 40 or self._stalled(eef):
                self._to("release")
            return Command(target, CLOSE, "lower", self.axis, speed=0.6)
        if self.phase == "release":
            if self.t >= 8:
                self._to("retreat")
            self.last_gripper = OPEN
            return Command(eef.copy(), OPEN, "release", self.axis)
        target = np.array([eef[0], eef[1], self.carry_z])
        if self.carry_z - eef[2] < 0.03 or self.t > 30:
            self.done = True
        return Command(target, OPEN, "retreat", self.axis)

    def _retry(self, eef: np.ndarray) -> Command:
        self.retries -= 1
        self.grasp = None
        self._to("approach" if self.retries >= 0 else "retreat")
        self.last_gripper = OPEN
        return Command(eef + np.array([0.0, 0.0, 0.05]), OPEN, "approach")


def _place_in_region(site: str, container: str | None):
    """Place over region `site` (inside `container`'s rim if given)."""

    def fn(priv: dict[str, Any]) -> Place:
        s = priv["sites"][site]
        top = priv["objects"][container]["aabb"][1][2] if container else s["pos"][2] + s["size"][2]
        bottom = top + 0.01 if container else s["pos"][2] + 0.01
        return Place(target=container or site, xy=s["pos"][:2].copy(), bottom_z=bottom, top_z=top)

    return fn


def _place_on_object(target: str):
    def fn(priv: dict[str, Any]) -> Place:
        lo, hi = priv["objects"][target]["aabb"]
        return Place(target=target, xy=(lo[:2] + hi[:2]) / 2.0, bottom_z=hi[2] + 0.005, top_z=hi[2])

    return fn
