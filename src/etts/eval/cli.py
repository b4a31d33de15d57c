"""`etts run`, `etts config`, `etts list`."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

import yaml

from etts.config import BUNDLED_DIR, ConfigError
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


def _fail(e: Exception) -> int:
    print(f"etts: error: {e}", file=sys.stderr)
    return 2


def _warn_shadowed(plan: Any) -> None:
    from etts.eval.spec import shadowed_warnings

    for line in shadowed_warnings(plan):
        print(f"etts: warning: {line}", file=sys.stderr)


def run_main(argv: list[str]) -> int:
    """`etts run [CONFIG] [--set K=V]... [--arms A,B] [--out DIR] [--episodes N] [--runner local|ray] [--workers N] [--resume]`."""
    p = argparse.ArgumentParser(prog="etts run", description="Run every arm of a config, print the table, write the report.")
    _plan_args(p)
    p.add_argument("--out", help="output directory (default runs/<name>)")
    p.add_argument("--episodes", type=int, help="episodes per task (overrides the config)")
    p.add_argument("--runner", choices=["local", "ray"], default="local")
    p.add_argument("--workers", type=int, default=None, help="parallel workers (ray runner; default: CPUs)")
    p.add_argument("--address", default=None, help="Ray cluster address (default: start a local Ray)")
    p.add_argument("--gpus-per-worker", type=float, default=0.0, help="GPU share reserved per Ray worker")
    p.add_argument("--resume", action="store_true", help="skip episodes already in the store")
    p.add_argument("--retry-errors", action="store_true", help="with --resume, rerun episodes that failed")
    p.add_argument("--videos", type=int, default=None, metavar="K",
                   help="record MP4 rollouts of the first K episodes per arm and task")
    p.add_argument("--no-report", action="store_true", help="do not write report.md / report.html")
    p.add_argument("--no-progress", action="store_true")
    args = p.parse_args(argv)
    from etts.eval.spec import load_plan, resolved_dict

    overrides = list(args.overrides) + ([f"videos={args.videos}"] if args.videos is not None else [])
    try:
        plan = load_plan(args.config, overrides, episodes=args.episodes, out=args.out, only=args.arms)
    except (ConfigError, RegistryError) as e:
        return _fail(e)
    _warn_shadowed(plan)
    out = plan.base.out_dir()
    out.mkdir(parents=True, exist_ok=True)
    (out / "config.yaml").write_text(yaml.safe_dump(resolved_dict(plan), sort_keys=False))
    from etts.eval.metrics import dump_summaries, format_table, summarize_store
    from etts.eval.store import ResultsStore

    with ResultsStore(out / "results.sqlite") as store:
        try:
            kw = {"resume": args.resume, "progress": not args.no_progress, "retry_errors": args.retry_errors}
            if args.runner == "ray":
                from etts.eval.ray_runner import run_ray

                run_ray(plan, store, workers=args.workers, address=args.address,
                        gpus_per_worker=args.gpus_per_worker, **kw)
            else:
                from etts.eval.runner import run_local

                run_local(plan, store, **kw)
        except (RuntimeError, KeyError, ValueError) as e:
            return _fail(e)
        # with --arms, every arm in the store: a store filled a few arms at a time gets its whole table
        summaries = summarize_store(store, None if args.arms else list(plan.arms), baseline=plan.baseline)
    table = format_table(summaries)
    (out / "summary.md").write_text(table + "\n")
    (out / "summary.json").write_text(dump_summaries(summaries) + "\n")
    print(f"\n{plan.base.name}: {out / 'results.sqlite'}\n")
    print(table)
    if not args.no_report:
        from etts.eval.report import write_report

        md, page = write_report(out)
        print(f"\nreport: {md}  {page}")
    return 0


def report_main(argv: list[str]) -> int:
    """`etts report DIR [--max-videos N]`: write DIR/report.md and the self-contained DIR/report.html."""
    p = argparse.ArgumentParser(prog="etts report", description="Markdown + self-contained HTML report of a run.")
    p.add_argument("dir", help="run directory (holds results.sqlite)")
    p.add_argument("--max-videos", type=int, default=12, help="annotated rollouts to include (one per arm)")
    args = p.parse_args(argv)
    from etts.eval.report import write_report

    try:
        md, page = write_report(args.dir, max_videos=args.max_videos)
    except FileNotFoundError as e:
        return _fail(e)
    print(f"{md}\n{page}")
    return 0


def config_main(argv: list[str]) -> int:
    """`etts config CONFIG [--set K=V]...`: print the resolved, validated config as YAML."""
    p = argparse.ArgumentParser(prog="etts config", description="Print the resolved, validated config.")
    _plan_args(p)
    p.add_argument("--json", action="store_true", help="print JSON instead of YAML")
    args = p.parse_args(argv)
    from etts.eval.spec import load_plan, resolved_dict

    try:
        plan = load_plan(args.config, args.overrides, only=args.arms)
    except (ConfigError, RegistryError) as e:
        return _fail(e)
    _warn_shadowed(plan)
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
        for path in sorted(BUNDLED_DIR.rglob("*.yaml")):
            name = str(path.relative_to(BUNDLED_DIR).with_suffix(""))
            first = next((ln[1:].strip() for ln in path.read_text().splitlines() if ln.startswith("#")), "")
            print(f"  {name:<28} {first}")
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
