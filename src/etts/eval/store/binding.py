"""A store bound to its config: each arm's episodes may only be resumed by the same arm config.

An arm's *episode config* is the part of its resolved config that changes what an episode does:
the env, the policy, the verifiers and the advisor its strategy may call (a `base` arm calls none,
`best_of_n` the two verifiers, `robomonkey` the action verifier: `StrategyConfig.calls`), the
strategy, the master seed and the step limit. So a new reasoning verifier leaves the base arms of
a store resumable.
What only says which episodes to run or where to put them (tasks, episode count, first episode,
videos, output directory, run name) and the transport settings of remote models (time-outs,
retries, concurrency, the API-key variable) are left out, so a run can be extended to more
episodes or tasks, or resumed with other workers, and still resume.

`check_resume` compares a plan with what a store already holds and refuses, before anything is
written, to put episodes of one config beside episodes of another.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Collection, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from etts.eval.store import ResultsStore
    from etts.spec.plan import RunPlan

#: Top-level keys of a resolved arm config that decide what an episode does.
EPISODE_KEYS = ("env", "policy", "verifier", "action_verifier", "advisor", "strategy", "seed", "max_steps")
#: Keys, at any depth under those, that only change how a remote model is reached.
TRANSPORT_KEYS = frozenset({"timeout_s", "retries", "backoff_s", "concurrency", "api_key_env", "wait_notice_s"})


class StoreMismatch(RuntimeError):
    """A resume into a store whose episodes came from another config (or with a flag that does not fit)."""


def _strip(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {k: _strip(v) for k, v in value.items() if k not in TRANSPORT_KEYS}
    if isinstance(value, list | tuple):
        return [_strip(v) for v in value]
    return value


MODULE_KEYS = ("verifier", "action_verifier", "advisor")


def _calls(strategy: Any) -> tuple[str, ...]:
    """The module sections a strategy config (a mapping with `type`) may call; all when unknown."""
    from etts.registry import STRATEGIES, load_builtins

    load_builtins()
    name = strategy.get("type") if isinstance(strategy, Mapping) else None
    cls = STRATEGIES.get(name) if isinstance(name, str) and name in STRATEGIES.names() else None
    return tuple(getattr(cls, "calls", MODULE_KEYS))


#: Keys that decide what an episode does only away from their default (so stores recorded before
#: they existed keep their binding).
PROTOCOL_KEYS = {"replan": 1}


def episode_config(config: Mapping[str, Any]) -> dict[str, Any]:
    """The episode-deciding part of a resolved arm config (as `to_dict` gives it): the modules the
    arm's strategy never calls are left out; the chunked protocol (`replan`, `chunk_fill`) counts
    when `replan` is not 1."""
    calls = _calls(config.get("strategy"))
    out = {k: _strip(config.get(k)) for k in EPISODE_KEYS if k not in MODULE_KEYS or k in calls}
    if config.get("replan", PROTOCOL_KEYS["replan"]) != PROTOCOL_KEYS["replan"]:
        out.update(replan=config.get("replan"), chunk_fill=config.get("chunk_fill", "auto"))
    return out


def config_hash(config: Mapping[str, Any]) -> str:
    """A short SHA-256 of the arm's episode config (stable key order)."""
    text = json.dumps(episode_config(config), sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _flatten(data: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(data, Mapping):
        out: dict[str, Any] = {}
        for k, v in data.items():
            out.update(_flatten(v, f"{prefix}{k}."))
        return out if out or not prefix else {prefix[:-1]: {}}
    return {prefix[:-1]: data}


_ABSENT = "(absent)"


def differences(old: Mapping[str, Any], new: Mapping[str, Any]) -> list[str]:
    """`key: old -> new` for every dotted key of the episode configs that differs, in key order."""
    a, b = _flatten(episode_config(old)), _flatten(episode_config(new))
    order = {k: i for i, k in enumerate(EPISODE_KEYS)}
    keys = sorted(set(a) | set(b), key=lambda k: (order.get(k.split(".")[0], len(order)), k))
    return [f"{k}: {json.dumps(a.get(k, _ABSENT), default=str)} -> {json.dumps(b.get(k, _ABSENT), default=str)}"
            for k in keys if a.get(k, _ABSENT) != b.get(k, _ABSENT)]


def _n(count: int) -> str:
    return f"{count} episode{'s' * (count != 1)}"


@dataclass
class ResumeCheck:
    """What `check_resume` found: warnings to print and arms whose episodes were adopted unchecked."""

    warnings: list[str] = field(default_factory=list)
    adopted: list[str] = field(default_factory=list)


def check_resume(
    recorded: Mapping[str, Mapping[str, Any]], episodes: Mapping[str, int], plan_arms: Mapping[str, Mapping[str, Any]],
    resume: bool, reset: Collection[str] = (), where: str = "the store",
) -> ResumeCheck:
    """Refuses a run that would mix configs in one store; returns the warnings of one that may go on.

    Args:
        recorded: arm -> the resolved config the store recorded for it.
        episodes: arm -> episodes the store holds for it.
        plan_arms: arm -> the resolved config this run would run it with.
        resume: `--resume` was given.
        reset: arms (`--reset-arm`) whose recorded episodes will be deleted, so they are not checked.
        where: the store's path, for the messages.

    Raises:
        StoreMismatch: the store holds episodes and `resume` is false; an arm it holds episodes
            of is recorded with another episode config; or `reset` names an arm the plan lacks.
    """
    unknown = [a for a in reset if a not in plan_arms]
    if unknown:
        raise StoreMismatch(f"--reset-arm: no arm named {', '.join(map(repr, unknown))} in this run "
                            f"(arms: {', '.join(plan_arms)})")
    total = sum(n for a, n in episodes.items() if a not in reset)
    if total and not resume:
        raise StoreMismatch(f"{where} already holds {_n(total)}; pass --resume to continue it "
                            "or choose another --out")
    out = ResumeCheck()
    for arm, cfg in plan_arms.items():
        if arm in reset or not episodes.get(arm):
            continue
        if arm not in recorded:
            out.adopted.append(arm)
            out.warnings.append(
                f"{where} holds {_n(episodes[arm])} of arm {arm!r} without a recorded config (a store written "
                f"before etts recorded arm configs); they are kept as this config's. Pass --reset-arm {arm} "
                "to run them again")
            continue
        diff = differences(recorded[arm], cfg)
        if diff:
            shown = "; ".join(diff[:3]) + (f"; and {len(diff) - 3} more" if len(diff) > 3 else "")
            raise StoreMismatch(
                f"arm {arm!r}: {where} holds {_n(episodes[arm])} run with another config ({shown}). "
                f"Resuming would put episodes of two configs in one arm: pass --resume --reset-arm {arm} to "
                "delete that arm's episodes and run them again, or choose another --out")
    return out


def write_config_yaml(plan: RunPlan, store: ResultsStore) -> None:
    """`DIR/config.yaml`: this run's settings and every arm the store records, replaced atomically."""
    import yaml

    from etts.eval.reader import read_run
    from etts.spec.plan import resolved_dict

    arms = {a.name: dict(a.config) for a in read_run(store).arms()}
    path = store.path.parent / "config.yaml"
    tmp = path.with_name(".config.yaml.part")
    tmp.write_text(yaml.safe_dump(resolved_dict(plan, arms), sort_keys=False))
    tmp.replace(path)
