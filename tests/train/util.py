"""Shared inputs of the trainer tests."""

from pathlib import Path

import numpy as np


def random_demo_file(folder: Path, n: int = 4) -> Path:
    """`folder/demo.npz`: `n` random 56 px images, one instruction, random 3-D expert actions (seed 0),
    the demo file `etts train action-verifier --data` reads."""
    rng = np.random.default_rng(0)
    demo = folder / "demo.npz"
    np.savez(demo, images=rng.integers(0, 256, (n, 56, 56, 3), dtype=np.uint8),
             instructions=np.array(["pick up the bowl"] * n), actions=rng.uniform(-1, 1, (n, 3)))
    return demo
