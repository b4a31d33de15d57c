"""The message framing between `SimplerEnv` and its worker process.

Both sides import this file: the parent as `etts.envs.simpler.wire`, the worker (SimplerEnv's own
interpreter, which has no `etts`) by path. It uses only the standard library and numpy, and works
with numpy 1 and 2 alike: arrays travel as (dtype, shape, bytes), never as pickled numpy objects,
because a numpy-2 pickle of an array does not load under numpy 1.

A message is a 4-byte big-endian length and a pickle (protocol 4) of plain Python values.
"""

from __future__ import annotations

import os
import pickle
import select
import struct
import time
from typing import Any

import numpy as np

_HEADER = struct.Struct(">I")
#: the largest message either side accepts (a 640x480 RGB frame is under 1 MiB)
MAX_MESSAGE = 256 * 1024 * 1024
_ND = "__ndarray__"


class WireTimeout(TimeoutError):
    """No complete message arrived before the deadline."""


class WireClosed(EOFError):
    """The other side closed its end of the pipe."""


def encode(value: Any) -> Any:
    """`value` with every numpy array and scalar replaced by plain Python values."""
    if isinstance(value, np.ndarray):
        arr = np.ascontiguousarray(value)
        return {_ND: (arr.dtype.str, list(arr.shape), arr.tobytes())}
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, dict):
        return {k: encode(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return type(value)(encode(v) for v in value)
    return value


def decode(value: Any) -> Any:
    """The inverse of `encode`: arrays come back as (writable) numpy arrays."""
    if isinstance(value, dict):
        if len(value) == 1 and _ND in value:
            dtype, shape, raw = value[_ND]
            return np.frombuffer(raw, dtype=np.dtype(dtype)).reshape(shape).copy()
        return {k: decode(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return type(value)(decode(v) for v in value)
    return value


def send(fd: int, message: Any) -> None:
    """Writes one message to file descriptor `fd` (blocking)."""
    body = pickle.dumps(encode(message), protocol=4)
    data = memoryview(_HEADER.pack(len(body)) + body)
    while data:
        n = os.write(fd, data)
        data = data[n:]


def _read_exact(fd: int, n: int, deadline: float | None) -> bytes:
    chunks, got = [], 0
    while got < n:
        if deadline is not None:
            left = deadline - time.monotonic()
            if left <= 0 or not select.select([fd], [], [], left)[0]:
                raise WireTimeout(f"no reply within the deadline ({got} of {n} bytes read)")
        chunk = os.read(fd, min(n - got, 1 << 20))
        if not chunk:
            raise WireClosed("the other side closed the pipe")
        chunks.append(chunk)
        got += len(chunk)
    return b"".join(chunks)


def recv(fd: int, timeout: float | None = None) -> Any:
    """Reads one message from `fd`; `timeout` seconds (None: no deadline) for the whole message.

    Raises:
        WireTimeout: the message did not arrive in time.
        WireClosed: the pipe closed first.
        ValueError: a length past `MAX_MESSAGE` (a corrupt stream).
    """
    deadline = None if timeout is None else time.monotonic() + timeout
    (size,) = _HEADER.unpack(_read_exact(fd, _HEADER.size, deadline))
    if size > MAX_MESSAGE:
        raise ValueError(f"message of {size} bytes exceeds the {MAX_MESSAGE}-byte limit (corrupt stream?)")
    return decode(pickle.loads(_read_exact(fd, size, deadline)))
