"""Demo steps under rewritten instructions: what the verifier and advisor know that the policy does not.

The embedded policy is trained on LIBERO's canonical instructions. The reasoning verifier and the
feedback advisor can be trained on the same demo steps with the instruction replaced by one of
LIBERO-Plus's rewrites of that task (`language` category: "Position the dish on the cooktop" for
"put the bowl on the stove"), drawn from the rewrite splits they may learn from
(`etts.envs.libero.plus_tasks.rewrite_split`: `tune` and `train`; `eval` is read only by
evaluations). The scene and the expert's trace are the task's own; only the words change, as in
LIBERO-Plus, so a judge trained this way learns which plan a rewrite asks for.

A spec names a suite and its splits: `libero_goal:tune,train`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import replace

import numpy as np

from etts.data.steps import Steps


def parse_spec(spec: str) -> tuple[str, tuple[str, ...]]:
    """`SUITE:SPLIT[,SPLIT...]` -> (suite, splits); ValueError naming the allowed values."""
    from etts.envs.libero.plus_tasks import REWRITE_SPLITS, SUITES

    suite, _, splits = spec.partition(":")
    names = tuple(s.strip() for s in splits.split(",") if s.strip())
    if suite not in SUITES or not names or any(s not in REWRITE_SPLITS for s in names):
        raise ValueError(f"rewrites: {spec!r} is not SUITE:SPLIT[,SPLIT...]; suites: {', '.join(SUITES)}; "
                         f"splits: {', '.join(REWRITE_SPLITS)}")
    return suite, names


def rewrite_table(spec: str) -> dict[str, list[str]]:
    """Canonical instruction -> its LIBERO-Plus rewrites in the spec's splits (needs LIBERO-Plus)."""
    from etts.envs.libero.plus_tasks import base_instruction, clean_instruction, rewrites

    suite, splits = parse_spec(spec)
    out: dict[str, list[str]] = {}
    for t in rewrites(suite, splits):
        out.setdefault(base_instruction(t.base), []).append(clean_instruction(t))
    return out


def rewrite_instructions(instructions: Sequence[str], episodes: Sequence[int] | np.ndarray,
                         table: Mapping[str, Sequence[str]], share: float, seed: int) -> list[str]:
    """`instructions` (one per item, `episodes` its episode id) with each episode's instruction
    replaced, with probability `share`, by one rewrite of it drawn from `table` (the same for the
    whole episode). The draw for an episode depends on `seed` and the episode id alone, so every
    trainer and evaluation given the same seed sees the same instructions. Instructions without
    rewrites are kept."""
    if not 0.0 <= share <= 1.0:
        raise ValueError(f"rewrite_share must be in [0, 1], got {share}")
    out = [str(x) for x in instructions]
    episodes = np.asarray(episodes)
    for e in np.unique(episodes):
        idx = np.flatnonzero(episodes == e)
        options = table.get(out[idx[0]], ())
        rng = np.random.default_rng([seed, int(e)])
        if not options or rng.random() >= share:
            continue
        text = str(options[int(rng.integers(len(options)))])
        for i in idx:
            out[i] = text
    return out


def rewrite_steps(steps: Steps, table: Mapping[str, Sequence[str]], share: float, seed: int) -> Steps:
    """`steps` with each episode's instruction rewritten by `rewrite_instructions`, and the label's
    `task` field with it."""
    instructions = rewrite_instructions(steps.instructions, steps.episode, table, share, seed)
    labels = [lab if new == old else {**lab, "task": new}
              for lab, new, old in zip(steps.labels, instructions, steps.instructions, strict=True)]
    return replace(steps, instructions=instructions, labels=labels)
