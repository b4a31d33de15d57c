"""Demonstration steps as training arrays for the embedded reasoning VLA.

Reads LIBERO-layout HDF5 demos (`etts.data.demos`) into flat per-step arrays: images
(downsampled, uint8), proprio (8 floats, openpi layout), instruction, E-CoT labels and expert
actions. Only what a real VLA sees is kept as model input; the labels are training targets.
Splits are by episode (held-out steps come from demos never trained on).
"""

from __future__ import annotations

import glob
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from tqdm import tqdm

from etts.models.images import downsample  # re-exported: the demos' 128 px -> the model's size
from etts.types import Observation


@dataclass
class Steps:
    """Flat arrays of demonstration steps.

    Attributes:
        agentview, wrist: (T, S, S, 3) uint8 images, upright.
        state: (T, 8) float32 proprio (eef pos, eef axis-angle, finger qpos).
        actions: (T, 7) float32 expert actions in [-1, 1].
        instructions: per-step instruction text.
        labels: per-step E-CoT fields (see `etts.envs.libero.labels`).
        episode: (T,) int episode id (unique over files).
    """

    agentview: np.ndarray
    wrist: np.ndarray
    state: np.ndarray
    actions: np.ndarray
    instructions: list[str]
    labels: list[dict[str, Any]]
    episode: np.ndarray
    meta: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.actions)

    def subset(self, idx: np.ndarray) -> Steps:
        """The steps at indices `idx`."""
        return Steps(
            agentview=self.agentview[idx],
            wrist=self.wrist[idx],
            state=self.state[idx],
            actions=self.actions[idx],
            instructions=[self.instructions[i] for i in idx],
            labels=[self.labels[i] for i in idx],
            episode=self.episode[idx],
            meta=dict(self.meta),
        )


def episode_start(steps: Steps, i: int) -> int:
    """Index of the first step of step `i`'s episode (episodes are contiguous)."""
    j = i
    while j > 0 and steps.episode[j - 1] == steps.episode[i]:
        j -= 1
    return j


def step_observation(steps: Steps, i: int) -> Observation:
    """The `Observation` a policy or verifier sees at step `i`: agentview (first: the primary
    camera) and wrist images, proprio, the instruction and the step within its episode; no
    privileged state."""
    return Observation(
        images={"agentview": steps.agentview[i], "wrist": steps.wrist[i]},
        state=steps.state[i],
        instruction=steps.instructions[i],
        step=i - episode_start(steps, i),
    )


def demo_files(paths: Sequence[str] | str) -> list[str]:
    """The HDF5 demo files named by `paths` (files, or directories whose `*.hdf5` are taken in order)."""
    if isinstance(paths, str):
        paths = [paths]
    return [f for p in paths for f in (sorted(glob.glob(os.path.join(p, "*.hdf5"))) if os.path.isdir(p) else [p])]


def load_steps(paths: Sequence[str] | str, image_size: int = 64, max_demos: int | None = None) -> Steps:
    """Loads every demo of the given HDF5 files (or directories of them) into `Steps`."""
    from etts.data.demos import read_demos

    paths = demo_files(paths)
    if not paths:
        raise FileNotFoundError("no demo files (*.hdf5) found")
    cols: dict[str, list[Any]] = {k: [] for k in ("agentview", "wrist", "state", "actions", "episode")}
    instructions: list[str] = []
    labels: list[dict[str, Any]] = []
    ep = 0
    # a bar on stderr when there are several files (reading 1,000 demos takes minutes)
    for path in tqdm(paths, desc="loading demos", unit="file", disable=len(paths) < 2):
        for k, demo in enumerate(read_demos(path)):
            if max_demos is not None and k >= max_demos:
                break
            if demo.reasoning is None:
                raise ValueError(f"{path}:{demo.name} has no reasoning labels")
            n = len(demo.actions)
            o = demo.obs
            cols["agentview"].append(downsample(o["agentview_rgb"], image_size))
            cols["wrist"].append(downsample(o["eye_in_hand_rgb"], image_size))
            cols["state"].append(np.c_[o["ee_pos"], o["ee_ori"], o["gripper_states"]].astype(np.float32))
            cols["actions"].append(np.clip(demo.actions, -1, 1).astype(np.float32))
            cols["episode"].append(np.full(n, ep))
            instructions += [demo.reasoning[0]["task"]] * n
            labels += demo.reasoning
            ep += 1
    arrays = {k: np.concatenate(v) for k, v in cols.items()}
    return Steps(instructions=instructions, labels=labels, meta={"files": list(paths), "episodes": ep}, **arrays)


def split_episodes(steps: Steps, held_out: float, rng: np.random.Generator) -> tuple[Steps, Steps]:
    """(train, held-out) with whole episodes held out, at least one per instruction when possible."""
    eps = np.unique(steps.episode)
    by_task: dict[str, list[int]] = {}
    for e in eps:
        first = int(np.flatnonzero(steps.episode == e)[0])
        by_task.setdefault(steps.instructions[first], []).append(int(e))
    test: list[int] = []
    for group in by_task.values():
        k = max(1, round(held_out * len(group))) if len(group) > 1 and held_out > 0 else 0
        test += list(rng.choice(group, size=k, replace=False))
    mask = np.isin(steps.episode, test)
    return steps.subset(np.flatnonzero(~mask)), steps.subset(np.flatnonzero(mask))
