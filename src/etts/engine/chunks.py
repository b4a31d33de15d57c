"""Action chunks for clients that act k steps per query: the same filling in `etts serve` and in
`etts run --replan k`, so that the runner evaluates the protocol a robot gets.

A query returns at least `need` actions. A policy whose own chunk is long enough sends it (`policy`).
A policy that declares fewer actions per observation (`action_horizon`, the embedded policy: 1)
has its chunk filled:

- `rollout`: one `TTSPolicy.step` per row, row k+1 on the same images with the state advanced by a
  state model from row k's action, so E-TTS verifies every row at t = Δ, 2Δ, ... as it does
  closed loop, its verifiers scoring that row's candidates;
- `head`: one `TTSPolicy.step(obs, span=need)` per query, a decision step when any of its control
  steps is one; the strategy decides the first action, and the policy's chunk head
  (`sample_chunk`) adds rows 1..need-1 for the same observation and the executed trace;
- `hold`: one `TTSPolicy.step(obs, span=need)`, its action held over the chunk.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from typing import Any, Literal

import numpy as np

from etts.types import Observation, Prompt, StepRecord

Fill = Literal["policy", "hold", "rollout", "head"]
FILLS = ("policy", "hold", "rollout", "head")
StateModel = Callable[[np.ndarray, np.ndarray], np.ndarray]
"""(state, action) -> the state one control step later (`etts.policies.conventions.ChunkRollout.advance`)."""


def chunk_of(rec: StepRecord) -> np.ndarray:
    """The (H, D) rows of a step's executed action ((1, D) for a single action)."""
    actions = np.asarray(rec.decision.action)
    if actions.ndim == 1:
        actions = actions[None, :]
    if actions.ndim != 2 or actions.shape[0] == 0:
        raise RuntimeError(f"the policy returned an action of shape {actions.shape}; expected (D,) or (H, D)")
    return actions


def fill_chunk(
    tts: Any, obs: Observation, need: int, fill: Fill, advance: StateModel | None = None,
) -> tuple[list[StepRecord], np.ndarray, Fill]:
    """The step records and the (≥ need, D) actions of one query, and the fill used (`policy` is
    reported as `hold` when a short chunk had to be held).

    Args:
        tts: the `TTSPolicy` (or anything with its `step(obs, span)`).
        obs: the query's observation.
        need: actions the client executes per query.
        fill: how a policy with fewer actions per observation is filled (see the module doc).
        advance: the state model of `rollout`.
    """
    if fill == "rollout":
        if advance is None:
            raise ValueError("chunk fill 'rollout' needs a state model")
        recs: list[StepRecord] = []
        rows: list[np.ndarray] = []
        for k in range(need):
            if k:
                obs = replace(obs, state=advance(np.asarray(obs.state), rows[-1]), step=obs.step + 1)
            recs.append(tts.step(obs, span=1))
            rows.append(chunk_of(recs[-1])[0])
        return recs, np.stack(rows), fill
    rec = tts.step(obs, span=need)
    if fill == "head":
        return [rec], head_rows(tts, obs, rec, need), fill
    actions = chunk_of(rec)
    if actions.shape[0] < need:  # a per-step policy: hold its (last) action over the chunk
        return [rec], np.concatenate([actions, np.repeat(actions[-1:], need - actions.shape[0], axis=0)]), "hold"
    return [rec], actions, "policy"


def head_rows(tts: Any, obs: Observation, rec: StepRecord, need: int) -> np.ndarray:
    """The executed action, then the policy's chunk head's rows for the same observation, the
    executed trace and the prompt it was sampled under (the feedback of the batch before)."""
    policy = getattr(tts, "policy", None)
    sample_chunk = getattr(policy, "sample_chunk", None)
    if sample_chunk is None:
        raise RuntimeError(f"chunk_fill 'head' needs a policy with sample_chunk, not {type(policy).__name__}")
    pair = rec.decision.pair
    fb = next((f.text for f in rec.decision.feedback if f.batch == pair.batch - 1 and f.text), "")
    prompt = Prompt(obs.instruction, feedback=fb, previous_reasoning=None) if fb else Prompt(obs.instruction)
    rng = getattr(tts, "rng", None)
    rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(getattr(tts, "seed", 0))
    return np.asarray(sample_chunk(obs, prompt, pair.reasoning, chunk_of(rec)[0], need, rng))


def resolve_fill(fill: str, need: int, policy: Any, advance: StateModel | None) -> Fill:
    """The fill a query of `need` actions gets: `policy` when the policy's chunk is long enough
    (or its length unknown), else `fill`; `auto` is `head` for a policy with a chunk head, else
    `rollout` with a state model, else `hold`. A `head` fill loads the policy's chunk head."""
    horizon = getattr(policy, "action_horizon", None)
    if need <= 1 or horizon is None or horizon >= need:
        return "policy"
    if fill == "auto":
        loader = getattr(policy, "load_chunk_head", None)
        if loader is not None:
            try:
                loader(need)
                return "head"
            except ValueError:
                pass
        return "rollout" if advance is not None else "hold"
    if fill not in FILLS:
        raise ValueError(f"unknown chunk fill {fill!r} (allowed: auto, {', '.join(FILLS)})")
    if fill == "head":
        loader = getattr(policy, "load_chunk_head", None)
        if loader is None:
            raise ValueError(f"chunk fill 'head' needs a policy with a chunk head, not {type(policy).__name__}")
        loader(need)
    if fill == "rollout" and advance is None:
        raise ValueError("chunk fill 'rollout' needs a state model for the env")
    return fill  # type: ignore[return-value]
