"""SimplerEnv's WidowX/Bridge tasks as the registered env `simpler`.

SimplerEnv needs numpy<2 and SAPIEN 2.2.2, which the main environment (torch, MuJoCo, LIBERO on
numpy 2) cannot hold, so the simulator runs in its own interpreter: `etts setup simpler` makes it
(a virtual environment with SimplerEnv and ManiSkill2_real2sim, and a CPU Vulkan renderer where
the machine has no GPU one), and `SimplerConfig.build()` starts a worker process in it that the
env talks to over a pipe (docs/simplerenv.md). This module is light: it imports neither the
worker's stack nor a subprocess until `build()`.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from etts.config import knob
from etts.envs.base import EnvConfig
from etts.envs.simpler.layout import TASKS
from etts.registry import ENVS

SETUP_COMMAND = "etts setup simpler"
MANIFEST = "manifest.json"


def default_home() -> Path:
    """The setup's folder: `$ETTS_SIMPLER_HOME`, else `$XDG_DATA_HOME/etts/simpler` (~/.local/share)."""
    if env := os.environ.get("ETTS_SIMPLER_HOME"):
        return Path(env).expanduser()
    data = os.environ.get("XDG_DATA_HOME") or str(Path.home() / ".local" / "share")
    return Path(data) / "etts" / "simpler"


def read_manifest(home: Path) -> dict[str, Any]:
    """The setup's manifest (what `etts setup simpler` made), or {} when there is none."""
    try:
        data = json.loads((home / MANIFEST).read_text())
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


@ENVS.register("simpler")
@dataclass
class SimplerConfig(EnvConfig):
    """SimplerEnv's four WidowX (Bridge) tasks, visual matching, in SimplerEnv's own interpreter.

    Attributes:
        image_size: the policy's input size: the third-person overlay image (640x480) is resized
            to image_size x image_size (area interpolation).
        python: SimplerEnv's interpreter; empty = the one `etts setup simpler` made under `home`.
        home: the setup's folder; empty = `$ETTS_SIMPLER_HOME` or ~/.local/share/etts/simpler.
        vulkan: `auto` (the machine's GPU Vulkan driver when there is one, else the setup's CPU
            renderer), `cpu` (always the setup's lavapipe and layer) or `system` (as the machine is).
        action_format: `bridge`: the policy sends the Bridge dataset's action (delta xyz, delta
            roll/pitch/yaw, gripper in [0, 1] with 1 = open: what the Bridge OpenVLA / E-CoT
            checkpoints decode to), converted as SimplerEnv's own Bridge policies do (Euler to
            axis-angle, gripper binarised at 0.5 to +1 open / -1 close); `simpler`: the policy
            sends SimplerEnv's action itself.
        success: `final` (SimplerEnv's evaluation: the success at the episode's last step, the
            episode running its full length) or `any` (success at any step ends the episode).
        max_steps: policy steps per episode; 0 = the task's own (60; 120 for the eggplant).
        max_envs: SimplerEnv envs kept alive in the worker (one per task; making one takes seconds).
        start_timeout_s: deadline for the worker to start (imports, the Vulkan check).
        reset_timeout_s: deadline for a reset (includes making the task's env the first time).
        step_timeout_s: deadline for a step.
    """

    image_size: int = knob(224, ge=16, le=1024, doc="policy image height and width (px)")
    python: str = ""
    home: str = ""
    vulkan: Literal["auto", "cpu", "system"] = "auto"
    action_format: Literal["bridge", "simpler"] = "bridge"
    success: Literal["final", "any"] = "final"
    max_steps: int = knob(0, ge=0, doc="policy steps per episode; 0 = SimplerEnv's (60, eggplant 120)")
    max_envs: int = knob(4, ge=1, le=len(TASKS), doc="SimplerEnv envs kept alive (one per task)")
    start_timeout_s: float = knob(120.0, gt=0.0, doc="deadline for the worker to start")
    reset_timeout_s: float = knob(300.0, gt=0.0, doc="deadline for a reset (first one makes the env)")
    step_timeout_s: float = knob(60.0, gt=0.0, doc="deadline for one step")

    def home_path(self) -> Path:
        return Path(self.home).expanduser() if self.home else default_home()

    def interpreter(self) -> str:
        """SimplerEnv's interpreter.

        Raises:
            RuntimeError: none is configured and the setup has made none.
        """
        if self.python:
            return str(Path(self.python).expanduser())
        home = self.home_path()
        python = read_manifest(home).get("python")
        if not python:
            raise RuntimeError(f"SimplerEnv is not set up (no {home / MANIFEST}): run `{SETUP_COMMAND}`")
        return str(python)

    def build(self, **context: Any) -> Any:
        """Starts the worker in SimplerEnv's interpreter and returns a `SimplerEnv`."""
        from etts.envs.simpler.client import SimplerEnv

        return SimplerEnv(self)
