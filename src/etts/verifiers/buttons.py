"""History-aware scripted judges for the `tabletop_buttons` env (registered as `buttons_oracle`).

The scene never shows how far the button sequence got, so, like the paper's reasoning verifier
("given the history of executed steps, is this reasoning consistent with the task's progress?"),
these read the progress off the history buffer H_t (`envs.buttons.progress_from_history`): the
sequence from the instruction, the presses from the executed actions replayed on their
observations. The env's own progress is never read. With an empty history (K = 0) the verifier
cannot tell which step is next and scores every button of the sequence alike, and the advisor
can only restate the sequence from its start.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from etts.config import knob
from etts.envs.buttons import next_move, progress_from_history, sequence_of
from etts.registry import ADVISORS, REASONING_VERIFIERS
from etts.types import HistoryEntry, Observation, Reasoning, Rejected
from etts.verifiers.base import AdvisorConfig, ReasoningVerifierConfig
from etts.verifiers.scripted import _noise_rng

UNSURE = 0.5
"""P(yes) for a trace on a button of the sequence when the history cannot tell which is next."""


def next_button(obs: Observation, instruction: str, history: Sequence[HistoryEntry]) -> str | None:
    """The sequence's next button as the history shows it, or None when it shows nothing."""
    seq = sequence_of(instruction)
    if not seq:
        return None
    progress = progress_from_history(history, seq, float(obs.privileged["max_delta"]))
    return None if progress is None else seq[min(progress, len(seq) - 1)]


@REASONING_VERIFIERS.register("buttons_oracle")
@dataclass
class ButtonsReasoningOracleConfig(ReasoningVerifierConfig):
    """P(yes) high for a trace on the next button as H_t shows it, low otherwise.

    Attributes:
        noise: std of Gaussian noise added to P(yes).
    """

    noise: float = knob(0.05, ge=0.0)
    seed: int = 0

    def build(self, **context: Any) -> ButtonsReasoningOracle:
        return ButtonsReasoningOracle(self.noise, self.seed)


class ButtonsReasoningOracle:
    """Implements `etts.protocols.ReasoningVerifier`; reads the history (`uses_history`)."""

    uses_history = True

    def __init__(self, noise: float, seed: int) -> None:
        self.noise, self.seed = noise, seed

    def score(
        self, obs: Observation, instruction: str, reasonings: Sequence[Reasoning], history: Sequence[HistoryEntry]
    ) -> np.ndarray:
        seq = sequence_of(instruction)
        expected = next_button(obs, instruction, history)
        out = []
        for r in reasonings:
            target = r.fields.get("target")
            if expected is None:
                p = UNSURE if target in seq else 0.1
            elif target == expected:
                point = np.asarray(r.fields.get("target_point", (9.0, 9.0)))
                p = 0.9 - 3.0 * float(np.linalg.norm(point - np.asarray(obs.privileged["buttons"][expected])))
            else:
                p = 0.1
            out.append(p + _noise_rng(self.seed, obs.step, r.text.encode()).normal(0.0, self.noise))
        return np.clip(np.asarray(out), 0.01, 0.99)


@ADVISORS.register("buttons_oracle")
@dataclass
class ButtonsAdvisorOracleConfig(AdvisorConfig):
    """Names the next button as H_t shows it (the sequence's first without history) and the move."""

    def build(self, **context: Any) -> ButtonsAdvisorOracle:
        return ButtonsAdvisorOracle()


class ButtonsAdvisorOracle:
    """Implements `etts.protocols.FeedbackAdvisor`; reads the history (`uses_history`)."""

    uses_history = True

    def feedback(self, rejected: Rejected) -> str:
        obs, instruction, pair, history = rejected.obs, rejected.instruction, rejected.pair, rejected.history
        seq = sequence_of(instruction)
        expected = next_button(obs, instruction, history)
        if expected is None:
            return (f"Press the buttons in order, starting with the {seq[0]} button. "
                    f"It should {next_move(obs, seq[0])}.") if seq else ""
        if pair.reasoning.fields.get("target") != expected:
            done = seq[: seq.index(expected)]
            note = f" ({', '.join(f'the {b} button' for b in done)} already pressed)" if done else ""
            return f"Press the {expected} button next{note}. It should {next_move(obs, expected)}."
        return f"The step is right but the motion is imprecise. Aim exactly at the {expected} button and {next_move(obs, expected)}."
