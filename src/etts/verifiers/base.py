"""Config bases for the three verifier-side components.

YAML sections: `verifier:` (reasoning verifier), `action_verifier:`, `advisor:`. Each selects a
registered subclass by `type:`; `type: none` switches the module off.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from etts.config import ComponentConfig
from etts.protocols import ActionVerifier, FeedbackAdvisor, ReasoningVerifier
from etts.registry import ACTION_VERIFIERS, ADVISORS, REASONING_VERIFIERS


@dataclass
class ReasoningVerifierConfig(ComponentConfig):
    """Base of reasoning-verifier configs; `build()` returns a ReasoningVerifier or None."""

    registry = REASONING_VERIFIERS

    def build(self, **context: Any) -> ReasoningVerifier | None:  # pragma: no cover - abstract
        raise NotImplementedError

    def reads_history(self) -> bool:
        """Whether the component built from this config reads the history buffer H_t (its
        `uses_history`); `etts config --explain` says so, and only what is read is counted."""
        return True


@dataclass
class ActionVerifierConfig(ComponentConfig):
    """Base of action-verifier configs; `build()` returns an ActionVerifier or None."""

    registry = ACTION_VERIFIERS

    def build(self, **context: Any) -> ActionVerifier | None:  # pragma: no cover - abstract
        raise NotImplementedError


@dataclass
class AdvisorConfig(ComponentConfig):
    """Base of feedback-advisor configs; `build()` returns a FeedbackAdvisor or None."""

    registry = ADVISORS

    def build(self, **context: Any) -> FeedbackAdvisor | None:  # pragma: no cover - abstract
        raise NotImplementedError

    def reads_history(self) -> bool:
        """Whether the component built from this config reads the history buffer H_t (its
        `uses_history`); `etts config --explain` says so, and only what is read is counted."""
        return True
