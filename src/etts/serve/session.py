"""One client connection's episode: a `TTSPolicy` over the shared models, and the reply it sends."""

from __future__ import annotations

import math
from typing import Any, Protocol

import numpy as np

from etts.engine.tts_policy import TTSPolicy
from etts.serve.mapping import ObsMapping, to_observation
from etts.types import Candidate, Observation, StepRecord


class SteppablePolicy(Protocol):
    """What the server drives: `TTSPolicy`'s `reset(seed)` / `step(obs) -> StepRecord`."""

    def reset(self, seed: int | None = None) -> None: ...

    def step(self, obs: Observation) -> StepRecord: ...


def session_policy(template: TTSPolicy) -> TTSPolicy:
    """A fresh `TTSPolicy` (own history, generator, step count) sharing `template`'s models.

    Models are loaded once by the server; each connection gets its own episode state.
    """
    c = template.components
    return TTSPolicy(
        policy=c.policy, strategy=template.strategy, reasoning_verifier=c.reasoning_verifier,
        action_verifier=c.action_verifier, advisor=c.advisor, seed=template.seed,
    )


def _num(x: float | None) -> float:
    return math.nan if x is None else float(x)


def _scores(cands: tuple[Candidate, ...], attr: str) -> np.ndarray:
    return np.array([_num(getattr(c, attr)) for c in cands], dtype=np.float64)


def decision_summary(rec: StepRecord) -> dict[str, Any]:
    """The reply's `etts` entry: how the executed action was chosen (scores are NaN when unused)."""
    d = rec.decision
    ex = d.candidates[d.executed]
    return {
        "step": rec.step,
        "is_decision_step": rec.is_decision_step,
        "mode": d.mode,
        "batches": d.batches,
        "executed": d.executed,
        "num_candidates": len(d.candidates),
        "score": _num(ex.score),
        "s_c": _num(ex.s_c),
        "s_a": _num(ex.s_a),
        "s_a_hat": _num(ex.s_a_hat),
        "reasoning": ex.pair.reasoning.text,
        "feedback": [f.text or "" for f in d.feedback],
        "candidates": {k: _scores(d.candidates, k) for k in ("score", "s_c", "s_a", "s_a_hat")},
        "calls": {k: int(v) for k, v in rec.calls.items()},
        "timing_ms": {k: float(v) * 1e3 for k, v in rec.timings.items()},
    }


class Session:
    """The state of one connection: its policy, the last seed, and steps since reset.

    Args:
        policy: the connection's policy (see `session_policy`).
        mapping: how request dicts map to observations.
    """

    def __init__(self, policy: SteppablePolicy, mapping: ObsMapping) -> None:
        self.policy = policy
        self.mapping = mapping
        self.steps = 0
        self.episodes = 0
        self.seed: int | None = None

    def reset(self, seed: int | None = None) -> dict[str, Any]:
        """Starts a new episode (None: the config's seed); returns the acknowledgement."""
        self.policy.reset(seed)
        self.seed, self.steps = seed, 0
        self.episodes += 1
        return {"__ack__": "reset", "seed": seed, "episode": self.episodes}

    def observe(self, frame: Any) -> Observation:
        """Maps a request to an `Observation` (raises `ObservationError`)."""
        return to_observation(frame, self.mapping, self.steps)

    def infer(self, obs: Observation) -> dict[str, Any]:
        """Runs one control step; the reply holds `actions` as an (H, D) chunk and the summary."""
        rec = self.policy.step(obs)
        actions = np.asarray(rec.decision.action)
        if actions.ndim == 1:
            actions = actions[None, :]  # openpi clients index a chunk: actions[:replan_steps]
        if actions.ndim != 2:
            raise RuntimeError(f"the policy returned an action of shape {actions.shape}; expected (D,) or (H, D)")
        self.steps = obs.step + actions.shape[0]
        return {"actions": actions, "etts": decision_summary(rec)}
