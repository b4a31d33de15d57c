"""Without a working EGL the LIBERO renderer says what to install (checked in fresh processes)."""

from __future__ import annotations

import os
import subprocess
import sys

INSTALL = "apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri"

_MAKE_CONTEXT = """
from etts.envs.libero.render import make_gl_context
try:
    make_gl_context(16, 16)
except RuntimeError as e:
    print(e)
else:
    print("created")
"""

# The OS boundary faked: dlopen of the GL/EGL libraries fails, as on a machine without them.
_NO_LIBRARIES = """
import ctypes
_init = ctypes.CDLL.__init__
def _missing(self, name, *args, **kwargs):
    if name and any(lib in str(name) for lib in ("libEGL", "libGL", "libOpenGL")):
        raise OSError(f"{name}: cannot open shared object file: No such file or directory")
    _init(self, name, *args, **kwargs)
ctypes.CDLL.__init__ = _missing
try:
    import etts.envs.libero.render as render
except RuntimeError as e:
    print(e)
else:
    # PyOpenGL >= 4 binds EGL lazily: the import succeeds and the first context says it
    try:
        render.make_gl_context(16, 16)
    except RuntimeError as e:
        print(e)
    else:
        print("created")
"""


def _run(code: str, **env: str) -> str:
    full = {**os.environ, "MUJOCO_GL": "egl", "PYOPENGL_PLATFORM": "egl", **env}
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=full, timeout=120).stdout


def test_unusable_egl_display_names_what_to_install():
    # libglvnd finds no EGL vendor (driver): the library loads but no display initialises.
    out = _run(_MAKE_CONTEXT, __EGL_VENDOR_LIBRARY_FILENAMES="/nonexistent/egl_vendor.json")
    assert "cannot create an offscreen GL context" in out and INSTALL in out and "MUJOCO_GL=osmesa" in out


def test_missing_egl_library_names_what_to_install():
    out = _run(_NO_LIBRARIES)
    said = "cannot load MuJoCo's GL backend" in out or "cannot create an offscreen GL context" in out
    assert said and INSTALL in out, out
