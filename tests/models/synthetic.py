"""Synthetic E-CoT labelled demo steps and a tiny random reasoning VLA, for fast tests."""

from __future__ import annotations

from typing import Any

import numpy as np

from etts.data.steps import Steps

OBJECTS = ("alphabet soup", "basket", "butter")
MOVES = ("move down", "move up", "close gripper", "move left")
SUBTASKS = ("move to the alphabet soup", "pick up the alphabet soup", "move to the basket")
INSTRUCTION = "pick up the alphabet soup and place it in the basket"


def label(t: int) -> dict[str, Any]:
    """A label dict shaped like `etts.envs.libero.labels.label_step` output."""
    k = t % len(MOVES)
    return {
        "task": INSTRUCTION,
        "plan": ", ".join(SUBTASKS),
        "boxes": {o: [10 + 30 * i, 40, 30 + 30 * i, 70] for i, o in enumerate(OBJECTS[: 2 + t % 2])},
        "subtask_reasoning": f"reason {t % 3}.",
        "subtask": SUBTASKS[t % 3],
        "move_reasoning": f"To {SUBTASKS[t % 3]}, the gripper should {MOVES[k]}.",
        "move": MOVES[k],
        "points": [[100 + 4 * j, 120 - 3 * j * (k + 1)] for j in range(5)],
    }


def steps(n: int = 48, size: int = 16, episodes: int = 4, seed: int = 0) -> Steps:
    """`n` steps whose action is a function of the move label (so it is learnable from reasoning)."""
    rng = np.random.default_rng(seed)
    labels = [label(t) for t in range(n)]
    table = {m: np.r_[rng.uniform(-1, 1, 6), 1.0 if m == "close gripper" else -1.0] for m in MOVES}
    actions = np.stack([table[lab["move"]] for lab in labels]).astype(np.float32)
    return Steps(
        agentview=rng.integers(0, 255, (n, size, size, 3), dtype=np.uint8),
        wrist=rng.integers(0, 255, (n, size, size, 3), dtype=np.uint8),
        state=rng.normal(size=(n, 8)).astype(np.float32),
        actions=actions,
        instructions=[INSTRUCTION] * n,
        labels=labels,
        episode=np.arange(n) * episodes // n,
    )


SMALL = {"image_size": 16, "channels": 8, "hidden": 32, "text_buckets": 64, "text_dim": 8, "emb": 8}
