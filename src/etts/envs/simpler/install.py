"""`etts setup simpler`: SimplerEnv's interpreter, its sources, and CPU rendering where needed.

One command makes everything the `simpler` env needs, in one folder (`--home`, default
`$ETTS_SIMPLER_HOME` or ~/.local/share/etts/simpler), and leaves the main environment alone:

1. system packages (Debian/Ubuntu, with root or sudo): the Vulkan loader, its headers and a C
   compiler (`--no-system` only checks them);
2. where the machine has no GPU Vulkan driver: Mesa 25's lavapipe from Debian's
   bookworm-backports, downloaded with apt and unpacked under `<home>/vulkan/mesa` (not
   installed, so the system's Mesa, which LIBERO's EGL rendering uses, is untouched), and the
   layer SAPIEN 2.2.2 needs on it, built from `vk_strip_ext.c`;
3. a virtual environment `<home>/venv` with numpy<2, SAPIEN 2.2.2 and gymnasium 0.29.1, then
   ManiSkill2_real2sim and SimplerEnv from `--source`: `repos` (git clones of their public
   repositories at the pinned commits) or a folder holding `SimplerEnv/` and
   `ManiSkill2_real2sim/` (copied to `<home>/src`);
4. `<home>/manifest.json`, then a check that starts the env and lists what it stands in.

The last line printed is a JSON summary.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

from etts.envs.simpler import MANIFEST, default_home, read_manifest
from etts.envs.simpler import vulkan as vk

REPOS = {
    "SimplerEnv": ("https://github.com/simpler-env/SimplerEnv.git", "4ab7178"),
    "ManiSkill2_real2sim": ("https://github.com/simpler-env/ManiSkill2_real2sim.git", "ef7a4d4"),
}
#: what SimplerEnv's stack was validated with (SAPIEN 2.2.2 is what ManiSkill2_real2sim pins)
PIP_PINS = ["numpy<2", "sapien==2.2.2", "gymnasium==0.29.1"]
#: Debian packages: the Vulkan loader, its headers (the layer's build) and a C compiler
SYSTEM_PACKAGES = ["libvulkan1", "libvulkan-dev", "gcc", "libc6-dev"]
#: lavapipe's runtime libraries from Debian's main archive (its own .deb comes from backports)
LAVAPIPE_DEPS = ["libllvm15", "libelf1", "libexpat1", "libwayland-client0", "libx11-xcb1", "libxcb-dri3-0",
                 "libxcb-present0", "libxcb-randr0", "libxcb-shm0", "libxcb-sync1", "libxcb-xfixes0",
                 "libxshmfence1", "libzstd1"]
MESA_SUITE = "bookworm-backports"
MESA_DEBS = ["mesa-vulkan-drivers", "libdrm2", "libdrm-amdgpu1"]
BACKPORTS_SOURCE = Path("/etc/apt/sources.list.d/etts-bookworm-backports.sources")
LAYER_C = Path(__file__).with_name("vk_strip_ext.c")


class SetupError(RuntimeError):
    """A step failed; `str()` says which and what to do."""


def _say(msg: str) -> None:
    print(f"etts setup simpler: {msg}", file=sys.stderr, flush=True)


def _run(cmd: list[str], **kw: Any) -> None:
    _say("$ " + " ".join(cmd))
    try:
        subprocess.run(cmd, check=True, **kw)
    except (OSError, subprocess.CalledProcessError) as e:
        raise SetupError(f"`{' '.join(cmd)}` failed ({e})") from None


def _sudo() -> list[str] | None:
    """The prefix that runs apt as root ([] as root, ['sudo'] with sudo), or None."""
    if os.geteuid() == 0:
        return []
    return ["sudo"] if shutil.which("sudo") else None


def _missing_debs(names: list[str]) -> list[str]:
    out = []
    for name in names:
        r = subprocess.run(["dpkg-query", "-W", "-f=${Status}", name], capture_output=True, text=True)
        if "install ok installed" not in r.stdout:
            out.append(name)
    return out


def system_packages(install: bool) -> None:
    """Installs (or with `install=False` checks) the Debian packages the layer and lavapipe need."""
    if not shutil.which("dpkg-query"):
        _say("not a Debian system: install the Vulkan loader and headers and a C compiler yourself")
        return
    missing = _missing_debs(SYSTEM_PACKAGES + LAVAPIPE_DEPS)
    if not missing:
        return
    sudo = _sudo()
    if not install or sudo is None:
        raise SetupError(f"missing Debian packages: apt-get install {' '.join(missing)} (then rerun)")
    _run([*sudo, "apt-get", "update", "-qq"])
    _run([*sudo, "apt-get", "install", "-y", "-qq", *missing])


def lavapipe(home: Path, install: bool) -> dict[str, str]:
    """Unpacks Mesa 25's lavapipe under `home/vulkan/mesa`; returns its ICD manifest and library dir."""
    root = home / "vulkan"
    mesa, debs = root / "mesa", root / "debs"
    lib = mesa / "usr" / "lib" / "x86_64-linux-gnu"
    so = lib / "libvulkan_lvp.so"
    if not so.exists():
        if not shutil.which("apt-get") or _codename() != "bookworm":
            return _system_lavapipe()
        sudo = _sudo()
        if not _has_backports():
            if not install or sudo is None:
                raise SetupError(f"Debian's {MESA_SUITE} is not an apt source: add it (then rerun)")
            text = ("Types: deb\nURIs: http://deb.debian.org/debian\nSuites: bookworm-backports\nComponents: main\n"
                    "Signed-By: /usr/share/keyrings/debian-archive-keyring.gpg\n")
            _run([*sudo, "tee", str(BACKPORTS_SOURCE)], input=text.encode(), stdout=subprocess.DEVNULL)
            _run([*sudo, "apt-get", "update", "-qq"])
        debs.mkdir(parents=True, exist_ok=True)
        _run(["apt-get", "download", *[f"{d}/{MESA_SUITE}" for d in MESA_DEBS]], cwd=debs)
        for deb in sorted(debs.glob("*.deb")):
            _run(["dpkg-deb", "-x", str(deb), str(mesa)])
        if not so.exists():
            raise SetupError(f"{so} is not in the unpacked Mesa packages")
    icd = root / "lvp_icd.json"
    icd.write_text(json.dumps({"file_format_version": "1.0.0",
                               "ICD": {"api_version": "1.3.0", "library_path": str(so)}}, indent=1))
    return {"icd": str(icd), "lib_dir": str(lib)}


def _system_lavapipe() -> dict[str, str]:
    """The system's own lavapipe, off Debian 12 (where the system Mesa may be new enough)."""
    found = sorted(p for d in vk.ICD_DIRS for p in Path(d).glob("lvp_icd*.json"))
    if not found:
        raise SetupError("no lavapipe: install Mesa >= 24's Vulkan drivers (Debian/Ubuntu: mesa-vulkan-drivers), "
                         "then rerun; Mesa 22's lavapipe is too old for SAPIEN")
    _say(f"using the system's lavapipe {found[0]} (SAPIEN needs Mesa >= 24)")
    return {"icd": str(found[0])}


def _codename(path: str = "/etc/os-release") -> str:
    try:
        for line in Path(path).read_text().splitlines():
            if line.startswith("VERSION_CODENAME="):
                return line.split("=", 1)[1].strip().strip('"')
    except OSError:
        pass
    return ""


def _has_backports() -> bool:
    r = subprocess.run(["apt-cache", "policy"], capture_output=True, text=True)
    return MESA_SUITE in r.stdout


def build_layer(dest: Path, source: Path = LAYER_C, cc: str | None = None) -> Path:
    """Compiles the layer into `dest` and writes its manifest; returns `dest`."""
    dest.mkdir(parents=True, exist_ok=True)
    compiler = cc or os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if not compiler:
        raise SetupError("no C compiler (cc/gcc) to build the Vulkan layer: apt-get install gcc")
    lib = dest / "libetts_vk_strip_ext.so"
    _run([compiler, "-shared", "-fPIC", "-O2", "-fvisibility=hidden", "-o", str(lib), str(source)])
    manifest = {
        "file_format_version": "1.1.2",
        "layer": {
            "name": vk.LAYER_NAME, "type": "GLOBAL", "library_path": str(lib), "api_version": "1.3.0",
            "implementation_version": "1",
            "description": "drops device extensions the driver lacks (SAPIEN 2.2.2 on lavapipe)",
            # the loader lets an application request an extension only if a driver or a layer offers it
            "device_extensions": [{"name": "VK_KHR_external_semaphore_fd", "spec_version": "1",
                                   "entrypoints": ["vkGetSemaphoreFdKHR", "vkImportSemaphoreFdKHR"]}],
        },
    }
    (dest / "etts_vk_strip_ext.json").write_text(json.dumps(manifest, indent=1))
    return dest


def sources(home: Path, source: str) -> Path:
    """SimplerEnv and ManiSkill2_real2sim under `home/src` (cloned or copied); returns that folder."""
    src = home / "src"
    src.mkdir(parents=True, exist_ok=True)
    for name, (url, commit) in REPOS.items():
        dest = src / name
        if source == "repos":
            if not (dest / ".git").exists():
                shutil.rmtree(dest, ignore_errors=True)
                _run(["git", "clone", "--quiet", url, str(dest)])
            _run(["git", "-C", str(dest), "checkout", "--quiet", commit])
        else:
            origin = Path(source).expanduser() / name
            if not origin.is_dir():
                raise SetupError(f"{origin} is not a folder: --source must hold SimplerEnv/ and ManiSkill2_real2sim/")
            shutil.rmtree(dest, ignore_errors=True)
            _say(f"copying {origin} to {dest}")
            shutil.copytree(origin, dest, ignore=shutil.ignore_patterns(".git"))
            for path in [dest, *dest.rglob("*")]:  # a read-only origin gives read-only copies
                if not path.is_symlink():
                    path.chmod(path.stat().st_mode | 0o200)
    return src


def venv(home: Path, src: Path, python: str, pip_args: list[str]) -> Path:
    """Creates `home/venv` and installs SimplerEnv's stack into it; returns its interpreter."""
    env_dir = home / "venv"
    py = env_dir / "bin" / "python"
    if not py.exists():
        _run([python, "-m", "venv", str(env_dir)])
    _run([str(py), "-m", "pip", "install", "-q", "--upgrade", "pip", *pip_args])
    _run([str(py), "-m", "pip", "install", "-q", *PIP_PINS, str(src / "ManiSkill2_real2sim"), str(src / "SimplerEnv"),
          *pip_args])
    return py


def check(home: Path, vulkan: str) -> dict[str, Any]:
    """Starts the env from the new setup; returns its versions, renderer and stand-ins."""
    from etts.envs.simpler import SimplerConfig

    env = SimplerConfig(home=str(home), vulkan=vulkan).build()  # type: ignore[arg-type]
    try:
        specs = env.tasks()
        return {"versions": env.versions, "renderer": env.renderer,
                "stand_ins": sorted({s["asset"] for t in specs for s in t.info["stand_ins"]}),
                "tasks": [t.name for t in specs]}
    finally:
        env.close()


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="etts setup simpler", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--source", default="repos",
                   help="`repos` (git clones at the pinned commits) or a folder with SimplerEnv/ and ManiSkill2_real2sim/")
    p.add_argument("--home", default=None, help="the setup's folder (default: $ETTS_SIMPLER_HOME or ~/.local/share/etts/simpler)")
    p.add_argument("--python", default=sys.executable if sys.version_info >= (3, 10) else "python3",
                   help="the interpreter the virtual environment is made from (Python >= 3.10)")
    p.add_argument("--cpu-vulkan", choices=("auto", "yes", "no"), default="auto",
                   help="set up CPU rendering: auto = only where no GPU Vulkan driver is present")
    p.add_argument("--no-system", action="store_true", help="check the Debian packages, never install them")
    p.add_argument("--skip-check", action="store_true", help="do not start the env at the end")
    p.add_argument("--pip-arg", action="append", default=[], help="an extra pip argument (repeatable)")
    return p


def main(argv: list[str]) -> int:
    """Runs the setup; returns 0, or 2 with one line saying what failed."""
    args = _parser().parse_args(argv)
    home = Path(args.home).expanduser().resolve() if args.home else default_home()
    home.mkdir(parents=True, exist_ok=True)
    try:
        if args.source != "repos":  # a wrong folder is refused before anything is installed
            for name in REPOS:
                if not (Path(args.source).expanduser() / name).is_dir():
                    raise SetupError(f"{Path(args.source) / name} is not a folder: "
                                     "--source must hold SimplerEnv/ and ManiSkill2_real2sim/")
        cpu = args.cpu_vulkan == "yes" or (args.cpu_vulkan == "auto" and not vk.gpu_vulkan_present())
        system_packages(install=not args.no_system)
        manifest = read_manifest(home)
        if cpu:
            cpu_vulkan = lavapipe(home, install=not args.no_system)
            cpu_vulkan["layer_dir"] = str(build_layer(home / "vulkan" / "layer"))
            manifest["cpu_vulkan"] = cpu_vulkan
        src = sources(home, args.source)
        py = venv(home, src, args.python, args.pip_arg)
        manifest.update({"python": str(py), "asset_dir": str(src / "ManiSkill2_real2sim" / "data"),
                         "source": args.source if args.source == "repos" else str(Path(args.source).resolve()),
                         "commits": {k: c for k, (_, c) in REPOS.items()}})
        tmp = home / (MANIFEST + ".part")
        tmp.write_text(json.dumps(manifest, indent=1))
        tmp.replace(home / MANIFEST)
        summary: dict[str, Any] = {"home": str(home), "python": str(py), "cpu_vulkan": cpu}
        if not args.skip_check:
            summary.update(check(home, "cpu" if cpu else "auto"))
    except (SetupError, RuntimeError, OSError) as e:
        print(f"etts setup simpler: error: {e}", file=sys.stderr)
        return 2
    print(json.dumps(summary))
    return 0
