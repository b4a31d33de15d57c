"""`etts.models.images.downsample` (128 px renders -> the policy's 64 px) against the float block mean
it replaced: images per second, and whether the pixels are identical.

Run: `python benchmarks/bench_downsample.py [--images 2000] [--size 64]` (one JSON line). The
policy trainer downsamples two images per demo step (~1.6e5 for 610 demos).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from etts.models.images import downsample


def float_mean(images: np.ndarray, size: int) -> np.ndarray:
    """The previous implementation: a float64 mean over a reshape, rounded half to even."""
    t, h, w, c = images.shape
    fy, fx = h // size, w // size
    return np.round(images.reshape(t, size, fy, size, fx, c).mean(axis=(2, 4))).astype(np.uint8)


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--images", type=int, default=2000)
    p.add_argument("--size", type=int, default=64)
    p.add_argument("--source", type=int, default=128)
    args = p.parse_args()
    rng = np.random.default_rng(0)
    # flipped upright, as read_demos yields them (a negative-stride view)
    images = rng.integers(0, 256, size=(args.images, args.source, args.source, 3), dtype=np.uint8)[:, ::-1]
    out = {}
    for name, fn in (("float_mean", float_mean), ("downsample", downsample)):
        t0 = time.perf_counter()
        result = fn(images, args.size)
        out[name] = {"images_per_s": round(args.images / (time.perf_counter() - t0), 1)}
        out[name]["_result"] = result
    same = bool(np.array_equal(out["float_mean"].pop("_result"), out["downsample"].pop("_result")))
    print(json.dumps({"images": args.images, "from": args.source, "to": args.size, **out, "identical": same,
                      "speedup": round(out["downsample"]["images_per_s"] / out["float_mean"]["images_per_s"], 2)}))


if __name__ == "__main__":
    main()
