"""The frame codec: wire-compatible with openpi's msgpack_numpy, and safe on hostile input."""

from __future__ import annotations

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from openpi_client import msgpack_numpy

from etts.serve.codec import FrameError, pack, unpack


def _array_frame(data: bytes, dtype: object, shape: object) -> bytes:
    return msgpack.packb({"x": {b"__ndarray__": True, b"data": data, b"dtype": dtype, b"shape": shape}})


@settings(max_examples=40, deadline=None)
@given(
    dtype=st.sampled_from(["uint8", "int32", "float32", "float64", "bool", "int64", "float16"]),
    shape=st.lists(st.integers(0, 5), min_size=0, max_size=3),
    seed=st.integers(0, 2**31),
)
def test_arrays_round_trip_with_openpi_in_both_directions(dtype: str, shape: list[int], seed: int) -> None:
    rng = np.random.default_rng(seed)
    arr = np.asarray(rng.normal(size=shape) * 50).astype(dtype)
    frame = {"a": arr, "s": "text", "n": None, "f": 1.5, "g": np.float32(2.5), "nested": {"b": arr}}
    ours = unpack(msgpack_numpy.packb(frame))
    theirs = msgpack_numpy.unpackb(pack(frame))
    for got in (ours, theirs):
        np.testing.assert_array_equal(got["a"], arr)
        assert got["a"].dtype == arr.dtype and got["a"].shape == arr.shape
        np.testing.assert_array_equal(got["nested"]["b"], arr)
        assert got["s"] == "text" and got["n"] is None and got["f"] == 1.5
        assert got["g"] == np.float32(2.5) and isinstance(got["g"], np.float32)


@pytest.mark.parametrize(
    ("frame", "message"),
    [
        (_array_frame(b"\0" * 8, "|O", [1]), "not allowed"),  # object pointers from the sender's bytes
        (_array_frame(b"\0" * 8, "V8", [1]), "not allowed"),
        (_array_frame(b"\0" * 4, "<f8", [1]), "needs 8 bytes"),
        (_array_frame(b"", "<f8", [2**32, 2**32]), "needs"),  # no int64 overflow to 0 bytes
        (_array_frame(b"\0" * 4, "<f4", [-1]), "non-negative"),
        (_array_frame(b"\0" * 4, "nonsense", [1]), "dtype"),
        (_array_frame(b"\0" * 4, None, [1]), "dtype"),
        (_array_frame("text", "<f4", [1]), "bytes"),
        (msgpack.packb({"x": {b"__npgeneric__": True, b"data": "str", b"dtype": "<f4"}}), "number"),
        (b"\xc1", "not a msgpack frame"),
        (msgpack.packb({"a": 1}) + b"\x01", "not a msgpack frame"),
        (msgpack.packb({(1, 2): 3}), "not a msgpack frame"),
    ],
)
def test_hostile_or_malformed_frames_raise_frame_error(frame: bytes, message: str) -> None:
    with pytest.raises(FrameError, match=message):
        unpack(frame)


def test_object_arrays_are_never_sent() -> None:
    with pytest.raises(TypeError, match="dtype"):
        pack({"a": np.array([object()])})
