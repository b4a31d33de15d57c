"""The `TTSPolicy` of one arm of a preset: `build_policy(RunConfig)`, `load_policy(preset_or_path, arm)`."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from etts.engine.tts_policy import TTSPolicy
    from etts.spec.plan import RunConfig


def build_policy(cfg: RunConfig, build: Callable[[str, Any], Any] | None = None) -> TTSPolicy:
    """Builds the policy, verifiers, advisor and strategy of one arm into a TTSPolicy.

    `build(section, config)` returns a component (default: `config.build()`); workers pass a
    cache so that arms sharing a model load it once.
    """
    from etts.engine.tts_policy import TTSPolicy

    make = build or (lambda _section, c: c.build())
    return TTSPolicy(
        policy=make("policy", cfg.policy),
        strategy=cfg.strategy.build(),
        reasoning_verifier=make("verifier", cfg.verifier),
        action_verifier=make("action_verifier", cfg.action_verifier),
        advisor=make("advisor", cfg.advisor),
        seed=cfg.seed,
    )


def load_policy(preset_or_path: str | Path, arm: str | None = None, overrides: Sequence[str] = ()) -> TTSPolicy:
    """The TTSPolicy of one arm of a bundled preset (`"default"`, `"tabletop"`) or a YAML file:

        policy = etts.load_policy("default", arm="etts_grounded_zero_shot")
        policy.reset(seed=0)
        record = policy.step(observation)      # record.decision.action

    `arm` defaults to the config's last arm (as `etts serve` serves); `overrides` are `--set`
    items, as `etts run --set` takes them (`"all_arms.strategy.epsilon=0.0"`).

    Raises:
        ConfigError: no such preset, a bad override, or no arm of that name (the message names the arms).
    """
    from etts.spec.plan import load_plan, select_arm

    _, cfg = select_arm(load_plan(preset_or_path, list(overrides)), arm, str(preset_or_path))
    return build_policy(cfg)
