"""The policy config base: `policy: {type: <name>, ...}` selects a registered subclass."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from etts.config import ComponentConfig
from etts.protocols import ReasoningPolicy
from etts.registry import POLICIES


@dataclass
class PolicyConfig(ComponentConfig):
    """Base of policy configs; `build()` returns an `etts.protocols.ReasoningPolicy`."""

    registry = POLICIES

    def build(self, **context: Any) -> ReasoningPolicy:  # pragma: no cover - abstract
        raise NotImplementedError
