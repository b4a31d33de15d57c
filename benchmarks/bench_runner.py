"""Local vs Ray runner throughput on tabletop (same as `etts bench runner`); JSON on the last line.

Usage: python benchmarks/bench_runner.py [--workers 2] [--episodes 12] [--image-size 384]
"""

from __future__ import annotations

import sys

from etts.bench.runner import main

if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
