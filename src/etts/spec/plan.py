"""The run configuration: what to evaluate (arms × tasks × episodes) and with which components.

YAML layout::

    name: default
    env: {type: tabletop}
    policy: {type: tabletop_scripted}
    verifier: {type: tabletop_oracle}        # reasoning verifier V_c (`none` = off)
    action_verifier: {type: tabletop_oracle}  # V_a (`none` = off)
    advisor: {type: tabletop_oracle}          # feedback advisor (`none` = off)
    strategy: {type: etts, epsilon: 0.1}
    episodes: 10
    arms:                                     # optional: each arm overrides the base
      - {name: base, set: {strategy: {type: base}}}
      - {name: etts_eps0, set: {strategy.epsilon: 0.0}}
      - {name: etts, sweep: {strategy.history: [1, 3, 5]}}   # -> etts[history=1], ...
    baseline: base                            # relative SR gain / latency increase against it
    videos: 2                                 # record the first 2 episodes per arm and task
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np

from etts.config import (
    ConfigError,
    deep_merge,
    knob,
    load_yaml,
    parse,
    parse_override,
    resolve_config_path,
    set_dotted,
    to_dict,
)
from etts.engine.strategies import EttsConfig, StrategyConfig
from etts.envs.base import EnvConfig
from etts.policies.base import PolicyConfig
from etts.spec.sweep import expand_sweep
from etts.verifiers.base import ActionVerifierConfig, AdvisorConfig, ReasoningVerifierConfig
from etts.verifiers.none import NoActionVerifier, NoAdvisor, NoReasoningVerifier


@dataclass
class ArmConfig:
    """One compared method: presets merged over the base config, then overrides.

    Attributes:
        name: the arm's name (a row of the results table).
        include: preset names or paths (e.g. `strategies/etts`, `ablations/wo_feedback`), merged in order.
        set: overrides, nested or with dotted keys (`strategy.epsilon: 0.2`).
    """

    name: str
    include: list[str] = field(default_factory=list)
    set: dict[str, Any] = field(default_factory=dict)
    sweep: dict[str, Any] = field(default_factory=dict)
    group: Literal["method", "ablation", "sweep"] | None = None


@dataclass(frozen=True)
class ArmMeta:
    """What the report needs to know about an arm besides its config.

    Attributes:
        group: `method` (a row of the main table), `ablation` or `sweep`.
        family: the arm's name before sweep expansion (one sweep plot per family and axis).
        sweep: axis -> value of this sweep point (empty outside sweeps).
    """

    group: str
    family: str
    sweep: dict[str, Any] = field(default_factory=dict)


@dataclass
class RunConfig:
    """A fully resolved run (one arm).

    Attributes:
        name: run name (default output directory `runs/<name>`).
        tasks: task names to run; empty means every task of the env.
        episodes: episodes per task (episode k uses init state / layout k).
        first_episode: index of the first episode, so a run can use init states that another
            never does (tune on 40-49, report on 0-9).
        seed: master seed; per-episode env and policy seeds derive from (seed, task, episode).
        repeats: R, how many times every episode runs, with the seeds `repeat_seeds()` (the
            first is `seed` itself; the same for every arm); tables give mean ± s.d. across them.
        max_steps: overrides the env's per-task step limit when set.
        out: output directory (default `runs/<name>`).
        arms: the compared methods; empty means a single arm named after the strategy.
        all_arms: overrides applied to every arm after its presets (e.g. an env-specific Δ).
        sweep: axes expanding every arm into a grid (see `etts.spec.sweep`); arms may have their own.
        baseline: arm the relative SR gain and latency increase are computed against
            (default: `base` when present, else the first arm).
        reference: the full method the ablation table compares against (default: `etts` when
            present, else the last `method` arm).
        videos: record agentview videos of the first `videos` episodes per arm and task.
        video_fps: frame rate of the recorded videos.
        replan: actions executed per policy query, as a robot client that replans every k steps
            does (openpi's LIBERO loop: 5); 1 queries at every step. Each query's chunk is filled
            as `etts serve` fills a reply (`chunk_fill`, `etts.engine.chunks`).
        chunk_fill: how a query's chunk is filled for a policy with fewer actions per
            observation: `auto` (its chunk head if it has one, else `rollout` where the env has a
            state model, else `hold`), `hold`, `rollout` or `head`.
    """

    env: EnvConfig
    policy: PolicyConfig
    name: str = "run"
    verifier: ReasoningVerifierConfig = field(default_factory=NoReasoningVerifier)
    action_verifier: ActionVerifierConfig = field(default_factory=NoActionVerifier)
    advisor: AdvisorConfig = field(default_factory=NoAdvisor)
    strategy: StrategyConfig = field(default_factory=EttsConfig)
    tasks: list[str] = field(default_factory=list)
    episodes: int = knob(5, ge=1)
    first_episode: int = knob(0, ge=0, doc="episodes first_episode .. first_episode + episodes - 1 (init state indices)")
    seed: int = 42
    repeats: int = knob(1, ge=1, doc="R: run every episode with R seeds derived from `seed`")
    max_steps: int | None = knob(None, ge=1)
    out: str | None = None
    arms: list[ArmConfig] = field(default_factory=list)
    all_arms: dict[str, Any] = field(default_factory=dict)
    sweep: dict[str, Any] = field(default_factory=dict)
    baseline: str | None = None
    reference: str | None = None
    videos: int = knob(0, ge=0, doc="record the first K episodes per arm and task as MP4")
    video_fps: int = knob(10, ge=1, le=60)
    replan: int = knob(1, ge=1, le=1000, doc="actions executed per policy query (a client's replan horizon)")
    chunk_fill: Literal["auto", "hold", "rollout", "head"] = "auto"

    def out_dir(self) -> Path:
        return Path(self.out or f"runs/{self.name}")

    def repeat_seeds(self) -> list[int]:
        """The R master seeds: `seed`, then seeds derived from (seed, r) for r = 1..R-1."""
        return [self.seed] + [repeat_seed(self.seed, r) for r in range(1, self.repeats)]


@dataclass
class RunPlan:
    """A base config and its resolved arms (each a `RunConfig` with `arms=[]`)."""

    base: RunConfig
    arms: dict[str, RunConfig]
    raw: dict[str, Any]
    meta: dict[str, ArmMeta] = field(default_factory=dict)
    #: `--set` keys that some arms do not get (their presets replace the value, or their strategy
    #: has no such knob), with those arms: `etts run` and `etts config` warn about them.
    shadowed: dict[str, list[str]] = field(default_factory=dict)
    #: arm -> its index among all the config's arms (kept when `--arms` selects a few, so a store
    #: filled a few arms at a time lists them in the config's order).
    positions: dict[str, int] = field(default_factory=dict)

    @property
    def baseline(self) -> str:
        """The arm relative gains are computed against."""
        return _baseline(self.base, list(self.arms))

    @property
    def reference(self) -> str | None:
        """The full method of the ablation table."""
        return _reference(self.base, list(self.arms), self.meta)


def _baseline(base: RunConfig, names: list[str]) -> str:
    if base.baseline is not None:
        return base.baseline
    return "base" if "base" in names else names[0]


def _reference(base: RunConfig, names: list[str], meta: dict[str, ArmMeta]) -> str | None:
    if base.reference is not None:
        return base.reference
    if "etts" in names:
        return "etts"
    methods = [a for a in names if meta[a].group == "method"]
    return methods[-1] if methods else None


def expand_dotted(data: dict[str, Any]) -> dict[str, Any]:
    """Turns `{"strategy.epsilon": 0.2}` into `{"strategy": {"epsilon": 0.2}}` (recursively merged)."""
    out: dict[str, Any] = {}
    for k, v in data.items():
        out = set_dotted(out, k, expand_dotted(v) if isinstance(v, dict) else v)
    return out


def select_arm(plan: RunPlan, name: str | None, config: str = "") -> tuple[str, RunConfig]:
    """Arm `name` of the plan and its config, or the config's last arm (what `etts serve` serves,
    `etts.load_policy` builds and `etts bench step` profiles).

    Raises:
        ConfigError: no arm of that name (the message names the arms, and `config` where given).
    """
    if name is None:
        name = list(plan.arms)[-1]
    if name not in plan.arms:
        where = f"{config}: " if config else ""
        raise ConfigError(f"{where}no arm named {name!r} (arms: {', '.join(plan.arms)})")
    return name, plan.arms[name]


def load_plan(config: str | Path, overrides: list[str] | None = None, episodes: int | None = None,
              out: str | None = None, only: list[str] | None = None) -> RunPlan:
    """Loads a YAML config, applies `--set` overrides, expands sweeps, validates the base and every arm.

    `only` keeps the named arms (an arm's name, or the family name of a sweep, which keeps all its
    points) in the config's order and validates only those. The whole config's baseline must be
    among them; its baseline and reference are pinned on the plan either way.
    """
    raw = load_yaml(config)
    config_dir = resolve_config_path(config).resolve().parent
    given: dict[str, Any] = {}
    for ov in overrides or []:
        key, value = parse_override(ov)
        raw = set_dotted(raw, key, value)
        given[key] = value
    if episodes is not None:
        raw["episodes"] = episodes
    if out is not None:
        raw["out"] = out
    base = parse(RunConfig, raw)
    base_raw = {k: v for k, v in raw.items() if k not in ("arms", "all_arms", "sweep")}
    common = expand_dotted(base.all_arms)
    if only is not None and not only:
        raise ConfigError("arms: select at least one arm")
    keep = set(only or ())
    every: dict[str, ArmMeta] = {}  # every arm of the config, sweeps expanded, in order
    arms: dict[str, RunConfig] = {}
    meta: dict[str, ArmMeta] = {}
    shadowed: dict[str, list[str]] = {}
    for arm in base.arms or [ArmConfig(name=base.strategy.type)]:
        try:
            grid = {**base.sweep, **arm.sweep}
            group = arm.group or ("sweep" if grid else _infer_group(arm.include))
            merged: dict[str, Any] | None = None
            for point in expand_sweep(grid):
                name = f"{arm.name}[{point.label}]" if point.label else arm.name
                if name in every:
                    raise ConfigError(f"duplicate arm name {name!r}")
                every[name] = ArmMeta(group=group, family=arm.name, sweep=dict(point.values))
                if only is not None and name not in keep and arm.name not in keep:
                    continue  # not validated: an --arms run does not need the other arms to accept its --set
                if merged is None:
                    merged = base_raw
                    for inc in arm.include:
                        try:
                            resolve_config_path(inc, config_dir)
                        except ConfigError as e:
                            raise ConfigError(f"include {inc!r} (in {resolve_config_path(config)}): {e}") from None
                        merged = deep_merge(merged, load_yaml(inc, config_dir))
                    merged = deep_merge(merged, common)
                    merged = deep_merge(merged, expand_dotted(arm.set))
                    for key, value in given.items():
                        if key.split(".")[0] not in ("arms", "all_arms", "sweep") and _get_dotted(merged, key) != value:
                            shadowed.setdefault(key, []).append(arm.name)
                arms[name] = parse(RunConfig, deep_merge(merged, expand_dotted(point.overrides)))
                check_history_window(arms[name])
                meta[name] = every[name]
        except ConfigError as e:
            raise ConfigError(f"arm {arm.name!r}: {e}") from None
    names = list(every)
    for key in ("baseline", "reference"):
        name = getattr(base, key)
        if name is not None and name not in every:
            raise ConfigError(f"{key}: no arm named {name!r} (arms: {', '.join(names)})")
    if only is not None:
        _check_selection(names, every, only)
        # the whole config's baseline (which must be selected) and reference (which need not be),
        # so every piece of a store filled a few arms at a time records the same ones
        baseline, reference = _baseline(base, names), _reference(base, names, every)
        if baseline not in arms:
            raise ConfigError(f"baseline: the config's baseline arm {baseline!r} is not among the selected arms "
                              f"({', '.join(arms)}); select it too or --set baseline=<one of them>")
        base = replace(base, baseline=baseline, reference=reference)
    return RunPlan(base=base, arms=arms, raw=raw, meta=meta, shadowed=shadowed,
                   positions={n: i for i, n in enumerate(names) if n in arms})


def check_history_window(cfg: RunConfig) -> None:
    """K means K: `strategy.history` sets the window; a component's own `history` number that
    differs from it is a config error naming both keys (no silent cap)."""
    if not isinstance(cfg.strategy, EttsConfig):
        return  # the baselines keep no history; a component's K is unused there
    k = cfg.strategy.history
    for section in ("verifier", "advisor"):
        own = getattr(getattr(cfg, section), "history", None)
        if isinstance(own, int) and not isinstance(own, bool) and own != k:
            raise ConfigError(f"{section}.history ({own}) and strategy.history ({k}) disagree: the history window K "
                              f"is set once, by strategy.history; drop {section}.history or set both to the same value")


def _check_selection(names: list[str], meta: dict[str, ArmMeta], only: list[str]) -> None:
    """Refuses `--arms` names that are neither an arm nor a sweep family of the config."""
    families = {m.family for m in meta.values()}
    unknown = [n for n in only if n not in meta and n not in families]
    if unknown:
        sweeps = sorted(families - set(meta))
        also = f"; sweeps (all their points): {', '.join(sweeps)}" if sweeps else ""
        raise ConfigError(f"arms: no arm named {', '.join(map(repr, unknown))} (arms: {', '.join(names)}{also})")


_MISSING = object()


def _get_dotted(data: Any, dotted: str) -> Any:
    for part in dotted.split("."):
        if not isinstance(data, dict) or part not in data:
            return _MISSING
        data = data[part]
    return data


def shadowed_warnings(plan: RunPlan) -> list[str]:
    """One line per `--set` key that some arms do not get, naming them and the way to reach them."""
    out = []
    for key, names in plan.shadowed.items():
        everyone = len(names) == len(plan.base.arms or [None])
        who = "any arm" if everyone else "arm" + ("s " if len(names) > 1 else " ") + ", ".join(names)
        out.append(f"--set {key} does not reach {who} (a preset of the arm sets it, or its strategy has no "
                   f"such knob); set it in the arm's `set:` in the config, or pass --set all_arms.{key}=... "
                   "to set it after every arm's presets")
    return out


def _infer_group(include: list[str]) -> str:
    return "ablation" if any("ablations/" in str(i) for i in include) else "method"


_INPUT_KEYS = ("arms", "all_arms", "sweep")


def resolved_dict(plan: RunPlan, arms: dict[str, dict[str, Any]] | None = None) -> dict[str, Any]:
    """The plan as plain data: what every arm runs with, and each arm's resolved config.

    A top-level key is shown only when every arm runs with the same value, so a value that the
    arms' presets or `all_arms` replace is never shown as if it applied. `arms` (name -> resolved
    config) replaces the plan's arms, e.g. with every arm a store records.
    """
    resolved = {n: to_dict(c) for n, c in plan.arms.items()} if arms is None else arms
    view = {n: {k: v for k, v in c.items() if k not in _INPUT_KEYS} for n, c in resolved.items()}
    top: dict[str, Any] = {}
    for k, v in to_dict(plan.base).items():
        if k in _INPUT_KEYS:
            continue
        values = [a.get(k) for a in view.values()]
        if not values or all(x == values[0] for x in values):
            top[k] = copy.deepcopy(values[0] if values else v)  # no YAML anchors between top and arms
    top["arms"] = view
    return top


def repeat_seed(seed: int, r: int) -> int:
    """The master seed of repeat r ≥ 1 (31 bits, so it fits every store and generator)."""
    return int(np.random.SeedSequence([seed, 1_000_003, r]).generate_state(1)[0] & 0x7FFFFFFF)


def episode_seeds(seed: int, task_index: int, episode: int) -> tuple[int, int]:
    """Independent (env seed, policy seed) for one episode; the same for every arm (paired runs)."""
    ss = np.random.SeedSequence([seed, task_index, episode])
    env_ss, pol_ss = ss.spawn(2)
    return int(env_ss.generate_state(1)[0]), int(pol_ss.generate_state(1)[0])
