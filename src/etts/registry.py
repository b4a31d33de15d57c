"""Name -> component-config registries.

Each registered object is a config dataclass (see `etts.config.ComponentConfig`) whose `build()`
returns the component. Registering never imports heavy dependencies: those are imported inside
`build()`.
"""

from __future__ import annotations

import difflib
import importlib
import logging
from collections.abc import Callable, Iterator
from typing import Any, ClassVar, Generic, Protocol, TypeVar

T = TypeVar("T")

log = logging.getLogger(__name__)


class Component(Protocol):
    """What every registry holds (as classes): a config whose `build(**context)` makes the component.

    `etts.config.ComponentConfig` is the base class that satisfies it; `Registry.register` sets `type`.
    """

    type: ClassVar[str]

    def build(self, **context: Any) -> Any: ...


class RegistryError(KeyError):
    """Raised for unknown or duplicate registry names; `str()` is the user-facing message."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""


class Registry(Generic[T]):
    """A named collection of component configs of one kind.

    Args:
        kind: human name of the kind, used in messages ("strategy", "policy", ...).
    """

    def __init__(self, kind: str) -> None:
        self.kind = kind
        self._items: dict[str, T] = {}

    def register(self, name: str) -> Callable[[T], T]:
        """Decorator registering `obj` under `name`; a duplicate name is an error."""

        def deco(obj: T) -> T:
            if name in self._items and self._items[name] is not obj:
                raise RegistryError(f"{self.kind} '{name}' is already registered by {self._items[name]!r}")
            self._items[name] = obj
            obj.type = name  # type: ignore[attr-defined]
            return obj

        return deco

    def get(self, name: str) -> T:
        """Returns the entry for `name`, or raises with the closest names as suggestions."""
        load_builtins()
        if name in self._items:
            return self._items[name]
        close = difflib.get_close_matches(name, list(self._items), n=3, cutoff=0.5)
        hint = f"; did you mean {' or '.join(repr(c) for c in close)}?" if close else ""
        raise RegistryError(
            f"unknown {self.kind} '{name}'{hint} (registered: {', '.join(sorted(self._items)) or 'none'})"
        )

    def names(self) -> list[str]:
        load_builtins()
        return sorted(self._items)

    def __contains__(self, name: object) -> bool:
        load_builtins()
        return name in self._items

    def __iter__(self) -> Iterator[str]:
        return iter(self.names())


#: a registry of component config classes
ComponentRegistry = Registry[type[Component]]

STRATEGIES: ComponentRegistry = Registry("strategy")
POLICIES: ComponentRegistry = Registry("policy")
REASONING_VERIFIERS: ComponentRegistry = Registry("reasoning verifier")
ACTION_VERIFIERS: ComponentRegistry = Registry("action verifier")
ADVISORS: ComponentRegistry = Registry("feedback advisor")
ENVS: ComponentRegistry = Registry("env")

# Light modules whose import registers built-in components. They must not import torch,
# transformers, vllm, mujoco or ray at module level.
BUILTIN_MODULES = (
    "etts.engine.strategies",
    "etts.envs.tabletop",
    "etts.envs.buttons",
    "etts.envs.libero",
    "etts.envs.libero.plus",
    "etts.envs.simpler",
    "etts.policies.tabletop",
    "etts.policies.buttons",
    "etts.policies.simpler_expert",
    "etts.policies.ecot",
    "etts.policies.molmoact",
    "etts.policies.er1",
    "etts.policies.composed",
    "etts.policies.openpi",
    "etts.policies.embedded",
    "etts.policies.grounded",
    "etts.verifiers.scripted",
    "etts.verifiers.buttons",
    "etts.verifiers.libero_oracle",
    "etts.verifiers.plan_grounded",
    "etts.verifiers.consistency",
    "etts.verifiers.none",
    "etts.verifiers.vlm",
    "etts.verifiers.reward_model",
)

_loaded = False


def load_builtins() -> None:
    """Imports the built-in component modules (once) so that their registrations exist."""
    global _loaded
    if _loaded:
        return
    _loaded = True
    for mod in BUILTIN_MODULES:
        importlib.import_module(mod)
    load_plugins()


def load_plugins(group: str = "etts.plugins") -> list[str]:
    """Imports third-party plugins (`[project.entry-points."etts.plugins"]`); returns those that failed.

    A plugin that fails to import must not break the core: the failure is logged as a warning
    naming the entry point and the error, and the other plugins still load.
    """
    from importlib.metadata import entry_points

    failed = []
    for ep in entry_points(group=group):
        try:
            ep.load()
        except Exception as e:  # any plugin error is reported, none is fatal
            log.warning("etts plugin %r (%s) failed to load: %s: %s", ep.name, ep.value, type(e).__name__, e)
            failed.append(ep.name)
    return failed
