"""Where the tests find SimplerEnv: its setup (`etts setup simpler`) and its sources.

Tests that need them skip where SimplerEnv is not set up, except where `ETTS_REQUIRE_SIMPLER=1`
(CI sets it after `etts setup simpler`), where a missing setup fails them instead.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from etts.envs.simpler import default_home, read_manifest


def _absent(what: str) -> None:
    msg = f"{what}: run `etts setup simpler` (or set ETTS_SIMPLER_HOME)"
    if os.environ.get("ETTS_REQUIRE_SIMPLER") == "1":
        pytest.fail(msg)
    pytest.skip(msg)


def simpler_home() -> Path:
    """The setup's folder; skips (or fails under ETTS_REQUIRE_SIMPLER=1) where there is none."""
    home = default_home()
    if not read_manifest(home).get("python"):
        _absent(f"SimplerEnv is not set up in {home}")
    return home


def simplerenv_source() -> Path:
    """SimplerEnv's source folder: `$ETTS_SIMPLERENV_SOURCE`, else the one the setup installed."""
    if env := os.environ.get("ETTS_SIMPLERENV_SOURCE"):
        return Path(env)
    src = default_home() / "src" / "SimplerEnv"
    if not (src / "scripts").is_dir():
        _absent(f"no SimplerEnv source at {src}")
    return src
