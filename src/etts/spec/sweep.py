"""`sweep:` — expand one arm into a grid of arms over config values (the paper's parameter analyses).

Two kinds of axis, combined as a grid (cartesian product, in key order)::

    sweep:
      strategy.epsilon: [0.1, 0.2, 0.3]            # a dotted key: one value per point
      ratio:                                        # any other name: each value is a mapping of
        - {strategy.reasoning_samples: 10, strategy.action_samples: 50}   # overrides set together
        - {strategy.reasoning_samples: 30, strategy.action_samples: 30}

The arm `etts` swept over the first axis becomes `etts[epsilon=0.1]`, `etts[epsilon=0.2]`, ...;
a mapping value is labelled by its values joined with `/` (`etts[ratio=10/50]`).
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from etts.config import ConfigError


@dataclass(frozen=True)
class SweepPoint:
    """One point of a sweep grid.

    Attributes:
        label: `axis=value` pairs joined by commas (the arm-name suffix).
        values: axis name -> value (a number or string for plots; mapping axes give their label).
        overrides: dotted config key -> value to apply to the arm.
    """

    label: str
    values: dict[str, Any] = field(default_factory=dict)
    overrides: dict[str, Any] = field(default_factory=dict)


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:g}"
    if isinstance(v, list | tuple):
        return "/".join(_fmt(x) for x in v)
    return str(v)


def _axis(key: str, values: Any) -> tuple[str, list[tuple[Any, dict[str, Any]]]]:
    """(axis name, [(value for plots, overrides)]) for one `sweep:` entry."""
    if not isinstance(values, list | tuple) or not values:
        raise ConfigError(f"sweep.{key} must be a non-empty list of values, got {values!r}")
    mappings = [isinstance(v, Mapping) for v in values]
    if any(mappings) and not all(mappings):
        raise ConfigError(f"sweep.{key}: either every value is a mapping of overrides or none is")
    if all(mappings):
        points = []
        for i, v in enumerate(values):
            if not v:
                raise ConfigError(f"sweep.{key}[{i}] is an empty mapping")
            bad = [k for k in v if not isinstance(k, str) or not k]
            if bad:
                raise ConfigError(f"sweep.{key}[{i}]: override keys must be dotted config keys, got {bad}")
            points.append(("/".join(_fmt(x) for x in v.values()), dict(v)))
        return key, points
    if "." not in key:
        raise ConfigError(
            f"sweep.{key}: a scalar axis must be a dotted config key such as 'strategy.{key}' "
            "(or give a list of override mappings)"
        )
    return key.rsplit(".", 1)[1], [(v, {key: v}) for v in values]


def expand_sweep(sweep: Mapping[str, Any]) -> list[SweepPoint]:
    """Every grid point of a `sweep:` mapping; `[SweepPoint("")]` (one point, no overrides) when empty."""
    if not sweep:
        return [SweepPoint("")]
    axes = [_axis(k, v) for k, v in sweep.items()]
    names = [a for a, _ in axes]
    if len(set(names)) != len(names):
        raise ConfigError(f"sweep: two axes share the short name(s) {sorted({n for n in names if names.count(n) > 1})}")
    out = []
    for combo in itertools.product(*(pts for _, pts in axes)):
        values = {name: value for name, (value, _) in zip(names, combo, strict=True)}
        overrides: dict[str, Any] = {}
        for _, ov in combo:
            overrides.update(ov)
        label = ",".join(f"{n}={_fmt(v)}" for n, v in values.items())
        out.append(SweepPoint(label, values, overrides))
    return out

