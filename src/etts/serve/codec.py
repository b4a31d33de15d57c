"""msgpack frames with numpy arrays, in the wire format of `openpi_client.msgpack_numpy`.

Arrays travel as `{b"__ndarray__": True, b"data": bytes, b"dtype": str, b"shape": list}` and numpy
scalars as `{b"__npgeneric__": True, b"data": value, b"dtype": str}`. openpi's own decoder builds
whatever dtype the sender names, including `object` arrays whose "pointers" come from the sender's
bytes; a server must not trust that, so `unpack` accepts numeric and boolean dtypes only and
checks that the byte count matches the shape.
"""

from __future__ import annotations

import math
from typing import Any

import msgpack
import numpy as np

# bool, signed/unsigned int, float (as openpi); never object, void, string or complex dtypes.
SAFE_KINDS = frozenset("biuf")
MAX_NDIM = 8


class FrameError(ValueError):
    """A frame that is not a well-formed msgpack-numpy message."""


def _pack_default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        if obj.dtype.kind not in SAFE_KINDS:
            raise TypeError(f"cannot send arrays of dtype {obj.dtype}")
        arr = np.require(obj, requirements="C")  # ascontiguousarray would turn 0-d into 1-d
        return {b"__ndarray__": True, b"data": arr.tobytes(), b"dtype": arr.dtype.str, b"shape": arr.shape}
    if isinstance(obj, np.generic):
        if obj.dtype.kind not in SAFE_KINDS:
            raise TypeError(f"cannot send scalars of dtype {obj.dtype}")
        return {b"__npgeneric__": True, b"data": obj.item(), b"dtype": obj.dtype.str}
    raise TypeError(f"cannot serialise {type(obj).__name__}")


def pack(obj: Any) -> bytes:
    """Serialises plain data with numpy arrays/scalars (readable by `openpi_client.msgpack_numpy`)."""
    return msgpack.packb(obj, default=_pack_default, use_bin_type=True)


def _dtype(name: Any) -> np.dtype:
    if not isinstance(name, str):
        raise FrameError(f"array dtype must be a string, got {name!r}")
    try:
        dt = np.dtype(name)
    except TypeError as e:
        raise FrameError(f"unknown array dtype {name!r}") from e
    if dt.kind not in SAFE_KINDS or dt.fields is not None or dt.subdtype is not None:
        raise FrameError(f"array dtype {name!r} is not allowed (numeric and bool only)")
    return dt


def _array(obj: dict[Any, Any]) -> np.ndarray:
    dt = _dtype(obj.get(b"dtype"))
    data, shape = obj.get(b"data"), obj.get(b"shape")
    if not isinstance(data, bytes):
        raise FrameError("array data must be bytes")
    if not isinstance(shape, list | tuple) or len(shape) > MAX_NDIM:
        raise FrameError(f"array shape must be a list of at most {MAX_NDIM} ints, got {shape!r}")
    if not all(isinstance(d, int) and not isinstance(d, bool) and d >= 0 for d in shape):
        raise FrameError(f"array shape must hold non-negative ints, got {shape!r}")
    count = math.prod(shape)  # Python ints: no overflow for hostile shapes
    if count * dt.itemsize != len(data):
        raise FrameError(f"array of shape {tuple(shape)} and dtype {dt.str} needs {count * dt.itemsize} bytes, got {len(data)}")
    return np.frombuffer(data, dtype=dt).reshape(shape)


def _object_hook(obj: dict[Any, Any]) -> Any:
    if b"__ndarray__" in obj:
        return _array(obj)
    if b"__npgeneric__" in obj:
        dt = _dtype(obj.get(b"dtype"))
        value = obj.get(b"data")
        if not isinstance(value, bool | int | float):
            raise FrameError(f"numpy scalar data must be a number, got {type(value).__name__}")
        return dt.type(value)
    return obj


def unpack(data: bytes) -> Any:
    """Deserialises one frame; raises `FrameError` for anything malformed or unsafe."""
    try:
        return msgpack.unpackb(data, object_hook=_object_hook, raw=False)
    except FrameError:
        raise
    except (ValueError, TypeError, OverflowError, msgpack.ExtraData, msgpack.FormatError, msgpack.StackError) as e:
        raise FrameError(f"not a msgpack frame: {type(e).__name__}: {e}") from None
