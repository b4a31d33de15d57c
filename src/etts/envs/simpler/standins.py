"""Stand-ins for SimplerEnv assets that an install lacks, applied inside the worker process only.

Runs in SimplerEnv's own interpreter (imported by the worker by path; no `etts` there). Each
stand-in replaces one file, and only when that file is missing: with the repositories' full assets
nothing here changes anything. Every use is logged to stderr and recorded (`used()`), and the env
puts the record in each task's `TaskSpec.info`, so every number measured with a stand-in says so.

- The Bridge table scenes (`hab2_bench_assets/stages/bridge_table_1_v1.glb`, `..._v2.glb`): a box
  whose top is at the height the envs place objects on (`scene_table_height`, 0.87 m). In the
  visual-matching mode the third-person camera shows the real photo where the table is, so only
  its collision matters; the box stops short of the robot's base so the two never overlap.
- An object's visual mesh (`textured.obj|dae|glb`; the eggplant lacks it): its own collision
  mesh, which carries UVs, with the object's texture image as the material.
- The visual-matching overlay photo (`real_inpainting/*.png`): none, i.e. the simulator's own
  render of the scene. This changes what a policy sees; the record says so.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Any

#: the height (m) of the table top that the Bridge envs place objects on (their scene_table_height)
TABLE_HEIGHT = 0.87
#: the stand-in table's extent in the world frame (m): the objects' workspace in front of the robot
TABLE_X = (-0.80, 0.04)
TABLE_Y = (-0.60, 0.60)
#: texture image per object whose visual mesh may be missing (the rest fall back to the first png)
TEXTURES = {"eggplant": "eggplanttexture.png"}
VISUAL_FILES = ("textured.obj", "textured.dae", "textured.glb")

_USED: dict[str, dict[str, str]] = {}


def used() -> list[dict[str, str]]:
    """Every stand-in applied in this process so far (asset, path, stand_in)."""
    return [dict(v) for _, v in sorted(_USED.items())]


def _record(asset: str, path: Path | str, stand_in: str) -> None:
    if asset not in _USED:
        print(f"[etts simpler] {path} is missing; standing in: {stand_in}", file=sys.stderr, flush=True)
    _USED[asset] = {"asset": asset, "path": str(path), "stand_in": stand_in}


def table_standin_text() -> str:
    return f"box table, top at {TABLE_HEIGHT} m (collision only matters under the overlay photo)"


def visual_standin_text(texture: str) -> str:
    return f"collision mesh textured with {texture}"


OVERLAY_STANDIN = "no overlay: the simulator's own render (not visual matching)"


def textured_obj(model_dir: Path, cache: Path) -> tuple[Path, str]:
    """Writes (once) an OBJ + MTL that dress `model_dir`'s collision mesh in its texture.

    Returns:
        (the OBJ's path, the texture's file name).
    """
    texture = TEXTURES.get(model_dir.name)
    if texture is None or not (model_dir / texture).exists():
        pngs = sorted(model_dir.glob("*.png"))
        if not pngs:
            raise FileNotFoundError(f"{model_dir}: no visual mesh and no texture image to dress its collision mesh")
        texture = pngs[0].name
    out = cache / model_dir.name
    obj = out / "standin.obj"
    if not obj.exists():
        out.mkdir(parents=True, exist_ok=True)
        (out / "standin.mtl").write_text(
            "newmtl standin\nKa 1 1 1\nKd 1 1 1\nKs 0 0 0\n"
            f"map_Kd {(model_dir / texture).resolve()}\n"
        )
        lines = (model_dir / "collision.obj").read_text().splitlines()
        body, placed = ["mtllib standin.mtl"], False
        for line in lines:
            if line.startswith(("mtllib", "usemtl")):
                continue
            if line.startswith("f ") and not placed:
                body.append("usemtl standin")
                placed = True
            body.append(line)
        tmp = obj.with_suffix(".part")
        tmp.write_text("\n".join(body) + "\n")
        tmp.replace(obj)
    return obj, texture


def install(cache: Path) -> None:
    """Patches ManiSkill2_real2sim's scene, actor and overlay loading to stand in for missing files."""
    from mani_skill2_real2sim.envs.custom_scenes import base_env

    cls = base_env.CustomSceneEnv
    if getattr(cls, "_etts_standins", False):
        return
    cls._etts_standins = True
    _patch_overlay(cls)
    _patch_table(cls)
    _patch_visuals(base_env.CustomOtherObjectsInSceneEnv, cache)


def _patch_overlay(cls: Any) -> None:
    init = cls.__init__

    def __init__(self: Any, *args: Any, rgb_overlay_path: str | None = None, **kwargs: Any) -> None:
        if rgb_overlay_path is not None and not os.path.exists(rgb_overlay_path):
            _record("overlay:" + Path(rgb_overlay_path).name, rgb_overlay_path, OVERLAY_STANDIN)
            rgb_overlay_path = None
        init(self, *args, rgb_overlay_path=rgb_overlay_path, **kwargs)

    cls.__init__ = __init__


def _scene_path(env: Any) -> Path | None:
    """The stage file ManiSkill2_real2sim's `_load_arena_helper` would load for `env` (None: a dummy)."""
    if env.scene_name is None:
        if "widowx" not in env.robot_uid:
            return None  # the Google Robot's default stage: not stood in
        return Path(env.scene_root) / "stages/bridge_table_1_v1.glb"
    if "dummy" in env.scene_name:
        return None
    return Path(env.scene_root) / "stages" / f"{env.scene_name}.glb"


def _patch_table(cls: Any) -> None:
    load = cls._load_arena_helper

    def _load_arena_helper(self: Any, add_collision: bool = True) -> None:
        path = _scene_path(self)
        if path is None or path.exists() or not path.name.startswith("bridge_table"):
            return load(self, add_collision)
        _record("scene:" + path.stem, path, table_standin_text())
        height = float(getattr(self, "scene_table_height", TABLE_HEIGHT))
        half = [(TABLE_X[1] - TABLE_X[0]) / 2, (TABLE_Y[1] - TABLE_Y[0]) / 2, height / 2]
        centre = [(TABLE_X[1] + TABLE_X[0]) / 2, (TABLE_Y[1] + TABLE_Y[0]) / 2, height / 2]
        import sapien.core as sapien

        builder = self._scene.create_actor_builder()
        pose = sapien.Pose(centre)
        if add_collision:
            builder.add_box_collision(pose=pose, half_size=half)
        builder.add_box_visual(pose=pose, half_size=half, color=[0.55, 0.45, 0.35])
        self.arena = builder.build_static(name="arena")

    cls._load_arena_helper = _load_arena_helper


def _patch_visuals(cls: Any, cache: Path) -> None:
    from mani_skill2_real2sim.envs.custom_scenes import base_env

    build = cls._build_actor_helper  # a staticmethod: a plain function here

    def _build_actor_helper(model_id: str, scene: Any, scale: float = 1.0, physical_material: Any = None,
                            density: float = 1000.0, root_dir: Any = None) -> Any:
        root = Path(root_dir) if root_dir is not None else Path(base_env.ASSET_DIR) / "custom"
        model_dir = root / "models" / model_id
        if any((model_dir / f).exists() for f in VISUAL_FILES):
            return build(model_id, scene, scale=scale, physical_material=physical_material, density=density,
                         root_dir=root)
        obj, texture = textured_obj(model_dir, cache)
        _record("visual:" + model_id, model_dir / "textured.dae", visual_standin_text(texture))
        builder = scene.create_actor_builder()
        builder.add_multiple_collisions_from_file(
            filename=str(model_dir / "collision.obj"), scale=[scale] * 3, material=physical_material, density=density,
        )
        builder.add_visual_from_file(filename=str(obj), scale=[scale] * 3)
        return builder.build()

    cls._build_actor_helper = staticmethod(_build_actor_helper)


def missing(asset_dir: Path, scene: str, overlay: str, models: list[str]) -> list[dict[str, str]]:
    """What a task would stand in, from the files alone (without building the scene)."""
    out = []
    stage = asset_dir / "hab2_bench_assets" / "stages" / f"{scene}.glb"
    if not stage.exists():
        out.append({"asset": "scene:" + scene, "path": str(stage), "stand_in": table_standin_text()})
    photo = asset_dir / overlay
    if not photo.exists():
        out.append({"asset": "overlay:" + photo.name, "path": str(photo), "stand_in": OVERLAY_STANDIN})
    for model in models:
        model_dir = asset_dir / "custom" / "models" / model
        if not any((model_dir / f).exists() for f in VISUAL_FILES):
            texture = TEXTURES.get(model, "its texture")
            out.append({"asset": "visual:" + model, "path": str(model_dir / "textured.dae"),
                        "stand_in": visual_standin_text(texture)})
    return sorted(out, key=lambda d: d["asset"])
