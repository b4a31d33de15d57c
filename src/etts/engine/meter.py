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
from etts.types import HistoryEntry, Observation, Prompt, Reasoning, Rejected, Scores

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
    history buffer H_t was read: `history_pairs` (executed pairs read, summed over the calls of
    the verifier and the advisor; a component whose `uses_history` is false reads none) and
    `history_images` (past observations sent as images, for components that say so through
    `sends_history_images`).
    """

    def __init__(self, components: Components, meter: Meter) -> None:
        self.c = components
        self.meter = meter
        # id(scored object) -> (the object, kept alive so its id stays unique; item -> note)
        self._failed: dict[int, tuple[Any, dict[int, str]]] = {}

    def _checked(self, out: Any, n: int, component: str, key: Any, per_item: bool, fail_value: float) -> np.ndarray:
        """The values of a verifier's output; its failures (flagged or non-finite) remembered for `failures`."""
        scores = out if isinstance(out, Scores) else Scores.all_ok(np.asarray(out, dtype=float))
        values = np.asarray(scores.values, dtype=float)
        if values.shape != (n,):
            raise RuntimeError(f"{component.replace('_', ' ')} returned shape {values.shape}, expected ({n},)")
        notes: dict[int, str] = {}
        for k in range(n):
            if not bool(scores.ok[k]):
                notes[k] = scores.notes[k] or "failed"
            elif not np.isfinite(values[k]):
                notes[k] = f"non-finite score {values[k]}"
        if per_item:  # the latest score of an object is what its candidates carry
            for k in range(n):
                if k in notes:
                    self._failed[id(key[k])] = (key[k], {0: notes[k]})
                else:
                    self._failed.pop(id(key[k]), None)
        elif notes:
            self._failed[id(key)] = (key, notes)
        if notes:
            values = values.copy()
            values[list(notes)] = fail_value
            self.meter.calls[f"{component}_failures"] += len(notes)
        return values

    def failures(self, reasoning: Reasoning | None, actions: np.ndarray | None = None, index: int = 0) -> dict[str, str]:
        """component -> note for the failed scores of the candidate (`reasoning`, `actions[index]`):
        `actions` is the batch exactly as passed to `score_actions`."""
        out: dict[str, str] = {}
        if reasoning is not None and (hit := self._failed.get(id(reasoning))) and hit[0] is reasoning:
            out["reasoning_verifier"] = hit[1][0]
        if actions is not None and (hit := self._failed.get(id(actions))) and hit[0] is actions and index in hit[1]:
            out["action_verifier"] = hit[1][index]
        return out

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
        """S_c per trace; 1.0 for every trace when the reasoning verifier is off.

        A failed score (flagged by the verifier or not finite) is 0 and is remembered: the
        candidates of the trace carry it (`failures`), and `reasoning_verifier_failures` counts it.
        """
        if self.c.reasoning_verifier is None:
            return np.ones(len(reasonings))
        with self.meter.time("reasoning_verifier"):
            out = self.c.reasoning_verifier.score(obs, instruction, reasonings, history)
        s = self._checked(out, len(reasonings), "reasoning_verifier", reasonings, True, 0.0)
        self.meter.calls["reasoning_verifier"] += len(reasonings)
        self.meter.calls["reasoning_verifier_calls"] += 1
        if history and getattr(self.c.reasoning_verifier, "uses_history", True):
            sends = getattr(self.c.reasoning_verifier, "sends_history_images", None)
            self.meter.calls["history_pairs"] += len(history) * len(reasonings)
            if sends is not None:
                self.meter.calls["history_images"] += len(history) * sum(bool(sends(r)) for r in reasonings)
        return np.clip(s, 0.0, 1.0)

    def score_actions(
        self, obs: Observation, instruction: str, reasoning: Reasoning | None, actions: np.ndarray
    ) -> np.ndarray | None:
        """Raw S_a for a batch in one call; None when the action verifier is off.

        A failed score is -inf (never selected over a verdict) and is remembered like S_c's.
        """
        if self.c.action_verifier is None:
            return None
        with self.meter.time("action_verifier"):
            out = self.c.action_verifier.score(obs, instruction, reasoning, actions)
        s = self._checked(out, len(actions), "action_verifier", actions, False, -np.inf)
        self.meter.calls["action_verifier"] += 1
        self.meter.calls["action_verifier_items"] += len(actions)
        return s

    def calibration(self) -> Any:
        """The action verifier's fitted Ŝ_a calibration (`etts.calibration.Calibration`), if any."""
        return getattr(self.c.action_verifier, "calibration", None)

    def feedback(self, rejected: Rejected) -> str | None:
        """Raw feedback text, or None when the advisor is off or has nothing to add."""
        if self.c.advisor is None:
            return None
        with self.meter.time("feedback"):
            raw = self.c.advisor.feedback(rejected)
        self.meter.calls["feedback"] += 1
        history = rejected.history
        if history and getattr(self.c.advisor, "uses_history", True):
            self.meter.calls["history_pairs"] += len(history)
            sends = getattr(self.c.advisor, "sends_history_images", None)
            if sends is not None and sends():
                self.meter.calls["history_images"] += len(history)
        return raw if isinstance(raw, str) or raw is None else ""
