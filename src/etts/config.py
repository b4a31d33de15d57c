"""Typed, validated configuration: dataclasses, YAML files with `include:`, dotted overrides.

A config is a tree of dataclasses. Polymorphic sections (`strategy`, `policy`, `env`, ...) are
`ComponentConfig` subclasses registered by name; YAML selects one with `type:`. Every error names
the dotted key and what is allowed, e.g. ``strategy.epsilon must be in [0, 1], got 1.5``.

Every input is bounded: a number must be finite, an integer must fit in 64 bits, a `seed` (or
`*_seed`) knob must be in [0, 2^63), a strategy may draw at most `MAX_SAMPLES_PER_DECISION`
samples per decision, and a YAML document may be at most `YAML_MAX_BYTES` long,
`YAML_MAX_DEPTH` levels deep and, with its aliases expanded, `YAML_MAX_EXPANDED` nodes and
characters big. Values quoted in error messages are shortened (`show`).
"""

from __future__ import annotations

import copy
import dataclasses
import difflib
import math
import reprlib
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, ClassVar, Literal, TypeVar, get_args, get_origin, get_type_hints

import yaml

from etts.registry import Registry, RegistryError

C = TypeVar("C")

#: Integers are stored as SQLite INTEGER and seed numpy generators: they must be in [-2^63, 2^63).
INT_BOUND = 2**63
#: The most samples one decision may draw (`ComponentConfig.sample_terms`): 100 reasoning
#: batches of 100 actions each, the largest sample scale of the bundled sweeps.
MAX_SAMPLES_PER_DECISION = 10_000
#: Bounds on a YAML config file or `--set` value: its size in bytes, its nesting depth, and its
#: size with every alias expanded (nodes plus scalar characters), so a few lines of nested
#: aliases cannot expand into gigabytes.
YAML_MAX_BYTES = 2**20
YAML_MAX_DEPTH = 64
YAML_MAX_EXPANDED = 4 * 2**20

_SHORT = reprlib.Repr()
_SHORT.maxlevel, _SHORT.maxlist, _SHORT.maxtuple, _SHORT.maxdict = 3, 8, 8, 8
_SHORT.maxstring, _SHORT.maxother = 120, 120


def show(value: Any, limit: int = 200) -> str:
    """`repr(value)`, shortened for an error message: a few items per level, a few levels, `limit` chars."""
    text = _SHORT.repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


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
    #: The samples a decision draws, as a sum of products of integer knobs: `(("reasoning_samples",
    #: "action_samples"),)` is M·N, `(("a",), ("b",))` is a + b. `parse` refuses a config whose
    #: count exceeds `MAX_SAMPLES_PER_DECISION`.
    sample_terms: ClassVar[tuple[tuple[str, ...], ...]] = ()

    def build(self, **context: Any) -> Any:  # pragma: no cover - abstract
        raise NotImplementedError(f"{type(self).__name__}.build")


def _num(x: float) -> str:
    if x == INT_BOUND:
        return "2^63"
    return str(x) if isinstance(x, int) else f"{x:g}"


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
    lo = f"[{_num(ge)}" if ge is not None else (f"({_num(gt)}" if gt is not None else "(-inf")
    hi = f"{_num(le)}]" if le is not None else (f"{_num(lt)})" if lt is not None else "inf)")
    return f"{key} must be in {lo}, {hi}, got {_num(value)}"


def _is_seed(name: str) -> bool:
    return name == "seed" or name.endswith("_seed")


def _range_of(name: str, meta: Mapping[str, Any]) -> Mapping[str, Any]:
    """A field's range: its knob's, or for a seed without one [0, 2^63) (what numpy and the store take)."""
    if _is_seed(name) and all(meta.get(b) is None for b in ("ge", "le", "gt", "lt")):
        return {"ge": 0, "lt": INT_BOUND}
    return meta


def _check_samples(cls: type, kwargs: Mapping[str, Any], prefix: str) -> None:
    """Refuses a config whose `sample_terms` count more than `MAX_SAMPLES_PER_DECISION` samples."""
    terms = getattr(cls, "sample_terms", ())
    if not terms:
        return
    defaults = {f.name: f.default for f in dataclasses.fields(cls)}
    value = {n: kwargs.get(n, defaults.get(n)) for term in terms for n in term}
    if not all(isinstance(v, int) for v in value.values()):
        return
    total = sum(math.prod(value[n] for n in term) for term in terms)
    if total <= MAX_SAMPLES_PER_DECISION:
        return
    names = " + ".join(" × ".join(f"{prefix}{n}" for n in term) for term in terms)
    values = " + ".join(" × ".join(str(value[n]) for n in term) for term in terms)
    raise ConfigError(f"{names} = {values} = {total} samples per decision, over the cap of "
                      f"{MAX_SAMPLES_PER_DECISION} (etts.config.MAX_SAMPLES_PER_DECISION); lower "
                      f"{' or '.join(prefix + n for n in value)}")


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
        raise ConfigError(errors[0] if len(errors) == 1 else f"{key} must be {_type_name(tp)}, got {show(value)}")
    if origin is Literal:
        allowed = get_args(tp)
        if value not in allowed:
            close = difflib.get_close_matches(show(value, 80), [str(a) for a in allowed], n=1, cutoff=0.5)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise ConfigError(
                f"{key} must be one of {', '.join(repr(a) for a in allowed)}, got {show(value)}{hint}"
            )
        return value
    if origin in (list, tuple) or tp in (list, tuple):
        if isinstance(value, str | bytes) or not isinstance(value, list | tuple):
            raise ConfigError(f"{key} must be a list, got {show(value)}")
        args = get_args(tp)
        if origin is tuple and len(args) == 2 and args[1] is Ellipsis:
            args = (args[0],)
        item_tp = args[0] if args else Any
        items = [_coerce(item_tp, v, f"{key}[{i}]") for i, v in enumerate(value)]
        return tuple(items) if (origin is tuple or tp is tuple) else items
    if origin is dict or tp is dict:
        if not isinstance(value, Mapping):
            raise ConfigError(f"{key} must be a mapping, got {show(value)}")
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
        raise ConfigError(f"{key} must be true or false, got {show(value)}")
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{key} must be an integer, got {show(value)}")
        if not -INT_BOUND <= value < INT_BOUND:
            raise ConfigError(f"{key} must be an integer in [-2^63, 2^63), got {show(value, 60)}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{key} must be a number, got {show(value)}")
        if isinstance(value, int) and not -INT_BOUND <= value < INT_BOUND:
            raise ConfigError(f"{key} must be a finite number, got {show(value, 60)}")
        if not math.isfinite(value):
            raise ConfigError(f"{key} must be a finite number, got {value}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key} must be a string, got {show(value)}")
        return value
    return value


def parse(cls: type[C], data: Any, key: str = "") -> C:
    """Builds dataclass `cls` from a mapping, validating keys, types and ranges."""
    if data is None:
        data = {}
    if not isinstance(data, Mapping):
        raise ConfigError(f"{key or 'config'} must be a mapping, got {show(data)}")
    assert dataclasses.is_dataclass(cls)
    hints = get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    prefix = f"{key}." if key else ""
    for k in data:
        if k == "type" and issubclass(cls, ComponentConfig):
            continue
        if k not in fields:
            shown = k if isinstance(k, str) and len(k) <= 80 else show(k, 80)
            close = difflib.get_close_matches(shown, list(fields), n=1, cutoff=0.6)
            hint = f"; did you mean '{prefix}{close[0]}'?" if close else ""
            allowed = ", ".join(sorted(fields)) or "none"
            raise ConfigError(f"unknown key '{prefix}{shown}'{hint} (allowed: {allowed})")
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
            msg = _range_message(full, _range_of(name, f.metadata), value)
            if msg:
                raise ConfigError(msg)
        kwargs[name] = value
    _check_samples(cls, kwargs, prefix)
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
        raise ConfigError(f"{key} must be a mapping with a 'type' key, got {show(data)}")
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
        raise ConfigError(f"malformed override key {show(dotted)}")
    nested: Any = value
    for k in reversed(keys):
        nested = {k: nested}
    return deep_merge(data, nested)


class YAMLLimitError(yaml.MarkedYAMLError):
    """A YAML document past a bound: too big, too deep, or expanding through its aliases too far."""


class _UniqueKeyLoader(yaml.SafeLoader):
    """yaml's safe loader, refusing a mapping that repeats a key (plain YAML keeps the last silently)
    and a document deeper than `YAML_MAX_DEPTH` or, aliases expanded, bigger than `YAML_MAX_EXPANDED`."""

    _depth = 0

    def compose_node(self, parent: Any, index: Any) -> Any:
        # checked while composing: the composer recurses once per level, so a deep document would
        # otherwise end in a RecursionError
        self._depth += 1
        try:
            if self._depth > YAML_MAX_DEPTH:
                raise YAMLLimitError(None, None, f"nested more than {YAML_MAX_DEPTH} levels deep",
                                     self.peek_event().start_mark)
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def compose_document(self) -> Any:
        node = super().compose_document()
        _check_expansion(node)
        return node


def _check_expansion(root: yaml.Node | None) -> None:
    """Refuses a node graph that is cyclic or, aliases expanded, too deep or too big."""
    sizes: dict[int, tuple[int, int]] = {}  # id(node) -> (expanded size, expanded height)
    active: set[int] = set()

    def children(node: yaml.Node) -> list[yaml.Node]:
        if isinstance(node, yaml.SequenceNode):
            return list(node.value)
        if isinstance(node, yaml.MappingNode):
            return [n for pair in node.value for n in pair]
        return []

    def visit(node: yaml.Node, level: int) -> tuple[int, int]:
        if id(node) in active:
            raise YAMLLimitError(None, None, "an alias refers to a collection that contains it", node.start_mark)
        if id(node) not in sizes:
            if level > YAML_MAX_DEPTH:
                raise YAMLLimitError(None, None, f"aliases nest it more than {YAML_MAX_DEPTH} levels deep",
                                     node.start_mark)
            active.add(id(node))
            size, height = 1 + (len(node.value) if isinstance(node, yaml.ScalarNode) else 0), 1
            for child in children(node):
                s, h = visit(child, level + 1)
                size, height = size + s, max(height, h + 1)
                if size > YAML_MAX_EXPANDED:
                    raise YAMLLimitError(None, None, f"its aliases expand it past {YAML_MAX_EXPANDED} nodes and "
                                         "characters (a bomb of nested aliases?)", node.start_mark)
            active.discard(id(node))
            sizes[id(node)] = size, height
        size, height = sizes[id(node)]
        if level + height - 1 > YAML_MAX_DEPTH:
            raise YAMLLimitError(None, None, f"aliases nest it more than {YAML_MAX_DEPTH} levels deep",
                                 node.start_mark)
        return size, height

    if root is not None:
        visit(root, 1)


def _unique_mapping(loader: yaml.SafeLoader, node: yaml.MappingNode, deep: bool = False) -> Any:
    seen: dict[Any, int] = {}
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        try:
            repeated = key in seen
        except TypeError:  # unhashable: construct_mapping says so
            break
        if repeated:
            raise yaml.constructor.ConstructorError(
                None, None, f"duplicate key {show(key, 80)} (first on line {seen[key] + 1}); a mapping may hold "
                "each key once", key_node.start_mark)
        seen[key] = key_node.start_mark.line
    return loader.construct_mapping(node, deep=deep)


_UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _unique_mapping)


def yaml_message(e: yaml.YAMLError) -> str:
    """A YAML error on one line: what is wrong, and where (`line L, column C`)."""
    if not isinstance(e, yaml.MarkedYAMLError):
        return " ".join(str(e).split())
    what = "; ".join(str(x) for x in (e.context, e.problem) if x) or "malformed"
    mark = e.problem_mark or e.context_mark
    return what + (f" (line {mark.line + 1}, column {mark.column + 1})" if mark is not None else "")


def safe_load(text: Any) -> Any:
    """`yaml.safe_load` (of a string, bytes or an open file) that refuses duplicate keys and
    documents past the `YAML_MAX_*` bounds (`YAMLLimitError`)."""
    if isinstance(text, str | bytes) and len(text) > YAML_MAX_BYTES:
        raise YAMLLimitError(None, None, f"longer than {YAML_MAX_BYTES} bytes")
    return yaml.load(text, Loader=_UniqueKeyLoader)


def parse_override(text: str) -> tuple[str, Any]:
    """Parses ``key.path=value``; the value is read as YAML (numbers, booleans, lists)."""
    if "=" not in text:
        raise ConfigError(f"override {show(text)} must look like key.path=value")
    key, raw = text.split("=", 1)
    key = key.strip().lstrip("-")
    try:
        value = safe_load(raw) if raw.strip() else ""
    except (yaml.constructor.ConstructorError, YAMLLimitError) as e:
        raise ConfigError(f"override {show(text)}: {e.problem}") from None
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


#: Includes may nest this deep (a chain of files each including the next).
MAX_INCLUDE_DEPTH = 32


def _read_config(path: Path) -> Any:
    """The parsed YAML of one file; an unreadable, oversized, non-UTF-8 or invalid file is a
    ConfigError naming the path and the fix."""
    try:
        with path.open("rb") as f:
            raw = f.read(YAML_MAX_BYTES + 1)
    except OSError as e:
        raise ConfigError(f"{path}: cannot read the config ({e.strerror or e}); check that it is a readable file") from None
    if len(raw) > YAML_MAX_BYTES:
        raise ConfigError(f"{path}: a config file may be at most {YAML_MAX_BYTES} bytes")
    try:
        return safe_load(raw)
    except yaml.reader.ReaderError as e:
        raise ConfigError(f"{path}: not UTF-8 text ({e.reason}, byte {e.position}); save it as UTF-8") from None
    except yaml.YAMLError as e:
        raise ConfigError(f"{path}: not valid YAML: {yaml_message(e)}") from None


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
    if len(_seen) >= MAX_INCLUDE_DEPTH:
        raise ConfigError(f"{path}: includes nest more than {MAX_INCLUDE_DEPTH} files deep")
    data = _read_config(path) or {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: a config must be a mapping at the top level")
    includes = data.pop("include", [])
    if isinstance(includes, str):
        includes = [includes]
    if not isinstance(includes, list) or not all(isinstance(i, str) and i for i in includes):
        raise ConfigError(f"{path}: include must be a config name or a list of config names, got {show(includes)}")
    merged: dict[str, Any] = {}
    for inc in includes:
        merged = deep_merge(merged, load_yaml(inc, path.parent, (*_seen, path)))
    return deep_merge(merged, data)
