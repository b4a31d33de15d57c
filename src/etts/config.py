"""Typed, validated configuration: dataclasses, YAML files with `include:`, dotted overrides.

A config is a tree of dataclasses. Polymorphic sections (`strategy`, `policy`, `env`, ...) are
`ComponentConfig` subclasses registered by name; YAML selects one with `type:`. Every error names
the dotted key and what is allowed, e.g. ``strategy.epsilon must be in [0, 1], got 1.5``.
"""

from __future__ import annotations

import copy
import dataclasses
import difflib
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, ClassVar, Literal, TypeVar, get_args, get_origin, get_type_hints

import yaml

from etts.registry import Registry, RegistryError

C = TypeVar("C")


class ConfigError(ValueError):
    """A malformed config; the message names the key and the allowed values."""


def knob(
    default: Any = dataclasses.MISSING,
    *,
    ge: float | None = None,
    le: float | None = None,
    gt: float | None = None,
    lt: float | None = None,
    doc: str = "",
    default_factory: Any = dataclasses.MISSING,
) -> Any:
    """A dataclass field with a numeric range check and a doc string for `etts config --explain`."""
    meta = {"ge": ge, "le": le, "gt": gt, "lt": lt, "doc": doc}
    if default_factory is not dataclasses.MISSING:
        return dataclasses.field(default_factory=default_factory, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


@dataclasses.dataclass
class ComponentConfig:
    """Base of registered component configs; `type` is set by `Registry.register`."""

    type: ClassVar[str] = ""
    registry: ClassVar[Registry | None] = None

    def build(self, **context: Any) -> Any:  # pragma: no cover - abstract
        raise NotImplementedError(f"{type(self).__name__}.build")


def _range_message(key: str, meta: Mapping[str, Any], value: float) -> str | None:
    ge, le, gt, lt = meta.get("ge"), meta.get("le"), meta.get("gt"), meta.get("lt")
    bad = (
        (ge is not None and value < ge)
        or (le is not None and value > le)
        or (gt is not None and value <= gt)
        or (lt is not None and value >= lt)
    )
    if not bad:
        return None
    lo = f"[{ge:g}" if ge is not None else (f"({gt:g}" if gt is not None else "(-inf")
    hi = f"{le:g}]" if le is not None else (f"{lt:g})" if lt is not None else "inf)")
    return f"{key} must be in {lo}, {hi}, got {value:g}"


def _type_name(tp: Any) -> str:
    origin = get_origin(tp)
    if origin is Literal:
        return " | ".join(repr(a) for a in get_args(tp))
    if origin in (typing.Union, types.UnionType):
        return " | ".join(_type_name(a) for a in get_args(tp))
    if tp is type(None):
        return "null"
    return getattr(tp, "__name__", str(tp))


def _coerce(tp: Any, value: Any, key: str) -> Any:
    """Converts a YAML value to the annotated type, or raises ConfigError naming `key`."""
    origin = get_origin(tp)
    if tp is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        args = get_args(tp)
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _coerce(arg, value, key)
            except ConfigError as e:
                errors.append(str(e))
        raise ConfigError(errors[0] if len(errors) == 1 else f"{key} must be {_type_name(tp)}, got {value!r}")
    if origin is Literal:
        allowed = get_args(tp)
        if value not in allowed:
            close = difflib.get_close_matches(str(value), [str(a) for a in allowed], n=1, cutoff=0.5)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise ConfigError(
                f"{key} must be one of {', '.join(repr(a) for a in allowed)}, got {value!r}{hint}"
            )
        return value
    if origin in (list, tuple) or tp in (list, tuple):
        if isinstance(value, str | bytes) or not isinstance(value, list | tuple):
            raise ConfigError(f"{key} must be a list, got {value!r}")
        args = get_args(tp)
        if origin is tuple and len(args) == 2 and args[1] is Ellipsis:
            args = (args[0],)
        item_tp = args[0] if args else Any
        items = [_coerce(item_tp, v, f"{key}[{i}]") for i, v in enumerate(value)]
        return tuple(items) if (origin is tuple or tp is tuple) else items
    if origin is dict or tp is dict:
        if not isinstance(value, Mapping):
            raise ConfigError(f"{key} must be a mapping, got {value!r}")
        args = get_args(tp)
        vt = args[1] if len(args) == 2 else Any
        return {str(k): _coerce(vt, v, f"{key}.{k}") for k, v in value.items()}
    if isinstance(tp, type) and issubclass(tp, ComponentConfig):
        return parse_component(tp, value, key)
    if dataclasses.is_dataclass(tp) and isinstance(tp, type):
        return parse(tp, value, key)
    if tp is bool:
        if isinstance(value, bool):
            return value
        raise ConfigError(f"{key} must be true or false, got {value!r}")
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{key} must be an integer, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{key} must be a number, got {value!r}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key} must be a string, got {value!r}")
        return value
    return value


def parse(cls: type[C], data: Any, key: str = "") -> C:
    """Builds dataclass `cls` from a mapping, validating keys, types and ranges."""
    if data is None:
        data = {}
    if not isinstance(data, Mapping):
        raise ConfigError(f"{key or 'config'} must be a mapping, got {data!r}")
    assert dataclasses.is_dataclass(cls)
    hints = get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    prefix = f"{key}." if key else ""
    for k in data:
        if k == "type" and issubclass(cls, ComponentConfig):
            continue
        if k not in fields:
            close = difflib.get_close_matches(str(k), list(fields), n=1, cutoff=0.6)
            hint = f"; did you mean '{prefix}{close[0]}'?" if close else ""
            allowed = ", ".join(sorted(fields)) or "none"
            raise ConfigError(f"unknown key '{prefix}{k}'{hint} (allowed: {allowed})")
    kwargs = {}
    for name, f in fields.items():
        full = f"{prefix}{name}"
        if name not in data:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise ConfigError(f"missing required key '{full}'")
            continue
        raw = data[name]
        if isinstance(raw, Mapping) and "type" not in raw and f.default_factory is not dataclasses.MISSING:
            default = f.default_factory()
            if isinstance(default, ComponentConfig):  # a partial section refines the default component
                raw = {"type": default.type, **raw}
        value = _coerce(hints[name], raw, full)
        if isinstance(value, int | float) and not isinstance(value, bool):
            msg = _range_message(full, f.metadata, value)
            if msg:
                raise ConfigError(msg)
        kwargs[name] = value
    try:
        return cls(**kwargs)
    except ConfigError:
        raise
    except (TypeError, ValueError) as e:
        raise ConfigError(f"{key or 'config'}: {e}") from e


def parse_component(base: type[C], data: Any, key: str) -> C:
    """Parses a polymorphic section: `type:` picks the registered subclass of `base`."""
    registry = getattr(base, "registry", None)
    if isinstance(data, str):  # shorthand: `strategy: etts`
        data = {"type": data}
    if not isinstance(data, Mapping):
        raise ConfigError(f"{key} must be a mapping with a 'type' key, got {data!r}")
    if registry is None:
        return parse(base, data, key)
    if "type" not in data:
        raise ConfigError(f"{key}.type is required (one of: {', '.join(registry.names())})")
    try:
        cls = registry.get(str(data["type"]))
    except RegistryError as e:
        raise ConfigError(f"{key}.type: {e}") from None
    return parse(cls, data, key)


def to_dict(cfg: Any) -> Any:
    """The plain-data form of a config (with `type` keys), as YAML would hold it."""
    if dataclasses.is_dataclass(cfg) and not isinstance(cfg, type):
        out: dict[str, Any] = {}
        if isinstance(cfg, ComponentConfig):
            out["type"] = cfg.type
        for f in dataclasses.fields(cfg):
            out[f.name] = to_dict(getattr(cfg, f.name))
        return out
    if isinstance(cfg, list | tuple):
        return [to_dict(v) for v in cfg]
    if isinstance(cfg, dict):
        return {k: to_dict(v) for k, v in cfg.items()}
    return cfg


# ----------------------------------------------------------------------------- raw YAML layer


def deep_merge(base: dict[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    """Merges `over` into a copy of `base`; a section whose `type` changes is replaced whole."""
    out = copy.deepcopy(base)
    for k, v in over.items():
        cur = out.get(k)
        if isinstance(v, Mapping) and isinstance(cur, dict):
            if "type" in v and "type" in cur and v["type"] != cur["type"]:
                out[k] = copy.deepcopy(dict(v))
            else:
                out[k] = deep_merge(cur, v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def set_dotted(data: dict[str, Any], dotted: str, value: Any) -> dict[str, Any]:
    """Returns a copy of `data` with `a.b.c` set to `value` (same type-change rule as merge)."""
    keys = dotted.split(".")
    if not all(keys):
        raise ConfigError(f"malformed override key {dotted!r}")
    nested: Any = value
    for k in reversed(keys):
        nested = {k: nested}
    return deep_merge(data, nested)


class _UniqueKeyLoader(yaml.SafeLoader):
    """yaml's safe loader, refusing a mapping that repeats a key (plain YAML keeps the last silently)."""


def _unique_mapping(loader: yaml.SafeLoader, node: yaml.MappingNode, deep: bool = False) -> Any:
    seen: dict[Any, int] = {}
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        if key in seen:
            raise yaml.constructor.ConstructorError(
                None, None, f"duplicate key {key!r} (first on line {seen[key] + 1}); a mapping may hold each key once",
                key_node.start_mark)
        seen[key] = key_node.start_mark.line
    return loader.construct_mapping(node, deep=deep)


_UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _unique_mapping)


def safe_load(text: Any) -> Any:
    """`yaml.safe_load` (of a string or an open file) that refuses duplicate keys."""
    return yaml.load(text, Loader=_UniqueKeyLoader)


def parse_override(text: str) -> tuple[str, Any]:
    """Parses ``key.path=value``; the value is read as YAML (numbers, booleans, lists)."""
    if "=" not in text:
        raise ConfigError(f"override {text!r} must look like key.path=value")
    key, raw = text.split("=", 1)
    key = key.strip().lstrip("-")
    try:
        value = safe_load(raw) if raw.strip() else ""
    except yaml.constructor.ConstructorError as e:
        raise ConfigError(f"override {text!r}: {e.problem}") from None
    except yaml.YAMLError:
        value = raw
    return key, value


BUNDLED_DIR = Path(__file__).parent / "configs"


def resolve_config_path(name: str | Path, relative_to: Path | None = None) -> Path:
    """A config file by path, or by bundled name (`etts`, `ablations/wo_feedback`)."""
    p = Path(name)
    candidates = [p]
    if relative_to is not None and not p.is_absolute():
        candidates.insert(0, relative_to / p)
    stem = str(name).removesuffix(".yaml")
    candidates.append(BUNDLED_DIR / f"{stem}.yaml")
    for c in candidates:
        if c.is_file():
            return c
    known = sorted(str(q.relative_to(BUNDLED_DIR).with_suffix("")) for q in BUNDLED_DIR.rglob("*.yaml"))
    close = difflib.get_close_matches(stem, known, n=2, cutoff=0.5)
    hint = f"; did you mean {' or '.join(repr(c) for c in close)}?" if close else ""
    raise ConfigError(f"config {str(name)!r} not found{hint} (bundled: {', '.join(known)})")


def load_yaml(name: str | Path, relative_to: Path | None = None, _seen: tuple[Path, ...] = ()) -> dict[str, Any]:
    """Loads a YAML config, resolving `include:` (a name or list of names, merged in order).

    A missing include names the file that includes it; a key given twice in one mapping is an error.
    """
    try:
        path = resolve_config_path(name, relative_to).resolve()
    except ConfigError as e:
        if _seen:
            raise ConfigError(f"{_seen[-1]}: include {str(name)!r}: {e}") from None
        raise
    if path in _seen:
        raise ConfigError(f"config include cycle: {' -> '.join(str(p) for p in (*_seen, path))}")
    try:
        with path.open() as f:
            data = safe_load(f) or {}
    except yaml.YAMLError as e:
        raise ConfigError(f"{path}: not valid YAML: {e}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: a config must be a mapping at the top level")
    includes = data.pop("include", [])
    if isinstance(includes, str):
        includes = [includes]
    merged: dict[str, Any] = {}
    for inc in includes:
        merged = deep_merge(merged, load_yaml(inc, path.parent, (*_seen, path)))
    return deep_merge(merged, data)
