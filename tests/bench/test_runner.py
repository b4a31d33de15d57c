"""`etts bench runner`: JSON with local and Ray throughput and identical results."""

from __future__ import annotations

import json

import pytest

from etts.cli import main


@pytest.mark.slow
def test_bench_runner_prints_json_last_line(capsys):
    assert main(["bench", "runner", "--runner", "ray", "--workers", "2", "--episodes", "2", "--image-size", "64"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["episodes"] == 8 and out["workers"] == 2 and out["identical_results"] is True
    assert out["local_episodes_per_s"] > 0 and out["ray_episodes_per_s"] > 0
    assert out["speedup"] == pytest.approx(out["local_s"] / out["ray_s"], rel=1e-2)
