"""The SimplerEnv worker: runs in SimplerEnv's own interpreter and serves one `SimplerEnv`.

Started by `etts.envs.simpler.client` as `<python> worker.py`; speaks `wire.py` messages on stdin
(requests) and on the stdout it was started with (replies). Its own prints, and SimplerEnv's, go
to stderr, so nothing but replies reaches the parent's pipe.

The first reply says whether the stack imports and Vulkan starts (`kind`: `missing`, `vulkan`);
then each request `{"cmd": ..., "args": {...}}` gets `{"ok": True, "value": ...}` or
`{"ok": False, "kind": "error", "message": ..., "traceback": ...}`.

This file imports only the standard library until the stack is known to be there (numpy is part
of it), and never imports `etts`: SimplerEnv needs numpy<2 and SAPIEN 2.2.2, which the main
environment does not have.
"""

from __future__ import annotations

import importlib.util
import os
import sys
import traceback
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
# Run by path, this folder is sys.path[0]; drop it so its modules never shadow SimplerEnv's imports.
if sys.path and Path(sys.path[0] or ".").resolve() == HERE:
    sys.path.pop(0)

#: SimplerEnv task -> the objects whose visual meshes may need a stand-in
TASK_MODELS = {
    "widowx_carrot_on_plate": ["bridge_carrot_generated_modified", "bridge_plate_objaverse_larger"],
    "widowx_spoon_on_towel": ["bridge_spoon_generated_modified", "table_cloth_generated_shorter"],
    "widowx_stack_cube": ["baked_green_cube_3cm", "baked_yellow_cube_3cm"],
    "widowx_put_eggplant_in_basket": ["eggplant", "sink"],
}
CAMERA = "3rd_view_camera"


def _load(name: str) -> Any:
    spec = importlib.util.spec_from_file_location(f"_etts_simpler_{name}", HERE / f"{name}.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


def _first_line(e: BaseException) -> str:
    text = " ".join(str(e).split())
    return f"{type(e).__name__}: {text}" if text else type(e).__name__


class Server:
    """The worker's state: SimplerEnv envs by task (at most `max_envs` alive) and the current one."""

    def __init__(self, standins: Any, cache: Path, max_envs: int) -> None:
        import numpy as np
        import simpler_env
        from mani_skill2_real2sim import ASSET_DIR

        self.np, self.simpler_env, self.asset_dir = np, simpler_env, Path(ASSET_DIR)
        self.standins, self.cache, self.max_envs = standins, cache, max_envs
        self.envs: dict[str, Any] = {}
        self.env: Any = None
        self.task = ""
        self.size = 0
        self.standins.install(cache)

    # ------------------------------------------------------------------ requests

    def tasks(self, names: list[str]) -> list[dict[str, Any]]:
        """Each task's instruction, step limit, layout count and the stand-ins it would need."""
        import gymnasium as gym

        out = []
        for name in names:
            env_id, _ = self.simpler_env.ENVIRONMENT_MAP[name]
            spec = gym.spec(env_id)
            cls = _env_class(env_id)
            probe = cls.__new__(cls)  # the instruction is a constant of the class; no scene is built
            config = cls._setup_prepackaged_env_init_config(probe)
            overlay = Path(config["rgb_overlay_path"])
            rel = overlay.relative_to(self.asset_dir) if overlay.is_relative_to(self.asset_dir) else overlay
            out.append({
                "name": name,
                "env_id": env_id,
                "instruction": str(probe.get_language_instruction()),
                "max_steps": int(spec.max_episode_steps or 0),
                "scene": config["scene_name"],
                "robot": config["robot"],
                "overlay": str(rel),
                "stand_ins": self.standins.missing(self.asset_dir, config["scene_name"], str(rel), TASK_MODELS[name]),
            })
        return out

    def reset(self, task: str, episode: int, seed: int, size: int) -> dict[str, Any]:
        self._select(task)
        self.size = size
        obs, info = self.env.reset(seed=seed, options={"obj_init_options": {"episode_id": int(episode)}})
        return {"obs": self._observe(obs), "info": _plain(info), "stand_ins": self.standins.used()}

    def step(self, action: list[float]) -> dict[str, Any]:
        if self.env is None:
            raise RuntimeError("step() before reset()")
        obs, reward, terminated, truncated, info = self.env.step(self.np.asarray(action, dtype=self.np.float64))
        return {
            "obs": self._observe(obs), "reward": float(reward), "terminated": bool(terminated),
            "truncated": bool(truncated), "info": _plain(info),
        }

    def close(self) -> None:
        for env in self.envs.values():
            env.close()
        self.envs.clear()
        self.env = None

    # ------------------------------------------------------------------ internals

    def _select(self, task: str) -> None:
        if task not in self.envs:
            while len(self.envs) >= self.max_envs:
                _, old = self.envs.popitem()  # the most recently made; the layouts cycle tasks in order
                old.close()
            env = self.simpler_env.make(task)
            cameras = env.unwrapped._cameras
            for uid in [u for u in cameras if u != CAMERA]:
                del cameras[uid]  # rendered every step and never read: the policy sees the third-person view only
            self.envs[task] = env
        self.env, self.task = self.envs[task], task

    def _observe(self, obs: dict[str, Any]) -> dict[str, Any]:
        import cv2

        np = self.np
        image = obs["image"][CAMERA]["rgb"]
        if self.size and image.shape[:2] != (self.size, self.size):
            image = cv2.resize(image, (self.size, self.size), interpolation=cv2.INTER_AREA)
        base = self.env.unwrapped
        tcp = np.asarray(obs["extra"]["tcp_pose"], dtype=np.float32)
        qpos = np.asarray(obs["agent"]["qpos"], dtype=np.float32)
        privileged = {
            "tcp_pose": tcp,
            "source_obj_pose": _pose(base.episode_source_obj.pose),
            "target_obj_pose": _pose(base.episode_target_obj.pose),
            "source_obj": base.episode_source_obj.name,
            "target_obj": base.episode_target_obj.name,
        }
        return {"image": np.ascontiguousarray(image, dtype=np.uint8), "tcp_pose": tcp, "qpos": qpos,
                "instruction": str(base.get_language_instruction()), "privileged": privileged}


def _env_class(env_id: str) -> Any:
    from mani_skill2_real2sim.utils.registration import REGISTERED_ENVS

    return REGISTERED_ENVS[env_id].cls


def _pose(pose: Any) -> list[float]:
    return [float(v) for v in (*pose.p, *pose.q)]


def _plain(info: dict[str, Any]) -> dict[str, Any]:
    """The JSON-able part of a SimplerEnv info dict (numbers, strings, flags; nested dicts too)."""
    out: dict[str, Any] = {}
    for k, v in info.items():
        if isinstance(v, dict):
            out[k] = _plain(v)
        elif hasattr(v, "item") and getattr(v, "size", 1) == 1:
            out[k] = v.item()
        elif isinstance(v, bool | int | float | str) or v is None:
            out[k] = v
    return out


def _hello() -> tuple[dict[str, Any], bool]:
    """Imports the stack and starts SAPIEN's Vulkan renderer once, as the envs will."""
    try:
        import numpy
        import sapien
        import sapien.core
        import simpler_env  # noqa: F401
    except ImportError as e:
        return {"ok": False, "kind": "missing", "message": _first_line(e), "python": sys.executable}, False
    try:
        engine = sapien.core.Engine()
        renderer = sapien.core.SapienRenderer(offscreen_only=True)
        engine.set_renderer(renderer)
        del renderer, engine
    except Exception as e:  # SAPIEN raises RuntimeError with Vulkan's message
        return {"ok": False, "kind": "vulkan", "message": _first_line(e), "python": sys.executable}, False
    versions = {"numpy": numpy.__version__, "sapien": getattr(sapien, "__version__", "?"),
                "python": sys.version.split()[0]}
    try:
        from importlib.metadata import version

        versions["simpler_env"] = version("simpler_env")
        versions["mani_skill2_real2sim"] = version("mani_skill2_real2sim")
    except Exception:
        pass
    return {"ok": True, "versions": versions, "python": sys.executable}, True


def main() -> int:
    requests = sys.stdin.fileno()
    replies = os.dup(sys.stdout.fileno())
    os.dup2(sys.stderr.fileno(), sys.stdout.fileno())  # stray prints (SimplerEnv's too) go to stderr
    sys.stdout = sys.stderr
    wire = _load("wire")
    hello, ok = _hello()
    if ok:
        try:
            cache = Path(os.environ.get("ETTS_SIMPLER_CACHE") or HERE / ".cache")
            server = Server(_load("standins"), cache, int(os.environ.get("ETTS_SIMPLER_MAX_ENVS", "4")))
        except Exception as e:
            hello, ok = {"ok": False, "kind": "error", "message": _first_line(e),
                         "traceback": traceback.format_exc()}, False
    wire.send(replies, hello)
    if not ok:
        return 1
    while True:
        try:
            msg = wire.recv(requests)
        except EOFError:
            break
        cmd, args = msg.get("cmd"), msg.get("args", {})
        try:
            if cmd not in ("tasks", "reset", "step", "close"):
                raise ValueError(f"unknown request {cmd!r}")
            value = getattr(server, cmd)(**args)
            wire.send(replies, {"ok": True, "value": value})
        except Exception as e:
            wire.send(replies, {"ok": False, "kind": "error", "message": _first_line(e),
                                "traceback": traceback.format_exc()})
        if cmd == "close":
            break
    server.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
