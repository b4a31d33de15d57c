"""A store bound to its config: each arm's episodes may only be resumed by the same arm config.

The config that counts is the arm's *episode config* (`etts.eval.store.episode_config`): what
changes what an episode does, not which episodes to run, where to put them or how a remote model
is reached. So a run can be extended to more episodes or tasks, or resumed with other workers,
and still resume.

`check_resume` compares a plan with what a store already holds and refuses, before anything is
written, to put episodes of one config beside episodes of another.
"""

from __future__ import annotations

import json
from collections.abc import Collection, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from etts.eval.store.episode_config import EPISODE_KEYS, episode_config

if TYPE_CHECKING:
    from etts.eval.store.results import ResultsStore
    from etts.spec.plan import RunPlan


class StoreMismatch(RuntimeError):
    """A resume into a store whose episodes came from another config (or with a flag that does not fit)."""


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

    from etts.eval.store.reader import read_run
    from etts.spec.plan import resolved_dict

    arms = {a.name: dict(a.config) for a in read_run(store).arms()}
    path = store.path.parent / "config.yaml"
    tmp = path.with_name(".config.yaml.part")
    tmp.write_text(yaml.safe_dump(resolved_dict(plan, arms), sort_keys=False))
    tmp.replace(path)
