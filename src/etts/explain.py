"""`etts config --explain`: every knob of a config with its type, range, default, value and doc.

A knob's doc is its `knob(doc=...)` text, else its entry in the class docstring's `Attributes:`
section. A config is explained as resolved: a full run config (`default`) section by section
(`name`, `episodes`, ... then `env`, `policy`, `verifier`, `action_verifier`, `advisor`,
`strategy`), one arm at a time; a fragment (`strategies/etts`) only the sections it sets.
"""

from __future__ import annotations

import dataclasses
import re
import types
import typing
from typing import Any, Literal, get_args, get_origin, get_type_hints

from etts.config import ComponentConfig, ConfigError, load_yaml, parse_component, to_dict

#: what a value column shows for a field without a default
REQUIRED = "(required)"


def attribute_docs(cls: type) -> dict[str, str]:
    """`name -> text` from the `Attributes:` sections of `cls` and its bases (Google style)."""
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        text = klass.__doc__ or ""
        if "Attributes:" not in text:
            continue
        body = text.split("Attributes:", 1)[1]
        name, indent = None, None
        for line in body.splitlines():
            if not line.strip():
                if name is not None:
                    break
                continue
            m = re.match(r"^(\s*)(\w+)(?: \([^)]*\))?:\s*(.*)$", line)
            if m and (indent is None or len(m.group(1)) == indent):
                indent, name = len(m.group(1)), m.group(2)
                docs[name] = m.group(3).strip()
            elif name is not None and indent is not None and len(line) - len(line.lstrip()) > indent:
                docs[name] = f"{docs[name]} {line.strip()}"
            else:
                break
    return docs


def type_name(tp: Any) -> str:
    """A short, readable name of a field's type (`int`, `str | None`, `etts|base|...`)."""
    origin = get_origin(tp)
    if origin is Literal:
        return "choice"
    if origin in (typing.Union, types.UnionType):
        return " | ".join(type_name(a) for a in get_args(tp))
    if origin is not None:
        args = ", ".join("..." if a is Ellipsis else type_name(a) for a in get_args(tp))
        return f"{getattr(origin, '__name__', str(origin))}[{args}]"
    if tp is type(None):
        return "None"
    return getattr(tp, "__name__", str(tp))


def value_range(tp: Any, meta: typing.Mapping[str, Any]) -> str:
    """The allowed values: a numeric interval from the knob's bounds, or a Literal's choices."""
    choices = [a for a in _flatten(tp) if get_origin(a) is Literal]
    if choices:
        return " | ".join(str(v) for c in choices for v in get_args(c))
    lo = f"[{meta['ge']}" if meta.get("ge") is not None else f"({meta['gt']}" if meta.get("gt") is not None else ""
    hi = f"{meta['le']}]" if meta.get("le") is not None else f"{meta['lt']})" if meta.get("lt") is not None else ""
    if lo and hi:
        return f"{lo}, {hi}"
    if lo:
        return f"≥ {lo[1:]}" if lo[0] == "[" else f"> {lo[1:]}"
    if hi:
        return f"≤ {hi[:-1]}" if hi[-1] == "]" else f"< {hi[:-1]}"
    return ""


def _flatten(tp: Any) -> list[Any]:
    if get_origin(tp) in (typing.Union, types.UnionType):
        return [x for a in get_args(tp) for x in _flatten(a)]
    return [tp]


def _default(f: dataclasses.Field[Any]) -> Any:
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return REQUIRED


def _show(value: Any) -> str:
    if isinstance(value, ComponentConfig):
        return f"{{type: {value.type}}}"
    if value is None:
        return "null"
    if isinstance(value, bool):
        return str(value).lower()
    return str(value)


def knob_rows(cfg: Any, prefix: str = "", skip: tuple[str, ...] = ()) -> list[tuple[str, str, str, str, str, str]]:
    """(key, type, range, default, value, doc) for every field of dataclass `cfg`, nested sections flattened."""
    cls = type(cfg)
    hints, docs = get_type_hints(cls), attribute_docs(cls)
    rows: list[tuple[str, str, str, str, str, str]] = []
    if isinstance(cfg, ComponentConfig):
        rows.append((f"{prefix}type", "choice", _choices(cfg), "", cfg.type, (cls.__doc__ or "").strip().split("\n")[0]))
    for f in dataclasses.fields(cfg):
        if not f.init or f.name in skip:
            continue
        value, key = getattr(cfg, f.name), f"{prefix}{f.name}"
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            rows.extend(knob_rows(value, f"{key}."))
            continue
        doc = f.metadata.get("doc") or docs.get(f.name, "")
        rows.append((key, type_name(hints[f.name]), value_range(hints[f.name], f.metadata),
                     _show(_default(f)), _show(value), " ".join(doc.split())))
    return rows


def _choices(cfg: ComponentConfig) -> str:
    reg = cfg.registry
    return " | ".join(reg.names()) if reg is not None else ""


def format_rows(title: str, rows: list[tuple[str, str, str, str, str, str]]) -> str:
    """A markdown table of knob rows under a heading."""
    head = ("knob", "type", "range", "default", "value", "doc")
    lines = [f"## {title}", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(c.replace("|", "\\|") for c in row) + " |" for row in rows]
    return "\n".join(lines)


def _top_rows(cls: type, values: dict[str, Any]) -> list[tuple[str, str, str, str, str, str]]:
    """Rows for the top-level keys a config fragment sets (e.g. `seed: 42`), checked against `cls`."""
    hints, docs = get_type_hints(cls), attribute_docs(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(values) - set(fields))
    if unknown:
        raise ConfigError(f"unknown key {unknown[0]!r} (allowed: {', '.join(sorted(fields))})")
    return [(k, type_name(hints[k]), value_range(hints[k], fields[k].metadata), _show(_default(fields[k])),
             _show(v), " ".join((fields[k].metadata.get("doc") or docs.get(k, "")).split()))
            for k, v in values.items()]


HISTORY_MODULES = ("verifier", "advisor")
"""The sections whose modules may read the history window H_t."""


def history_readers(cfg: Any) -> list[str]:
    """The sections of `HISTORY_MODULES` whose module reads H_t."""
    return [s for s in HISTORY_MODULES if getattr(cfg, s).reads_history()]


def history_note(cfg: Any) -> str:
    """Which of an arm's modules read the history window K (`strategy.history`)."""
    k = int(getattr(cfg.strategy, "history", 0))
    readers = history_readers(cfg)
    said = "; ".join(f"the {'reasoning verifier' if s == 'verifier' else s} ({getattr(cfg, s).type}) "
                     f"{'reads it' if s in readers else 'reads no history'}" for s in HISTORY_MODULES)
    line = f"K = {k} (`strategy.history`): {said}."
    if k > 0 and not readers:
        line += " K has no effect on this arm."
    return f"## history H_t\n\n{line}"


def _module(c: Any) -> str:
    """One component as prose: its type, the folder it loads, what it wraps (`base`)."""
    if c.type == "none":
        return "none"
    text = f"`{c.type}`"
    for key in ("model", "checkpoint"):
        if isinstance(getattr(c, key, None), str) and getattr(c, key):
            text += f" (`{getattr(c, key)}`)"
            break
    base = getattr(c, "base", None)
    if base is not None and getattr(base, "type", "none") != "none":
        text += f" over {_module(base)}"
    return text


def summary(cfg: Any, name: str = "") -> str:
    """What one arm runs, in one paragraph made from its resolved config: the policy, the strategy's
    knobs, each module and which of them read the history window."""
    st = cfg.strategy
    head = f"Arm `{name}`: " if name else ""
    policy = f"the policy {_module(cfg.policy)}"
    if st.type == "etts":
        scope = "per decision" if st.epsilon_scope == "decision" else "per batch"
        norm = "Ŝ_a = 1" if cfg.action_verifier.type == "none" else f"Ŝ_a by `{st.normalizer}`"
        strategy = (f"E-TTS every Δ = {st.interval} control step{'s' if st.interval != 1 else ''}: up to M = "
                    f"{st.reasoning_samples} reasoning batches of N = {st.action_samples} action"
                    f"{'s' if st.action_samples != 1 else ''} each, scored S = S_c · Ŝ_a ({norm}) and "
                    f"accepted above η = {st.threshold:g}, ε = {st.epsilon:g} drawn {scope}")
        feedback = f"feedback from {_module(cfg.advisor)}" if st.feedback else "no feedback"
        readers = history_readers(cfg)
        if readers and st.history:
            history = f"the last K = {st.history} executed pairs read by the {' and the '.join(readers)}"
        elif readers:
            history = f"K = 0, so none is passed (the {' and the '.join(readers)} would read it)"
        else:
            history = f"K = {st.history}, read by no module"
        modules = (f"reasoning verifier {_module(cfg.verifier)}; action verifier {_module(cfg.action_verifier)}; "
                   f"{feedback}; history: {history}")
        return f"{head}{policy}; {strategy}; {modules}."
    if st.type == "base":
        return f"{head}{policy}, one sample per control step, nothing verified."
    knobs = ", ".join(f"{k} = {_show(v)}" for k, v in to_dict(st).items() if k != "type")
    used = {"best_of_n": ("verifier",), "robomonkey": ("action_verifier",)}.get(st.type, ("verifier", "action_verifier"))
    modules = "".join(f"; {s.replace('_', ' ')} {_module(getattr(cfg, s))}" for s in used)
    return f"{head}{policy}; strategy `{st.type}` ({knobs}){modules}."


def explain(name: str, arm: str | None = None) -> str:
    """The knob tables of config `name` (a bundled name or a path), for one arm of a full config."""
    from etts.spec.plan import RunConfig, load_plan

    raw = load_yaml(name)
    sections = ("env", "policy", "verifier", "action_verifier", "advisor", "strategy")
    if "env" in raw and "policy" in raw:  # a full run config
        plan = load_plan(name)
        chosen = arm or plan.reference or plan.baseline
        if chosen not in plan.arms:
            raise ConfigError(f"arms: no arm named {chosen!r} in {name} (arms: {', '.join(plan.arms)})")
        cfg = plan.arms[chosen]
        out = [f"# {name}: arm {chosen} (arms: {', '.join(plan.arms)}; another with --arms NAME)"]
        out.append(format_rows("run", knob_rows(cfg, skip=(*sections, "arms", "all_arms", "sweep"))))
        out += [format_rows(s, knob_rows(getattr(cfg, s), f"{s}.")) for s in sections]
        out.append(history_note(cfg))
        return "\n\n".join(out) + "\n"
    hints = get_type_hints(RunConfig)
    out = [f"# {name}"]
    top = {k: v for k, v in raw.items() if k not in sections}
    if top:
        out.append(format_rows("run", _top_rows(RunConfig, top)))
    for s in sections:
        if s in raw:
            out.append(format_rows(s, knob_rows(parse_component(hints[s], raw[s], s), f"{s}.")))
    return "\n\n".join(out) + "\n"
