"""The env config base: `env: {type: <name>, ...}` in YAML selects a registered subclass."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from etts.config import ComponentConfig
from etts.protocols import Env
from etts.registry import ENVS


@dataclass
class EnvConfig(ComponentConfig):
    """Base of env configs; `build()` returns an `etts.protocols.Env`."""

    registry = ENVS

    def build(self, **context: Any) -> Env:  # pragma: no cover - abstract
        raise NotImplementedError
