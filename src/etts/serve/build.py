"""A policy server from a run config: the arm, the observation mapping, the metadata (`etts serve`)."""

from __future__ import annotations

import logging
from dataclasses import replace
from typing import Any

from etts.config import ConfigError, to_dict
from etts.policies.conventions import EpisodeBoundary
from etts.serve.mapping import PRESETS, ObsMapping, load_mapping
from etts.serve.server import PolicyServer, ServerOptions
from etts.spec.plan import RunConfig

ENV_EMBODIMENT = {"tabletop": "tabletop", "libero": "libero"}


def default_mapping(cfg: RunConfig, embodiment: str | None) -> ObsMapping:
    """`--embodiment` if given, else the preset matching the config's env type."""
    if embodiment is None:
        env_type = cfg.env.type
        embodiment = next((v for k, v in ENV_EMBODIMENT.items() if env_type.startswith(k)), None)
        if embodiment is None:
            raise ConfigError(
                f"no observation preset for env {env_type!r}: pass --embodiment "
                f"({', '.join(PRESETS)} or a YAML mapping file)"
            )
    return load_mapping(embodiment)


def chunk_metadata(mapping: ObsMapping, policy_horizon: int | None) -> dict[str, Any]:
    """How replies' action chunks are made: `length` (the least rows per reply), the policy's own
    `policy_horizon` (None: unknown until it answers) and `fill` (`policy`, `hold`, `rollout` or `head`)."""
    from etts.serve.session import chunk_fill

    need, fill = mapping.action_chunk, chunk_fill(mapping, policy_horizon)
    short = f"the policy predicts {policy_horizon} action(s) per observation; "
    how = {
        "policy": "the policy's own chunk (its last action held if a reply comes short)",
        "hold": short + f"each reply repeats its action {need} times (a zero-order hold)",
        "rollout": short + f"row k+1 of the {need} is its action on the last image with the state "
                   "advanced by the rollout model from row k's action (open loop)",
        "head": short + f"row 0 is the decided action, rows 1..{need - 1} the policy's chunk head's prediction "
                "for the same observation and executed trace",
        "auto": short + "the policy's chunk head if it has one, else rollout (resolved when the server loads it)",
    }[fill]
    decision = {
        "rollout": "one TTSPolicy step per row: decisions at t = interval, 2 interval, ... as in `etts run`",
        "hold": "one TTSPolicy step per reply, a decision step when any of its steps is one",
        "policy": "one TTSPolicy step per reply, a decision step when any of its steps is one",
        "head": "one TTSPolicy step per reply, a decision step when any of its steps is one; the verifiers "
                "score candidate first actions, the chunk head completes the executed one",
        "auto": "as the fill it resolves to",
    }[fill]
    out: dict[str, Any] = {"length": need, "policy_horizon": policy_horizon, "fill": fill,
                           "description": how, "decision": decision}
    if fill == "rollout":
        out["rollout"] = mapping.rollout.describe()
    return out


def server_metadata(
    arm: str, cfg: RunConfig, mapping: ObsMapping, options: ServerOptions, action_dim: int, reasoning_format: str,
    policy_horizon: int | None = 1,
) -> dict[str, Any]:
    """What clients receive on connect: strategy, models, action space, observation keys, protocol."""
    from etts import __version__

    return {
        "server": "etts",
        "version": __version__,
        "config": cfg.name,
        "arm": arm,
        "strategy": to_dict(cfg.strategy),
        "models": {
            "policy": to_dict(cfg.policy),
            "reasoning_verifier": to_dict(cfg.verifier),
            "action_verifier": to_dict(cfg.action_verifier),
            "advisor": to_dict(cfg.advisor),
        },
        "reasoning_format": reasoning_format,
        "action_space": {"dim": int(action_dim), "reply_key": "actions", "shape": "(H, dim) chunk",
                         "chunk": chunk_metadata(mapping, policy_horizon)},
        "observation": mapping.describe(),
        "control": {"key": "__ctrl__", "commands": ["reset", "episode_start", "episode_end"]},
        "max_message_bytes": options.max_message_bytes,
        "auth": bool(options.api_key),
    }


def build_server(cfg: RunConfig, arm: str, mapping: ObsMapping, options: ServerOptions) -> PolicyServer:
    """Loads the arm's models once and returns the server (not yet listening)."""
    from etts.serve.session import chunk_fill, session_policy
    from etts.spec.build import build_policy

    options.check()  # fail before loading models
    template = build_policy(cfg)
    policy = template.policy
    mapping = mapping.requiring(tuple(getattr(policy, "required_cameras", ())))
    horizon = getattr(policy, "action_horizon", None)
    mapping = resolve_fill(mapping, policy, horizon)
    if chunk_fill(mapping, horizon) == "head":
        load_head(policy, mapping.action_chunk)
    meta = server_metadata(arm, cfg, mapping, options, policy.action_dim, policy.reasoning_format, horizon)
    return PolicyServer(lambda: session_policy(template), mapping, meta, options)


def load_head(policy: Any, horizon: int) -> None:
    """Loads the policy's action-chunk head for `chunk_fill: head`.

    Raises:
        ConfigError: the policy has no chunk head, or one too short for `horizon`.
    """
    loader = getattr(policy, "load_chunk_head", None)
    if loader is None:
        raise ConfigError(f"embodiment.chunk_fill is 'head' but the policy ({type(policy).__name__}) has no "
                          "chunk head; use --chunk-fill rollout or hold")
    try:
        loader(horizon)
    except ValueError as e:
        raise ConfigError(f"embodiment.chunk_fill is 'head': {e}") from None


def resolve_fill(mapping: ObsMapping, policy: Any, horizon: int | None) -> ObsMapping:
    """`chunk_fill: auto` made concrete for `policy`: `head` when it has a chunk head for the
    embodiment's chunk, else `rollout` when the mapping's rollout model is usable, else `hold`."""
    if mapping.chunk_fill != "auto":
        return mapping
    fill = "rollout" if mapping.rollout.check() is None else "hold"
    if horizon is not None and horizon < mapping.action_chunk and hasattr(policy, "load_chunk_head"):
        try:
            load_head(policy, mapping.action_chunk)
            fill = "head"
        except ConfigError as e:
            logging.getLogger("etts.serve").info("chunk_fill auto: %s; using %s", e, fill)
    return replace(mapping, chunk_fill=fill)  # type: ignore[arg-type]


def adjust_mapping(
    mapping: ObsMapping, chunk: int | None, auto_episodes: bool, fill: str | None = None
) -> ObsMapping:
    """`--chunk`, `--chunk-fill` and `--no-auto-episodes` applied to the embodiment's mapping."""
    if chunk is not None:
        if chunk < 1:
            raise ConfigError(f"--chunk must be >= 1, got {chunk}")
        mapping = replace(mapping, action_chunk=chunk)
    if fill is not None:
        mapping = replace(mapping, chunk_fill=fill)  # type: ignore[arg-type]  # argparse checked it; __post_init__ again
    if not auto_episodes:
        mapping = replace(mapping, episodes=EpisodeBoundary(prompt=False, state_jump=0.0))
    return mapping
