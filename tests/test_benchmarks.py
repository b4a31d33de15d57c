"""The studies under benchmarks/ whose commands and figures the docs cite: each parses its command line,
and the cheap ones reproduce what the docs report."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = sorted(p.name for p in (ROOT / "benchmarks").glob("*.py"))


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, *args], capture_output=True, text=True, cwd=ROOT, timeout=300)


def test_these_are_the_studies():
    assert SCRIPTS == ["arch_compare.py", "bench_downsample.py", "closed_loop.py", "plan_choice.py",
                       "rewrite_knowledge.py", "takeover.py"]


@pytest.mark.parametrize("script", SCRIPTS)
def test_each_study_parses_its_command_line(script):
    r = _run(f"benchmarks/{script}", "--help")
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("usage:")


def test_rewrite_knowledge_gives_the_figures_the_plan_grounding_page_cites():
    r = _run("benchmarks/rewrite_knowledge.py", "--suite", "libero_goal", "--learn", "tune,train", "--held-out", "eval")
    assert r.returncode == 0, r.stderr
    got = json.loads(r.stdout.strip().splitlines()[-1])
    assert got["pick_and_place"] == {"right": 64, "of": 86, "accuracy": 0.744}  # docs/experiments/goal-paraphrase-gate.md


def test_the_downsample_is_the_float_mean_rounded():
    r = _run("benchmarks/bench_downsample.py", "--images", "20", "--size", "16", "--source", "32")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout.strip().splitlines()[-1])["identical"] is True
