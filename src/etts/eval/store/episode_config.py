"""An arm's episode config and its hash: the part of a resolved arm config that changes what an episode does.

That is the env, the policy, the verifiers and the advisor its strategy may call (a `base` arm
calls none, `best_of_n` the two verifiers, `robomonkey` the action verifier:
`StrategyConfig.calls`), the strategy, the master seed and the step limit. So a new reasoning
verifier leaves the base arms of a store resumable.
What only says which episodes to run or where to put them (tasks, episode count, first episode,
videos, output directory, run name) and the transport settings of remote models (time-outs,
retries, concurrency, the API-key variable) are left out, so a run can be extended to more
episodes or tasks, or resumed with other workers, and still resume. The store records each arm's
`config_hash`; `etts.eval.store.binding` compares episode configs when a run resumes.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from typing import Any

#: Top-level keys of a resolved arm config that decide what an episode does.
EPISODE_KEYS = ("env", "policy", "verifier", "action_verifier", "advisor", "strategy", "seed", "max_steps")
#: Keys, at any depth under those, that only change how a remote model is reached.
TRANSPORT_KEYS = frozenset({"timeout_s", "retries", "backoff_s", "concurrency", "api_key_env", "wait_notice_s"})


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
