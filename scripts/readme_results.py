"""Regenerates the README's results table from a real run (never typed by hand).

Usage: python scripts/readme_results.py [--episodes 8] [--out runs/readme]
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--config", default="default")
    p.add_argument("--episodes", type=int, default=8)
    p.add_argument("--out", default="runs/readme")
    args = p.parse_args()
    cmd = ["etts", "run", args.config, "--episodes", str(args.episodes), "--out", args.out, "--no-progress"]
    out = Path(args.out)
    if (out / "results.sqlite").exists():
        cmd.append("--resume")
    subprocess.run(cmd, check=True, cwd=ROOT)
    table = (ROOT / out / "summary.md").read_text().strip()
    shown = " ".join(c for c in cmd if c != "--no-progress" and c != "--resume")
    block = f"<!-- results:start -->\nProduced by `{shown}` (regenerate: `python scripts/readme_results.py`):\n\n{table}\n<!-- results:end -->"
    readme = ROOT / "README.md"
    text = readme.read_text()
    new = re.sub(r"<!-- results:start -->.*?<!-- results:end -->", block, text, flags=re.S)
    readme.write_text(new)
    print(table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
