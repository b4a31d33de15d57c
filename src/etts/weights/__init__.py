"""Trained weights shipped with the package (the embedded default's models) and `etts:` paths.

A config names a shipped folder as `etts:weights/<name>` (e.g. `etts:weights/policy`), which
`resolve` turns into the installed location, so configs work from any working directory and
from a wheel. Any other string is returned unchanged (a folder, a hub name, `tiny:<hidden>`).
"""

from __future__ import annotations

import os
from pathlib import Path

SCHEME = "etts:"


def resolve(path: str) -> str:
    """`etts:<relative path>` -> absolute path inside the installed package; else `path`."""
    if not path.startswith(SCHEME):
        return path
    rel = path[len(SCHEME) :].lstrip("/")
    full = Path(__file__).resolve().parent.parent / rel
    if not full.exists():
        shipped = sorted(p.name for p in Path(__file__).parent.iterdir() if p.is_dir() and not p.name.startswith("_"))
        raise FileNotFoundError(f"{path}: no such file in the installed package ({full}); shipped weights: {shipped}")
    return os.fspath(full)
