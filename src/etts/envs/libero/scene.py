"""Privileged scene state of a LIBERO env: object poses, 3-D extents, regions, goal, segmentation.

What scripted experts and the reasoning labels read (through `Observation.privileged`); real
policies never see it.
"""

from __future__ import annotations

import re
from typing import Any

import mujoco
import numpy as np


class Scene:
    """Indexes a robosuite LIBERO env's objects, fixtures and region sites once per model.

    Args:
        env: the robosuite env (`ControlEnv.env`).
    """

    def __init__(self, env: Any) -> None:
        self.env = env
        model = env.sim.model._model
        self.model = model
        self.goal = [list(p) for p in env.parsed_problem["goal_state"]]
        self.obj_of_interest = list(env.obj_of_interest)
        self.movable = list(env.objects_dict)
        self.fixtures = list(env.fixtures_dict)
        self.names = self.movable + self.fixtures
        self.body_ids = {n: int(env.obj_body_id[n]) for n in self.names}
        subtree = _subtree_bodies(model)
        # Visual geoms (group 1) of each object's body subtree; collision geoms give similar boxes.
        self.geoms: dict[str, np.ndarray] = {}
        for n in self.names:
            bodies = subtree[self.body_ids[n]]
            ids = [g for g in range(model.ngeom) if model.geom_bodyid[g] in bodies and model.geom_group[g] == 1]
            if not ids:
                ids = [g for g in range(model.ngeom) if model.geom_bodyid[g] in bodies]
            self.geoms[n] = np.array(ids, dtype=np.int64)
        # Collision geoms (group 0) model obstacles better than visual meshes (a drawer's visual
        # mesh box would contain whatever sits in the drawer).
        self.collision: dict[str, np.ndarray] = {}
        for n in self.names:
            bodies = subtree[self.body_ids[n]]
            ids = [g for g in range(model.ngeom) if model.geom_bodyid[g] in bodies and model.geom_group[g] == 0]
            self.collision[n] = np.array(ids or self.geoms[n], dtype=np.int64)
        self.geom_box = _geom_boxes(model)
        self.geom_owner = np.full(model.ngeom, -1, np.int32)
        for i, n in enumerate(self.names):
            self.geom_owner[self.geoms[n]] = i
        self.sites = list(env.object_sites_dict)
        self._joints: list[tuple[str, str, int, str, np.ndarray]] | None = None

    def corners(self, name: str, collision: bool = False) -> np.ndarray:
        """World coordinates (8*G, 3) of the oriented box corners of `name`'s visual (or collision) geoms."""
        return self._geom_corners(self.collision[name] if collision else self.geoms[name])

    def _geom_corners(self, ids: np.ndarray) -> np.ndarray:
        data = self.env.sim.data._data
        aabb = self.geom_box[ids]  # center (3), half-size (3) in the geom frame
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=np.float64)
        local = aabb[:, None, :3] + signs[None] * aabb[:, None, 3:]
        rot = data.geom_xmat[ids].reshape(-1, 3, 3)
        world = np.einsum("gij,gkj->gki", rot, local) + data.geom_xpos[ids][:, None, :]
        return world.reshape(-1, 3)

    def state(self) -> dict[str, Any]:
        """Poses and extents of every object, region sites, the goal and the object names."""
        data = self.env.sim.data._data
        objects = {}
        for n in self.names:
            b = self.body_ids[n]
            c = self.corners(n)
            mat = np.array(data.xmat[b]).reshape(3, 3)
            local = (c - data.xpos[b]) @ mat
            objects[n] = {
                "pos": np.array(data.xpos[b]),
                "quat": np.array(data.xquat[b]),  # w, x, y, z
                "mat": mat,
                "local_aabb": np.stack([local.min(0), local.max(0)]),  # in the body frame
                "corners": c,  # 8 per geom, index = 4*sx + 2*sy + sz over signs (-, +)
                "collision_corners": self.corners(n, collision=True),
                "aabb": np.stack([c.min(0), c.max(0)]),
                "fixture": n in self.fixtures,
            }
        sites = {}
        for s in self.sites:
            sid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, s)
            if sid >= 0:
                sites[s] = {
                    "pos": np.array(data.site_xpos[sid]),
                    "mat": np.array(data.site_xmat[sid]).reshape(3, 3),
                    "size": np.array(self.model.site_size[sid]),
                }
        joints = self.articulations()
        return {
            "objects": objects,
            "object_names": list(self.names),
            "sites": sites,
            "joints": joints,
            "goal": self.goal,
            "obj_of_interest": self.obj_of_interest,
        }

    def articulations(self) -> dict[str, dict[str, Any]]:
        """Hinge/slide joints of objects and fixtures: qpos, world axis and anchor, the moving body's boxes."""
        data, model = self.env.sim.data._data, self.model
        out: dict[str, dict[str, Any]] = {}
        for n, j, jid, kind, geoms in self._articulated():
            out[j] = {
                "object": n,
                "qpos": float(data.qpos[model.jnt_qposadr[jid]]),
                "range": np.array(model.jnt_range[jid]),
                "type": kind,
                "axis": np.array(data.xaxis[jid]),
                "anchor": np.array(data.xanchor[jid]),
                "corners": self._geom_corners(geoms) if len(geoms) else np.zeros((0, 3)),
            }
        return out

    def _articulated(self) -> list[tuple[str, str, int, str, np.ndarray]]:
        """(object, joint, joint id, "hinge" | "slide", the moving body's collision geoms) of every
        hinge or slide joint, found once: the model does not change."""
        if self._joints is None:
            model = self.model
            kinds = {int(mujoco.mjtJoint.mjJNT_HINGE): "hinge", int(mujoco.mjtJoint.mjJNT_SLIDE): "slide"}
            self._joints = []
            for n in self.names:
                for j in getattr(self.env.get_object(n), "joints", None) or []:
                    jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j)
                    if jid < 0 or int(model.jnt_type[jid]) not in kinds:
                        continue
                    body = int(model.jnt_bodyid[jid])
                    geoms = np.flatnonzero((model.geom_bodyid == body) & (model.geom_group == 0)).astype(np.int64)
                    self._joints.append((n, j, jid, kinds[int(model.jnt_type[jid])], geoms))
        return self._joints

    def segmentation(self, geom_ids: np.ndarray) -> dict[str, Any]:
        """Maps a geom-id image to object indices into `names` (-1: robot, table, background)."""
        owner = np.where(geom_ids >= 0, self.geom_owner[np.clip(geom_ids, 0, None)], -1)
        return {"objects": owner.astype(np.int32), "names": list(self.names), "geoms": geom_ids}


def _geom_boxes(model: mujoco.MjModel) -> np.ndarray:
    """Per-geom (center, half-size) boxes in the geom frame, tight around mesh vertices.

    MuJoCo's `geom_aabb` of a mesh can be much looser than its vertices (the akita bowl's rim is
    5.6 cm from its axis, its `geom_aabb` says 7.8 cm), which would misplace grasps and 2-D boxes.
    """
    boxes = np.array(model.geom_aabb, dtype=np.float64)
    for g in np.flatnonzero(model.geom_type == mujoco.mjtGeom.mjGEOM_MESH):
        mid = model.geom_dataid[g]
        v = model.mesh_vert[model.mesh_vertadr[mid] : model.mesh_vertadr[mid] + model.mesh_vertnum[mid]]
        lo, hi = v.min(0), v.max(0)
        boxes[g] = np.r_[(lo + hi) / 2.0, (hi - lo) / 2.0]
    return boxes


def _subtree_bodies(model: mujoco.MjModel) -> dict[int, set[int]]:
    """Body id -> the set of body ids in its subtree (itself included)."""
    out: dict[int, set[int]] = {b: {b} for b in range(model.nbody)}
    for b in range(model.nbody - 1, 0, -1):  # children have larger ids than parents
        out[int(model.body_parentid[b])] |= out[b]
    return out


ALIASES = {
    "akita_black_bowl": "black bowl",
    "glazed_rim_porcelain_ramekin": "ramekin",
    "cookies": "cookie box",
    "flat_stove": "stove",
    "wooden_cabinet": "wooden cabinet",
    "white_cabinet": "white cabinet",
    "new_salad_dressing": "salad dressing",
}


# LIBERO-PRO's object perturbation (`libero_*_object` suites) swaps an object for a recoloured or
# resized copy under a new category name (`red_basket`), while the instruction keeps the original
# name ("... in the basket"). Text (plans, subtasks, visible objects, critiques) names the copy as
# the instruction does. Only categories that no LIBERO suite has are listed here; a swap for another
# existing object (LIBERO-10's `red_coffee_mug`) is a different object and keeps its own name.
PRO_VARIANTS = {
    "bigger_akita_black_bowl": "akita_black_bowl",
    "bigger_alphabet_soup": "alphabet_soup",
    "blue_ketchup": "ketchup",
    "brown_rack": "wine_rack",
    "green_bbq_sauce": "bbq_sauce",
    "green_butter": "butter",
    "green_chocolate_pudding": "chocolate_pudding",
    "red_basket": "basket",
    "red_cream_cheese": "cream_cheese",
    "red_salad_dressing": "salad_dressing",
    "white_bottle": "wine_bottle",
    "yellow_cabinet": "wooden_cabinet",
    "yellow_milk": "milk",
    "yellow_moka_pot": "moka_pot",
    "yellow_plate": "plate",
    "yellow_stove": "flat_stove",
    "yellow_tomato_sauce": "tomato_sauce",
}


def display_name(name: str) -> str:
    """`akita_black_bowl_1` -> `black bowl`; `flat_stove_1_cook_region` -> `cook region of the stove`;
    `red_basket_1` (LIBERO-PRO's recoloured basket) -> `basket`."""
    m = re.match(r"^(.*?)_(\d+)(?:_(.+))?$", name)
    if not m:
        name = PRO_VARIANTS.get(name, name)
        return ALIASES.get(name, name.replace("_", " "))
    category = PRO_VARIANTS.get(m.group(1), m.group(1))
    base = ALIASES.get(category, category.replace("_", " "))
    region = m.group(3)
    if not region or region == "contain_region":
        return base
    return f"{region.replace('_', ' ')} of the {base}"
