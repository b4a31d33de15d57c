"""`SimplerEnv`: SimplerEnv's WidowX tasks behind `etts.protocols.Env`, run in a worker process.

The worker (`worker.py`) runs in SimplerEnv's own interpreter; every request has a deadline, and a
worker that dies or stops answering is an error naming what it was doing and the last line it
wrote to stderr. A dead worker is started again at the next reset.

Observation: `images["3rd_view_camera"]` is SimplerEnv's visual-matching image (the real photo
overlaid where the scene's background is) resized to `image_size`; `state` is 9 floats: the
end-effector (TCP) position (3, metres, world frame), its orientation as a quaternion (w, x, y, z)
(4) and the two finger joint positions (2). `privileged` holds the TCP and both objects' poses.
SimplerEnv's WidowX action is 7-D: end-effector delta xyz (metres), delta rotation (axis-angle,
radians), gripper (+1 open, -1 close). With `action_format: bridge` (the default) the env takes the
Bridge dataset's action instead (delta roll/pitch/yaw, gripper in [0, 1], 1 = open) and converts
it as SimplerEnv's Bridge policies do (`bridge_to_simpler`).
"""

from __future__ import annotations

import contextlib
import logging
import os
import subprocess
import tempfile
from pathlib import Path
from typing import IO, Any

import numpy as np

from etts.envs.simpler import SETUP_COMMAND, SimplerConfig, read_manifest, wire
from etts.envs.simpler import vulkan as vk
from etts.envs.simpler.layout import TASKS
from etts.types import Observation, StepResult, TaskSpec

log = logging.getLogger(__name__)

WORKER = Path(__file__).with_name("worker.py")
CAMERA = "3rd_view_camera"
#: how much of the worker's stderr an error quotes
TAIL_BYTES = 4000


def euler_to_axis_angle(rpy: np.ndarray) -> np.ndarray:
    """Static-frame x-y-z Euler angles (roll, pitch, yaw) -> rotation vector (axis x angle).

    Computed as `transforms3d.euler.euler2axangle` (axes 'sxyz'), which SimplerEnv's Bridge
    policies use: through the quaternion, so the angle lies in [0, 2 pi) as theirs does.
    """
    r, p, y = (float(v) / 2.0 for v in rpy)
    ci, si, cj, sj, ck, sk = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    cc, cs, sc, ss = ci * ck, ci * sk, si * ck, si * sk
    q = np.array([cj * cc + sj * ss, cj * sc - sj * cs, cj * ss + sj * cc, cj * cs - sj * sc])
    q /= np.linalg.norm(q)
    vec = q[1:]
    norm = float(np.linalg.norm(vec))
    if norm < 3 * np.finfo(np.float64).eps:
        return np.zeros(3)
    return vec / norm * 2.0 * np.arccos(np.clip(q[0], -1.0, 1.0))


def bridge_to_simpler(action: np.ndarray) -> np.ndarray:
    """A Bridge dataset action -> SimplerEnv's WidowX action, as SimplerEnv's Bridge policies convert.

    (dx, dy, dz, droll, dpitch, dyaw, gripper in [0, 1], 1 = open) ->
    (dx, dy, dz, axis-angle (3), +1 open if gripper > 0.5 else -1 close).
    """
    a = np.asarray(action, dtype=np.float64).reshape(7)
    return np.concatenate([a[:3], euler_to_axis_angle(a[3:6]), [1.0 if a[6] > 0.5 else -1.0]])


class SimplerUnavailable(RuntimeError):
    """SimplerEnv cannot start here (not set up, or Vulkan cannot start); `str()` is one line."""


class SimplerWorkerError(RuntimeError):
    """The worker died, stopped answering, or a request failed inside it."""


def _tail(f: IO[bytes]) -> str:
    try:
        f.flush()
        size = f.seek(0, os.SEEK_END)
        f.seek(max(0, size - TAIL_BYTES))
        return f.read().decode("utf-8", "replace")
    except (OSError, ValueError):
        return ""


def _last_line(text: str) -> str:
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    return lines[-1] if lines else ""


class Worker:
    """One worker process: start, request/reply with deadlines, stop.

    Args:
        python: SimplerEnv's interpreter.
        env: the worker's environment variables.
        start_timeout_s: deadline for the first reply (the stack's imports and the Vulkan check).
    """

    def __init__(self, python: str, env: dict[str, str], start_timeout_s: float) -> None:
        if not Path(python).exists():
            raise SimplerUnavailable(f"SimplerEnv's interpreter {python} does not exist: run `{SETUP_COMMAND}`")
        self._stderr = tempfile.TemporaryFile()  # noqa: SIM115 - lives as long as the worker
        self.proc = subprocess.Popen(
            [python, str(WORKER)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self._stderr, env=env,
        )
        assert self.proc.stdin is not None and self.proc.stdout is not None
        self._in, self._out = self.proc.stdin.fileno(), self.proc.stdout.fileno()
        try:
            self.hello = self._recv("start", start_timeout_s)
        except SimplerWorkerError as e:
            self.stop()
            raise SimplerUnavailable(f"SimplerEnv's worker did not start ({e}): run `{SETUP_COMMAND}`") from None
        if not self.hello.get("ok"):
            self.stop()
            raise SimplerUnavailable(_start_message(self.hello))

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stderr_tail(self) -> str:
        return _tail(self._stderr)

    def request(self, cmd: str, timeout: float, **args: Any) -> Any:
        """Sends `cmd` and returns its value.

        Raises:
            SimplerWorkerError: the worker died, missed the deadline (it is stopped), or `cmd` failed.
        """
        try:
            wire.send(self._in, {"cmd": cmd, "args": args})
        except OSError as e:
            raise SimplerWorkerError(self._died(cmd, e)) from None
        reply = self._recv(cmd, timeout)
        if not reply.get("ok"):
            raise SimplerWorkerError(f"SimplerEnv {cmd} failed: {reply.get('message')}\n{reply.get('traceback', '')}")
        return reply.get("value")

    def _recv(self, cmd: str, timeout: float) -> Any:
        try:
            return wire.recv(self._out, timeout)
        except wire.WireTimeout:
            last = _last_line(self.stderr_tail()) or "none"
            self.stop(grace_s=1.0)  # it missed a deadline: do not wait long for it to exit
            raise SimplerWorkerError(f"SimplerEnv's worker gave no reply to {cmd} within {timeout:g} s; "
                                     f"stopped it (last stderr: {last})") from None
        except (wire.WireClosed, OSError, ValueError) as e:
            raise SimplerWorkerError(self._died(cmd, e)) from None

    def _died(self, cmd: str, e: BaseException) -> str:
        try:
            code = self.proc.wait(timeout=5)
        except subprocess.TimeoutExpired:  # the pipe broke but the process lives on: stop it
            code = None
        last = _last_line(self.stderr_tail()) or "none"
        if code is None:
            self.stop(grace_s=1.0)
            code = self.proc.returncode
        return f"SimplerEnv's worker exited (code {code}) during {cmd} ({type(e).__name__}); last stderr: {last}"

    def stop(self, grace_s: float = 5.0) -> None:
        """Closes the worker's stdin (it exits on end of input), then kills it after `grace_s`."""
        if self.proc.stdin is not None and not self.proc.stdin.closed:
            with contextlib.suppress(OSError):
                self.proc.stdin.close()
        try:
            self.proc.wait(timeout=grace_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        if self.proc.stdout is not None:
            self.proc.stdout.close()
        self._stderr.close()


def _start_message(hello: dict[str, Any]) -> str:
    """One line saying why the worker cannot serve and what fixes it."""
    kind, msg, python = hello.get("kind"), hello.get("message", ""), hello.get("python", "")
    if kind == "missing":
        return f"SimplerEnv is not installed in {python} ({msg}): run `{SETUP_COMMAND}`"
    if kind == "vulkan":
        return (f"SimplerEnv cannot start Vulkan ({msg}): on a CPU-only machine run `{SETUP_COMMAND}` "
                "(Mesa 25 lavapipe and the layer SAPIEN 2.2.2 needs), on a GPU machine install the GPU's "
                "Vulkan driver (docs/simplerenv.md)")
    return f"SimplerEnv's worker failed to start ({msg}): run `{SETUP_COMMAND}`"


class SimplerEnv:
    """SimplerEnv behind the `Env` protocol. See the module docstring for spaces and conventions.

    Raises (at construction):
        SimplerUnavailable: no setup, a missing stack, or Vulkan cannot start (one-line message).
    """

    def __init__(self, config: SimplerConfig) -> None:
        self.config = config
        self.python = config.interpreter()
        home = config.home_path()
        manifest = read_manifest(home)
        try:
            self._env_vars, self.renderer = vk.worker_env(config.vulkan, manifest)
        except RuntimeError as e:
            raise SimplerUnavailable(f"SimplerEnv cannot render: {e}") from None
        if manifest.get("asset_dir") and "MS2_REAL2SIM_ASSET_DIR" not in self._env_vars:
            self._env_vars["MS2_REAL2SIM_ASSET_DIR"] = str(manifest["asset_dir"])
        self._env_vars["ETTS_SIMPLER_CACHE"] = str(home / "cache")
        self._env_vars["ETTS_SIMPLER_MAX_ENVS"] = str(config.max_envs)
        self._env_vars.setdefault("MS2_RENDERER_LOG_LEVEL", "error")
        self._worker: Worker | None = None
        self._start()
        self._specs: list[TaskSpec] | None = None
        self._task: str | None = None
        self._step = 0
        self._max_steps = 0
        self._done = True
        self._grasped = False

    def _start(self) -> Worker:
        if self._worker is None or not self._worker.alive():
            if self._worker is not None:
                log.warning("SimplerEnv's worker had exited (%s); starting a new one",
                            _last_line(self._worker.stderr_tail()) or "no stderr")
                self._worker.stop()
            self._worker = Worker(self.python, self._env_vars, self.config.start_timeout_s)
        return self._worker

    @property
    def versions(self) -> dict[str, str]:
        """The worker's numpy, SAPIEN, SimplerEnv and ManiSkill2_real2sim versions."""
        return dict(self._start().hello.get("versions", {}))

    # ------------------------------------------------------------------ Env protocol

    def tasks(self) -> list[TaskSpec]:
        if self._specs is None:
            rows = self._start().request("tasks", self.config.start_timeout_s, names=list(TASKS))
            self._specs = [self._spec(row) for row in rows]
        return list(self._specs)

    def _spec(self, row: dict[str, Any]) -> TaskSpec:
        info: dict[str, Any] = {
            "simpler_env": row["env_id"], "scene": row["scene"], "robot": row["robot"], "overlay": row["overlay"],
            "renderer": self.renderer, "success": self.config.success, "image_size": self.config.image_size,
            "stand_ins": row["stand_ins"],
        }
        for s in row["stand_ins"]:
            log.warning("SimplerEnv %s: %s is missing; standing in: %s", row["name"], s["path"], s["stand_in"])
        return TaskSpec(
            name=row["name"], instruction=row["instruction"], max_steps=self.config.max_steps or row["max_steps"],
            num_episodes=TASKS[row["name"]].episodes, info=info,
        )

    def reset(self, task: str, episode: int, seed: int) -> Observation:
        """Resets `task` to SimplerEnv's object configuration `episode` (its `episode_id`)."""
        spec = next((s for s in self.tasks() if s.name == task), None)
        if spec is None:
            raise ValueError(f"unknown SimplerEnv task {task!r}; valid tasks: {', '.join(TASKS)}")
        if not 0 <= episode < (spec.num_episodes or 0):
            raise ValueError(f"episode {episode} out of range for {task}: {spec.num_episodes} object configurations")
        out = self._start().request("reset", self.config.reset_timeout_s, task=task, episode=int(episode),
                                    seed=int(seed) % (2**32), size=self.config.image_size)
        self._task, self._step, self._done, self._grasped = task, 0, False, False
        self._max_steps = spec.max_steps
        return self._observation(out["obs"], 0)

    def step(self, action: np.ndarray) -> StepResult:
        """Applies one 7-D action (`action_format`); done at the step limit (or on success with `success: any`)."""
        if self._task is None or self._worker is None:
            raise RuntimeError("step() before reset()")
        if self._done:
            raise RuntimeError("step() after the episode ended; reset() first")
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape != (7,):
            raise ValueError(f"SimplerEnv WidowX actions are 7-D (xyz, rotation, gripper), got shape {a.shape}")
        if not np.isfinite(a).all():
            raise ValueError(f"non-finite action {a.tolist()}")
        if self.config.action_format == "bridge":
            a = bridge_to_simpler(a)
        out = self._worker.request("step", self.config.step_timeout_s, action=a.tolist())
        self._step += 1
        info = out["info"]
        now = bool(info.get("success", out["terminated"]))
        self._grasped = self._grasped or bool(info.get("is_src_obj_grasped", False))
        stats = info.get("episode_stats", {})
        last = self._step >= self._max_steps or (self.config.success == "any" and now)
        self._done = last
        success = now if (self.config.success == "any" or last) else False
        return StepResult(
            observation=self._observation(out["obs"], self._step),
            reward=float(out["reward"]),
            done=last,
            success=success,
            info={
                "task": self._task, "step": self._step, "max_steps": self._max_steps, "success_now": now,
                # SimplerEnv's partial success: the source object was grasped at some step
                "grasped": self._grasped,
                "consecutive_grasp": bool(stats.get("consecutive_grasp", False)),
                "episode_stats": stats,
                "env_action": a.tolist(),
                # stored with the episode (its last step's): SimplerEnv's per-episode outcome flags
                "episode_info": {"partial_success": self._grasped, "simpler_episode_stats": stats},
            },
        )

    def close(self) -> None:
        if self._worker is not None:
            if self._worker.alive():
                with contextlib.suppress(SimplerWorkerError):
                    self._worker.request("close", 30.0)
            self._worker.stop()
            self._worker = None
        self._task = None

    def __del__(self) -> None:  # a dropped env must not leave its worker running
        try:
            if self._worker is not None:
                self._worker.stop(grace_s=1.0)
        except Exception:
            pass

    # ------------------------------------------------------------------ internals

    def _observation(self, obs: dict[str, Any], step: int) -> Observation:
        tcp = np.asarray(obs["tcp_pose"], dtype=np.float32)
        fingers = np.asarray(obs["qpos"], dtype=np.float32)[-2:]
        return Observation(
            images={CAMERA: obs["image"]},
            state=np.concatenate([tcp, fingers]).astype(np.float32),
            instruction=obs["instruction"],
            step=step,
            privileged={**obs["privileged"], "task": self._task},
        )
