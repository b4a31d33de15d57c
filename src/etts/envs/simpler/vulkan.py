"""Which Vulkan the SimplerEnv worker renders with, and the variables that select it.

SAPIEN renders through Vulkan. A machine with a GPU Vulkan driver needs nothing from here. On a
machine without one, `etts setup simpler` provides a CPU renderer: Mesa 25's lavapipe (from
Debian's bookworm-backports, unpacked into the setup's folder so that the system's Mesa, which
LIBERO's EGL rendering uses, stays as it is) and a small Vulkan layer built from
`vk_strip_ext.c`, because SAPIEN 2.2.2 always asks for `VK_KHR_external_semaphore_fd`, which
lavapipe does not have. These variables go to the worker process only.
"""

from __future__ import annotations

import glob
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal

VulkanMode = Literal["auto", "cpu", "system"]

#: where the Vulkan loader looks for drivers (ICD manifests)
ICD_DIRS = ("/usr/share/vulkan/icd.d", "/usr/local/share/vulkan/icd.d", "/etc/vulkan/icd.d")
#: the layer's name in its manifest (`setup.build_layer` writes it)
LAYER_NAME = "VK_LAYER_ETTS_strip_ext"
SETUP_HINT = "run `etts setup simpler` (docs/simplerenv.md)"


def gpu_vulkan_present(icd_dirs: tuple[str, ...] = ICD_DIRS, dev: str = "/dev") -> bool:
    """True when a GPU Vulkan driver is installed and a GPU device node exists.

    A driver manifest other than lavapipe's (`lvp_icd*`) counts as a GPU driver; the device node
    (`/dev/nvidia0`, `/dev/dri/renderD*`) tells an installed driver from a usable one.
    """
    drivers = [p for d in icd_dirs for p in glob.glob(os.path.join(d, "*.json"))
               if not os.path.basename(p).startswith("lvp_icd")]
    devices = glob.glob(os.path.join(dev, "nvidia[0-9]*")) + glob.glob(os.path.join(dev, "dri", "renderD*"))
    return bool(drivers) and bool(devices)


def worker_env(mode: VulkanMode, manifest: Mapping[str, Any], base: Mapping[str, str] | None = None,
               gpu: bool | None = None) -> tuple[dict[str, str], str]:
    """The worker's environment variables and a one-word name of the renderer chosen.

    Args:
        mode: `system` (the machine's Vulkan as it is), `cpu` (the setup's lavapipe and layer), or
            `auto`: `system` when `VK_ICD_FILENAMES` is set or a GPU driver is present, else `cpu`.
        manifest: the setup's manifest (`cpu_vulkan`: `icd`, `lib_dir`, `layer_dir`).
        base: the environment to extend (default: this process's).
        gpu: whether a GPU Vulkan driver is present (default: `gpu_vulkan_present()`).

    Raises:
        RuntimeError: `cpu` rendering is needed and the setup has none.
    """
    env = dict(os.environ if base is None else base)
    if mode == "system" or (mode == "auto" and (env.get("VK_ICD_FILENAMES") or
                                                (gpu_vulkan_present() if gpu is None else gpu))):
        return env, "system"
    cpu = manifest.get("cpu_vulkan") or {}
    icd, layer_dir = cpu.get("icd"), cpu.get("layer_dir")
    if not icd or not Path(icd).exists() or not layer_dir or not Path(layer_dir).is_dir():
        raise RuntimeError(f"no GPU Vulkan driver here and no CPU renderer set up: {SETUP_HINT}")
    env["VK_ICD_FILENAMES"] = str(icd)
    env["VK_DRIVER_FILES"] = str(icd)  # the loader's newer name for the same setting
    env["VK_LAYER_PATH"] = os.pathsep.join(p for p in (str(layer_dir), env.get("VK_LAYER_PATH", "")) if p)
    layers = [x for x in env.get("VK_INSTANCE_LAYERS", "").split(os.pathsep) if x and x != LAYER_NAME]
    env["VK_INSTANCE_LAYERS"] = os.pathsep.join([LAYER_NAME, *layers])
    if cpu.get("lib_dir"):  # the backported Mesa's own libdrm, for the worker only
        env["LD_LIBRARY_PATH"] = os.pathsep.join(p for p in (str(cpu["lib_dir"]), env.get("LD_LIBRARY_PATH", "")) if p)
    return env, "cpu"
