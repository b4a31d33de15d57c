"""Files a command writes beside a run's store, written whole or not at all."""

from __future__ import annotations

import contextlib
import os
from pathlib import Path


def write_atomic(path: Path, data: str | bytes) -> None:
    """Writes `data` to `path` through a temporary file in the same directory and a rename, so a
    full disk or a crash leaves the old file (or none), never a partial one.

    Raises:
        OSError: the write failed (the temporary file is removed).
    """
    tmp = path.with_name(f".{path.name}.part")
    try:
        if isinstance(data, str):
            tmp.write_text(data)
        else:
            tmp.write_bytes(data)
        os.replace(tmp, path)
    except OSError as e:
        _discard(tmp)
        if e.filename is None:  # a failed write() names no file: name the one being written
            raise OSError(e.errno, e.strerror, str(path)) from e
        raise
    except BaseException:
        _discard(tmp)
        raise


def _discard(tmp: Path) -> None:
    with contextlib.suppress(OSError):
        tmp.unlink(missing_ok=True)
