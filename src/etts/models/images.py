"""Image resizing shared by training data and inference: the models see exactly the pixels they were trained on."""

from __future__ import annotations

import numpy as np


def downsample(images: np.ndarray, size: int) -> np.ndarray:
    """(T, H, W, 3) uint8 -> (T, size, size, 3) by block averaging (H must be a multiple of size)."""
    t, h, w, c = images.shape
    if h == size and w == size:
        return images
    if h % size or w % size:
        raise ValueError(f"image size {h}x{w} is not a multiple of {size}")
    fy, fx = h // size, w // size
    n = fy * fx
    # integer block sums over strided views: ~4x faster than a float mean over a reshape (the
    # policy trainer downsamples ~10^5 images; benchmarks/bench_downsample.py), rounded half to even as np.round(mean)
    total = np.zeros((t, size, size, c), np.uint16 if n <= 257 else np.uint32)
    for dy in range(fy):
        for dx in range(fx):
            np.add(total, images[:, dy::fy, dx::fx], out=total)
    q, r = np.divmod(total, n)
    up = (2 * r > n) | ((2 * r == n) & (q % 2 == 1))
    return (q + up).astype(np.uint8)


def resize(image: np.ndarray, size: int) -> np.ndarray:
    """HxWx3 uint8 -> size x size: block average when divisible (as training data), else PIL."""
    h, w = image.shape[:2]
    if h == w and h % size == 0:
        return downsample(image[None], size)[0]
    from PIL import Image

    return np.array(Image.fromarray(image).resize((size, size), Image.Resampling.BILINEAR))  # writable
