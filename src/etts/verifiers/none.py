"""`type: none` for each verifier-side section: the module is switched off."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from etts.registry import ACTION_VERIFIERS, ADVISORS, REASONING_VERIFIERS
from etts.verifiers.base import ActionVerifierConfig, AdvisorConfig, ReasoningVerifierConfig


@REASONING_VERIFIERS.register("none")
@dataclass
class NoReasoningVerifier(ReasoningVerifierConfig):
    """No reasoning verifier: S_c = 1 for every trace."""

    def build(self, **context: Any) -> None:
        return None

    def reads_history(self) -> bool:
        return False


@ACTION_VERIFIERS.register("none")
@dataclass
class NoActionVerifier(ActionVerifierConfig):
    """No action verifier: Ŝ_a = 1 for every action."""

    def build(self, **context: Any) -> None:
        return None


@ADVISORS.register("none")
@dataclass
class NoAdvisor(AdvisorConfig):
    """No feedback advisor: rejected batches are resampled with the plain instruction."""

    def build(self, **context: Any) -> None:
        return None

    def reads_history(self) -> bool:
        return False
