"""The command line of a command whose settings are one `etts.config` dataclass, as `etts run` has.

Every field of the command's config dataclass is a flag (`--max-steps 100`), and the command also
takes `--config FILE.yaml` (a mapping of those fields) and `--set key=value` (repeatable). Values
are read as YAML and validated by `etts.config.parse`, so `--eval-train false` is False, a value
out of range or of the wrong type names the key, and an unknown key (in the file or in `--set`)
names the allowed ones; each such error is one line and exit status 2. A list flag takes the
values after it and may be repeated (`--task a --task b` is `[a, b]`). Precedence: the dataclass
defaults, then the file, then the flags, then `--set`.

The trainers, the benchmarks, the servers and the LIBERO data commands all parse their arguments
here; `etts.train.command` adds saving a trainer's resolved config next to what it trains.
"""

from __future__ import annotations

import argparse
import dataclasses
import types
import typing
from pathlib import Path
from typing import Any, Literal, TypeVar, get_args, get_origin, get_type_hints

from etts.config import ConfigError, parse, parse_override, safe_load, set_dotted, show

C = TypeVar("C")

#: A setting that picks indices (tasks, init states): one number (`3`), a comma list (`0,1,2`), a
#: YAML list (`[0, 1]`) or, where the command allows it, `all`. `index_list` reads it.
Indices = int | str | list[int]


def _base(tp: Any) -> Any:
    """`X` of `X | None`."""
    if get_origin(tp) in (typing.Union, types.UnionType):
        args = [a for a in get_args(tp) if a is not type(None)]
        return args[0] if len(args) == 1 else tp
    return tp


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def build_parser(prog: str, description: str, cls: type, required: tuple[str, ...] = ()) -> argparse.ArgumentParser:
    """An argparse parser with one flag per field of `cls` (help: the field's `knob(doc=...)`),
    plus `--config` and `--set`. Flags keep the raw text; `parse_command` types and checks it."""
    ap = argparse.ArgumentParser(prog=prog, description=description, argument_default=argparse.SUPPRESS)
    ap.add_argument("--config", dest="_config", metavar="FILE.yaml", help="a YAML mapping of this command's settings")
    ap.add_argument("--set", dest="_set", action="append", default=[], metavar="KEY=VALUE",
                    help="override one setting (repeatable; the value is read as YAML)")
    hints = get_type_hints(cls)
    for f in dataclasses.fields(cls):
        tp = _base(hints[f.name])
        doc = f.metadata.get("doc")
        kw: dict[str, Any] = {"dest": f.name, "help": doc.replace("%", "%%") if doc else None}  # argparse %-formats help
        if f.name in required:
            kw["help"] = (kw["help"] or "") + " (required)"
        if get_origin(tp) in (list, tuple) or tp in (list, tuple):
            kw.update(nargs="*", action="extend")
        elif tp is bool:
            kw.update(nargs="?", const="true", metavar="true|false")
        elif get_origin(tp) is Literal:
            kw["metavar"] = "|".join(str(a) for a in get_args(tp))
        ap.add_argument(_flag(f.name), **kw)
    return ap


def _value(tp: Any, raw: Any) -> Any:
    """A flag's text as data: strings stay text, everything else is read as YAML."""
    tp = _base(tp)
    if isinstance(raw, list):
        item = get_args(tp)[0] if get_args(tp) else Any
        return [_value(item, r) for r in raw]
    if tp is str:
        return raw
    try:
        value = safe_load(raw) if raw.strip() else raw
    except Exception:  # not YAML: the raw text, which `parse` then rejects with the key's type
        return raw
    if tp in (int, float) and isinstance(value, str):  # YAML reads `1e9` as text
        try:
            return tp(value)
        except ValueError:
            return value
    return value


def parse_command(prog: str, description: str, cls: type[C], argv: list[str],
                  required: tuple[str, ...] = ()) -> C:
    """The command's config from `argv` (see the module doc); exits 2 with the message on a bad one.

    Args:
        prog: the command (`etts train policy`), for usage and errors.
        description: the `--help` text.
        cls: the command's config dataclass.
        argv: the arguments after the command.
        required: fields that must be set (by a flag, the file or `--set`).
    """
    ap = build_parser(prog, description, cls, required)
    ns = vars(ap.parse_args(argv))
    try:
        return resolve_command(cls, ns, required)
    except ConfigError as e:
        ap.exit(2, f"{prog}: error: {e}\n")


def resolve_command(cls: type[C], ns: dict[str, Any], required: tuple[str, ...] = ()) -> C:
    """The config from parsed flags (`_config`, `_set` and field names), validated.

    Raises:
        ConfigError: a bad key or value (named), or a required setting missing.
    """
    data: dict[str, Any] = {}
    if ns.get("_config"):
        loaded = safe_load(Path(ns["_config"]).read_text())
        if not isinstance(loaded, dict):
            raise ConfigError(f"{ns['_config']} must hold a mapping of settings, got {loaded!r}")
        data.update(loaded)
    hints = get_type_hints(cls)
    for name, raw in ns.items():
        if not name.startswith("_"):
            data[name] = _value(hints[name], raw)
    for item in ns.get("_set", []):
        key, value = parse_override(item)
        data = set_dotted(data, key, value)
    missing = [k for k in required if data.get(k) in (None, "", [])]
    if missing:
        raise ConfigError(f"missing required setting(s): {', '.join(_flag(k) for k in missing)}")
    return parse(cls, data)


def index_list(value: Indices, key: str, all_: int | None = None) -> list[int]:
    """The indices `value` names (see `Indices`), each a whole number >= 0, in the order given;
    `all` is 0..all_-1 where `all_` is given. Empty parts of a comma list are skipped.

    Raises:
        ConfigError: naming `key` and the forms it takes.
    """
    forms = "a whole number >= 0, a comma list (0,1,2), a list" + (" or all" if all_ is not None else "")
    if isinstance(value, str):
        if value.strip() == "all" and all_ is not None:
            return list(range(all_))
        parts = [p.strip() for p in value.split(",") if p.strip()]
        if not all(p.isdigit() for p in parts):
            raise ConfigError(f"{key} must be {forms}, got {show(value)}")
        return [int(p) for p in parts]
    items = [value] if isinstance(value, int) else list(value)
    if not all(isinstance(i, int) and not isinstance(i, bool) and i >= 0 for i in items):
        raise ConfigError(f"{key} must be {forms}, got {show(value)}")
    return items
