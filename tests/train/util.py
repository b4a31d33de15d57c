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


def closed_loop_pairs(s: int = 3, k: int = 6, policy: int = 4, seed: int = 0, episodes: int | None = None,
                      expert: np.ndarray | None = None):
    """A pairs file's data with the whole observation, as `etts data action-pairs --suite` writes it:
    `s` states of random 32 px images and proprio, random experts (or `expert` at every state), `k` candidates around them (the
    first `policy` are policy samples under one synthetic trace), graded pairs; one state per
    episode unless `episodes` is given."""
    from etts.data.pairs import PreferenceData, make_pairs, normalized_rmse
    from etts.reasoning.ecot import ECOT
    from tests.models import synthetic

    rng = np.random.default_rng(seed)
    states = rng.normal(size=(s, 8)).astype(np.float32)
    experts = rng.uniform(-1, 1, (s, 7)) if expert is None else np.tile(np.asarray(expert, np.float64), (s, 1))
    cands = np.clip(experts[:, None] + rng.normal(0, 0.3, (s, k, 7)), -1, 1)
    low, high = -np.ones(7), np.ones(7)
    errors = np.stack([normalized_rmse(cands[i], experts[i], low, high) for i in range(s)])
    pairs = np.concatenate([np.c_[np.full(len(p), i), p] for i in range(s) if len(p := make_pairs(errors[i], rng, 0.0, 8))])
    trace = ECOT.format(synthetic.label(0))
    return PreferenceData(
        images=rng.integers(0, 255, (s, 32, 32, 3), dtype=np.uint8), instructions=np.array([synthetic.INSTRUCTION] * s),
        experts=experts, candidates=cands, errors=errors, pairs=pairs.astype(np.int64), low=low, high=high,
        episodes=np.arange(s) if episodes is None else np.arange(s) % episodes,
        sources=np.tile(np.r_[np.zeros(policy, int), np.ones(k - policy, int)], (s, 1)),
        reasoning=np.tile(np.array([trace] * policy + [""] * (k - policy)), (s, 1)),
        wrist=rng.integers(0, 255, (s, 32, 32, 3), dtype=np.uint8), states=states)
