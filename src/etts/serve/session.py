"""One client connection's episodes: a `TTSPolicy` over the shared models, and the reply it sends.

Action chunks: every reply holds at least the embodiment's `action_chunk` (H) actions. A policy
that declares fewer (`action_horizon`, the embedded policy: 1) has them filled as the mapping's
`chunk_fill` says (`policy`, `hold`, `rollout`, `head`: `etts.engine.chunks`, which `etts run
--replan H` fills the same way); the reply's `etts.chunk` says which.

Episodes: a connection's first frame starts an episode with the config's seed; a `reset` control
frame starts one with the client's seed; and for clients that never send one (openpi's examples),
a frame that crosses the embodiment's `EpisodeBoundary` (a new prompt, a jump of the state) starts
one with a seed derived from the config's seed and the episode number.
"""

from __future__ import annotations

import math
from typing import Any, Protocol

import numpy as np

from etts.engine.chunks import Fill, fill_chunk
from etts.engine.tts_policy import TTSPolicy
from etts.serve.mapping import ObsMapping, to_observation
from etts.types import Candidate, Observation, StepRecord


class SteppablePolicy(Protocol):
    """What the server drives: `TTSPolicy`'s `reset(seed)` / `step(obs) -> StepRecord`."""

    def reset(self, seed: int | None = None) -> None: ...

    def step(self, obs: Observation, span: int | None = None) -> StepRecord: ...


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
    """The state of one connection: its policy, the last seed, steps since reset, episode boundaries.

    Args:
        policy: the connection's policy (see `session_policy`).
        mapping: how request dicts map to observations, the chunk length and episode boundaries.
        auto_episodes: detect episode boundaries (`mapping.episodes`) until the client sends a reset.
    """

    def __init__(self, policy: SteppablePolicy, mapping: ObsMapping, auto_episodes: bool = True) -> None:
        self.policy = policy
        self.mapping = mapping
        self.auto_episodes = auto_episodes
        self.steps = 0
        self.last_steps = 0  # steps of the episode before the latest reset
        self.episodes = 0
        self.seed: int | None = None
        self.new_episode: str | None = None  # why the latest frame started an episode
        self._last: tuple[str, np.ndarray] | None = None

    def reset(self, seed: int | None = None, by_client: bool = True) -> dict[str, Any]:
        """Starts a new episode (None: the config's seed); returns the acknowledgement.

        A reset the client asked for hands episode boundaries to the client from then on.
        """
        self.policy.reset(seed)
        self.last_steps = self.steps
        self.seed, self.steps = seed, 0
        self.episodes += 1
        self._last = None
        if by_client:
            self.auto_episodes = False
        return {"__ack__": "reset", "seed": seed, "episode": self.episodes}

    def observe(self, frame: Any) -> Observation:
        """Maps a request to an `Observation` (raises `ObservationError`), starting an episode first
        when the frame crosses the embodiment's episode boundary."""
        obs = to_observation(frame, self.mapping, self.steps)
        self.new_episode = self._boundary(obs) if self.auto_episodes and self.episodes else None
        if self.new_episode:
            self.reset(self._auto_seed(), by_client=False)
            obs = to_observation(frame, self.mapping, self.steps)
        self._last = (obs.instruction, np.array(obs.state, dtype=np.float64))
        return obs

    def _boundary(self, obs: Observation) -> str | None:
        if self._last is None:
            return None
        b, (prompt, state) = self.mapping.episodes, self._last
        if b.prompt and obs.instruction != prompt:
            return "prompt"
        now = np.asarray(obs.state, dtype=np.float64)
        if b.state_jump > 0 and now.shape == state.shape:
            dims = list(b.state_dims) or slice(None)
            if float(np.linalg.norm(now[dims] - state[dims])) > b.state_jump:
                return "state_jump"
        return None

    def _auto_seed(self) -> int | None:
        base = getattr(self.policy, "seed", None)
        if base is None:
            return None
        return int(np.random.SeedSequence([int(base), self.episodes]).generate_state(1)[0])

    def infer(self, obs: Observation) -> dict[str, Any]:
        """Runs one reply's steps; the reply holds `actions` as an (H, D) chunk and the summary."""
        recs, actions, fill = fill_chunk(self.policy, obs, self.mapping.action_chunk, self.fill,
                                         self.mapping.rollout.advance)
        self.steps = obs.step + actions.shape[0]
        shown = next((r for r in recs if r.is_decision_step), recs[0])
        summary = decision_summary(shown)
        summary.update(chunk=fill, chunk_modes=[r.decision.mode for r in recs],
                       episode=self.episodes, new_episode=self.new_episode)
        return {"actions": actions, "etts": summary}

    @property
    def fill(self) -> Fill:
        """`policy`, or the mapping's `chunk_fill` for a policy declaring fewer actions than needed."""
        return chunk_fill(self.mapping, getattr(getattr(self.policy, "policy", None), "action_horizon", None))


def chunk_fill(mapping: ObsMapping, policy_horizon: int | None) -> Fill:
    """How replies are filled: `policy` (its own chunk; held if a reply comes short) unless the
    policy declares fewer actions than `mapping.action_chunk`, then `mapping.chunk_fill` (an
    unresolved `auto`: `rollout`, or `hold` without a rollout model)."""
    if mapping.action_chunk > 1 and policy_horizon is not None and policy_horizon < mapping.action_chunk:
        if mapping.chunk_fill == "auto":  # not resolved by a server (`etts.serve.build.resolve_fill`)
            return "rollout" if mapping.rollout.check() is None else "hold"
        return mapping.chunk_fill
    return "policy"
