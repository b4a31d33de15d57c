"""`etts run`, `etts config`, `etts list`."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

import yaml

from etts.config import ConfigError
from etts.registry import (
    ACTION_VERIFIERS,
    ADVISORS,
    ENVS,
    POLICIES,
    REASONING_VERIFIERS,
    STRATEGIES,
    Registry,
    RegistryError,
)

DEFAULT_CONFIG = "default"


def _plan_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("config", nargs="?", default=DEFAULT_CONFIG, help="YAML file or bundled config name")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config key, e.g. --set strategy.epsilon=0.2 (repeatable)")
    p.add_argument("--arms", type=_arm_list, default=None, metavar="NAME[,NAME...]",
                   help="run only these arms of the config (arm names, or a sweep's family name)")


def _arm_list(text: str) -> list[str]:
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise argparse.ArgumentTypeError("give at least one arm name, e.g. --arms base,etts")
    return names


def _fail(e: Exception | str) -> int:
    print(f"etts: error: {e}", file=sys.stderr)
    return 2


def _warn_shadowed(plan: Any) -> None:
    from etts.spec.plan import shadowed_warnings

    for line in shadowed_warnings(plan):
        print(f"etts: warning: {line}", file=sys.stderr)


def _workers(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number of workers, got {text!r}") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {n}")
    return n


def run_main(argv: list[str]) -> int:
    """`etts run [CONFIG] [--set K=V]... [--arms A,B] [--out DIR] [--episodes N] [--runner local|ray] [--workers N] [--resume]`."""
    p = argparse.ArgumentParser(prog="etts run", description="Run every arm of a config, print the table, write the report.",
                                epilog="exit codes: 0 done; 2 refused (config, flags or store), nothing run; "
                                       "3 done, but some episodes errored (listed in the report's Errors section)")
    _plan_args(p)
    p.add_argument("--out", help="output directory (default runs/<name>)")
    p.add_argument("--episodes", type=int, help="episodes per task (overrides the config)")
    p.add_argument("--repeats", type=int, default=None, metavar="R",
                   help="run every episode with R seeds derived from the config seed (the same for every arm)")
    p.add_argument("--replan", type=int, default=None, metavar="K",
                   help="execute K actions per policy query, as a robot client replanning every K steps does "
                        "(each query's chunk filled as etts serve fills a reply; `chunk_fill`)")
    p.add_argument("--runner", choices=["local", "ray"], default="local")
    p.add_argument("--workers", type=_workers, default=None, help="parallel workers (ray runner; default: CPUs)")
    p.add_argument("--address", default=None, help="Ray cluster address (default: start a local Ray)")
    p.add_argument("--gpus-per-worker", type=float, default=0.0, help="GPU share reserved per Ray worker")
    p.add_argument("--resume", action="store_true", help="skip episodes already in the store")
    p.add_argument("--retry-errors", action="store_true", help="with --resume, rerun episodes that failed")
    p.add_argument("--reset-arm", action="append", default=[], metavar="NAME",
                   help="with --resume, delete this arm's episodes and run them again (repeatable)")
    p.add_argument("--videos", type=int, default=None, metavar="K",
                   help="record MP4 rollouts of the first K episodes per arm and task")
    p.add_argument("--no-report", action="store_true", help="do not write report.md / report.html")
    p.add_argument("--no-progress", action="store_true")
    args = p.parse_args(argv)
    for flag, given in (("--retry-errors", args.retry_errors), ("--reset-arm", bool(args.reset_arm))):
        if given and not args.resume:
            return _fail(ValueError(f"{flag} works on an existing store: add --resume"))
    from etts.spec.plan import load_plan

    overrides = list(args.overrides) + ([f"videos={args.videos}"] if args.videos is not None else [])
    overrides += [f"repeats={args.repeats}"] if args.repeats is not None else []
    overrides += [f"replan={args.replan}"] if args.replan is not None else []
    try:
        plan = load_plan(args.config, overrides, episodes=args.episodes, out=args.out, only=args.arms)
    except (ConfigError, RegistryError) as e:
        return _fail(e)
    _warn_shadowed(plan)
    from etts.cli.run import execute

    return execute(plan, args)


def config_main(argv: list[str]) -> int:
    """`etts config CONFIG [--set K=V]... [--explain | --summary]`: print the resolved, validated config as
    YAML, or with `--explain` every knob's type, range, default, value and doc, or with `--summary`
    one paragraph per arm saying what it runs."""
    p = argparse.ArgumentParser(prog="etts config", description="Print the resolved, validated config.")
    _plan_args(p)
    p.add_argument("--json", action="store_true", help="print JSON instead of YAML")
    p.add_argument("--explain", action="store_true",
                   help="print every knob with its type, range, default, value and doc instead")
    p.add_argument("--summary", action="store_true",
                   help="print one paragraph per arm saying what it runs (policy, strategy, modules, history)")
    args = p.parse_args(argv)
    if args.explain:
        from etts.explain import explain

        if args.arms and len(args.arms) > 1:
            return _fail(ValueError("--explain takes one arm (--arms NAME)"))
        try:
            print(explain(args.config, args.arms[0] if args.arms else None), end="")
        except (ConfigError, RegistryError) as e:
            return _fail(e)
        return 0
    from etts.spec.plan import load_plan, resolved_dict

    try:
        plan = load_plan(args.config, args.overrides, only=args.arms)
    except (ConfigError, RegistryError) as e:
        return _fail(e)
    _warn_shadowed(plan)
    if args.summary:
        from etts.explain import summary

        print("\n\n".join(summary(cfg, arm) for arm, cfg in plan.arms.items()))
        return 0
    data = resolved_dict(plan)
    print(json.dumps(data, indent=2) if args.json else yaml.safe_dump(data, sort_keys=False), end="")
    return 0


def _describe(reg: Registry) -> list[str]:
    lines = []
    for name in reg.names():
        doc = (reg.get(name).__doc__ or "").strip().split("\n\n")[0]
        lines.append(f"  {name:<20} {' '.join(doc.split())}")
    return lines


def list_main(argv: list[str]) -> int:
    """`etts list strategies|policies|verifiers|envs|configs`."""
    kinds = ["strategies", "policies", "verifiers", "envs", "configs"]
    p = argparse.ArgumentParser(prog="etts list", description="List registered components or bundled configs.")
    p.add_argument("kind", choices=kinds)
    args = p.parse_args(argv)
    if args.kind == "configs":
        from etts.presets import format_list

        print(format_list())
        return 0
    groups: dict[str, list[tuple[str, Registry]]] = {
        "strategies": [("strategies", STRATEGIES)],
        "policies": [("policies", POLICIES)],
        "envs": [("envs", ENVS)],
        "verifiers": [
            ("reasoning verifiers (verifier:)", REASONING_VERIFIERS),
            ("action verifiers (action_verifier:)", ACTION_VERIFIERS),
            ("feedback advisors (advisor:)", ADVISORS),
        ],
    }
    for title, reg in groups[args.kind]:
        print(f"{title}:")
        print("\n".join(_describe(reg)))
        for name in reg.names() if args.kind == "envs" else []:  # envs may add rows (LIBERO-Plus: asset coverage)
            if hasattr(cls := reg.get(name), "listing"):
                print(f"  {name}:", *cls.listing(), sep="\n")
    return 0
