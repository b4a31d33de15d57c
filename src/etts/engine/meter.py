"""Counts and times every model call the engine makes, for `StepRecord.calls/timings`."""

from __future__ import annotations

import time
from collections import Counter, defaultdict
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import numpy as np

from etts.protocols import ActionVerifier, FeedbackAdvisor, ReasoningPolicy, ReasoningVerifier
from etts.types import HistoryEntry, JointPair, Observation, Prompt, Reasoning

MODEL_COMPONENTS = ("policy", "reasoning_verifier", "action_verifier", "feedback")


class Meter:
    """Accumulates call counts and wall time per component for one step."""

    def __init__(self) -> None:
        self.calls: Counter[str] = Counter()
        self.timings: defaultdict[str, float] = defaultdict(float)

    @contextmanager
    def time(self, component: str) -> Iterator[None]:
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.timings[component] += time.perf_counter() - t0

    def model_time(self) -> float:
        return sum(self.timings.get(c, 0.0) for c in MODEL_COMPONENTS)


@dataclass
class Components:
    """The models a strategy may call. Verifiers and advisor are optional (module switched off)."""

    policy: ReasoningPolicy
    reasoning_verifier: ReasoningVerifier | None = None
    action_verifier: ActionVerifier | None = None
    advisor: FeedbackAdvisor | None = None


class MeteredCalls:
    """The strategy-facing facade over `Components`: every call is counted and timed.

    Counts: `reasoning_samples` and `action_samples` (samples drawn), `policy_calls`,
    `reasoning_verifier` (traces scored), `reasoning_verifier_calls` (invocations),
    `action_verifier` (batched invocations), `action_verifier_items`, `feedback`; and what of the
    history buffer H_t went in: `history_pairs` (executed pairs shown, summed over the prompts of
    the verifier and the advisor) and `history_images` (past observations sent as images, for
    components that say so through `sends_history_images`).
    """

    def __init__(self, components: Components, meter: Meter) -> None:
        self.c = components
        self.meter = meter

    def sample_reasoning(
        self, obs: Observation, prompt: Prompt, n: int, rng: np.random.Generator
    ) -> list[Reasoning]:
        with self.meter.time("policy"):
            out = self.c.policy.sample_reasoning(obs, prompt, n, rng)
        if len(out) != n:
            raise RuntimeError(f"policy returned {len(out)} reasoning traces, asked for {n}")
        self.meter.calls["policy_calls"] += 1
        self.meter.calls["reasoning_samples"] += n
        return out

    def sample_actions(
        self, obs: Observation, prompt: Prompt, reasoning: Reasoning, n: int, rng: np.random.Generator
    ) -> np.ndarray:
        with self.meter.time("policy"):
            out = np.asarray(self.c.policy.sample_actions(obs, prompt, reasoning, n, rng))
        if out.shape[0] != n:
            raise RuntimeError(f"policy returned {out.shape[0]} actions, asked for {n}")
        self.meter.calls["policy_calls"] += 1
        self.meter.calls["action_samples"] += n
        return out

    def score_reasoning(
        self,
        obs: Observation,
        instruction: str,
        reasonings: Sequence[Reasoning],
        history: Sequence[HistoryEntry],
    ) -> np.ndarray:
        """S_c per trace; 1.0 for every trace when the reasoning verifier is off."""
        if self.c.reasoning_verifier is None:
            return np.ones(len(reasonings))
        with self.meter.time("reasoning_verifier"):
            s = np.asarray(self.c.reasoning_verifier.score(obs, instruction, reasonings, history), dtype=float)
        if s.shape != (len(reasonings),):
            raise RuntimeError(f"reasoning verifier returned shape {s.shape}, expected ({len(reasonings)},)")
        self.meter.calls["reasoning_verifier"] += len(reasonings)
        self.meter.calls["reasoning_verifier_calls"] += 1
        if history:
            sends = getattr(self.c.reasoning_verifier, "sends_history_images", None)
            self.meter.calls["history_pairs"] += len(history) * len(reasonings)
            if sends is not None:
                self.meter.calls["history_images"] += len(history) * sum(bool(sends(r)) for r in reasonings)
        return np.nan_to_num(np.clip(s, 0.0, 1.0), nan=0.0)

    def score_actions(
        self, obs: Observation, instruction: str, reasoning: Reasoning | None, actions: np.ndarray
    ) -> np.ndarray | None:
        """Raw S_a for a batch in one call; None when the action verifier is off."""
        if self.c.action_verifier is None:
            return None
        with self.meter.time("action_verifier"):
            s = np.asarray(self.c.action_verifier.score(obs, instruction, reasoning, actions), dtype=float)
        if s.shape != (len(actions),):
            raise RuntimeError(f"action verifier returned shape {s.shape}, expected ({len(actions)},)")
        self.meter.calls["action_verifier"] += 1
        self.meter.calls["action_verifier_items"] += len(actions)
        return np.nan_to_num(s, nan=-np.inf)

    def calibration(self) -> Any:
        """The action verifier's fitted Ŝ_a calibration (`etts.engine.scoring.Calibration`), if any."""
        return getattr(self.c.action_verifier, "calibration", None)

    def feedback(
        self,
        obs: Observation,
        instruction: str,
        pair: JointPair,
        score: float,
        action_score: float | None,
        history: Sequence[HistoryEntry],
    ) -> str | None:
        """Raw feedback text, or None when the advisor is off."""
        if self.c.advisor is None:
            return None
        with self.meter.time("feedback"):
            raw = self.c.advisor.feedback(obs, instruction, pair, score, action_score, history)
        self.meter.calls["feedback"] += 1
        if history and getattr(self.c.advisor, "uses_history", True):
            self.meter.calls["history_pairs"] += len(history)
            sends = getattr(self.c.advisor, "sends_history_images", None)
            if sends is not None and sends():
                self.meter.calls["history_images"] += len(history)
        return raw if isinstance(raw, str) else ""
