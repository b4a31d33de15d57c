"""Regenerates the README's results table from a real run (never typed by hand).

Usage: python scripts/readme_results.py [--config default] [--arms A,B] [--episodes N] [--out runs/readme]
                                      [--runner ray --workers 2] [--marker results]

Runs (or, with the store already there, resumes) the config and pastes its `summary.md` into
the README between the `<marker>:start` / `<marker>:end` comments, with the command that
produced it (`--config libero_object_ablations --marker ablations` fills the ablation table), and
fills the `method` block, where the README has one, with what the config's headline (reference)
arm runs (`etts config CONFIG --summary`).
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]


def main(argv: list[str] | None = None, root: Path = ROOT, run: Callable[..., Any] = subprocess.run) -> int:
    """Runs the command (`run`, in `root`) and fills `root/README.md`'s block; 2 when it has none."""
    argv = sys.argv[1:] if argv is None else argv
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--config", default="default")
    p.add_argument("--arms", default="", help="only these arms of the config (etts run --arms)")
    p.add_argument("--episodes", type=int, default=0, help="episodes per task (0: the config's)")
    p.add_argument("--out", default="runs/readme")
    p.add_argument("--runner", default="local", choices=["local", "ray"])
    p.add_argument("--workers", type=int, default=0)
    p.add_argument("--marker", default="results", help="README block to fill: <!-- MARKER:start --> ... <!-- MARKER:end -->")
    args = p.parse_args(argv)
    cmd = ["etts", "run", args.config, "--out", args.out, "--no-progress"]
    if args.arms:
        cmd += ["--arms", args.arms]
    if args.episodes:
        cmd += ["--episodes", str(args.episodes)]
    if args.runner == "ray":
        cmd += ["--runner", "ray"] + (["--workers", str(args.workers)] if args.workers else [])
    out = root / args.out
    if (out / "results.sqlite").exists():
        cmd.append("--resume")
    run(cmd, check=True, cwd=root)
    table = (out / "summary.md").read_text().strip()
    shown = " ".join(c for c in cmd if c != "--no-progress" and c != "--resume")
    regen = " ".join(["python scripts/readme_results.py", *argv])
    m = args.marker
    block = f"<!-- {m}:start -->\nProduced by `{shown}` (regenerate: `{regen}`):\n\n{table}\n<!-- {m}:end -->"
    readme = root / "README.md"
    text = readme.read_text()
    pattern = rf"<!-- {re.escape(m)}:start -->.*?<!-- {re.escape(m)}:end -->"
    if not re.search(pattern, text, flags=re.S):
        print(f"README.md has no <!-- {m}:start --> ... <!-- {m}:end --> block", file=sys.stderr)
        return 2
    text = re.sub(pattern, lambda _: block, text, flags=re.S)
    if re.search(METHOD, text, flags=re.S):  # what the headline arm runs, from its resolved config
        text = re.sub(METHOD, lambda _: method_block(args.config), text, flags=re.S)
    readme.write_text(text)
    print(table)
    return 0


METHOD = r"<!-- method:start -->.*?<!-- method:end -->"


def method_block(config: str) -> str:
    """The README's `method` block: `etts config CONFIG --summary` of the config's reference arm."""
    from etts.explain import summary
    from etts.spec.plan import load_plan

    plan = load_plan(config)
    arm = plan.reference or next(reversed(plan.arms))
    return (f"<!-- method:start -->\n{summary(plan.arms[arm], arm)}\n"
            f"(`etts config {config} --summary --arms {arm}`)\n<!-- method:end -->")


if __name__ == "__main__":
    sys.exit(main())
