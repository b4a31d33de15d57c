"""`etts bench serve`: a JSON last line comparing served and in-process latency on tabletop."""

from __future__ import annotations

import json

import pytest

from etts.cli import main


@pytest.mark.filterwarnings("ignore:connect\\(\\) must be used as a context manager:DeprecationWarning")
def test_bench_serve_prints_json_with_matching_actions(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bench", "serve", "tabletop", "--episodes", "1", "--max-steps", "20"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["calls"] == 20 and out["identical_actions"] is True
    assert out["inprocess_ms"] > 0 and out["served_ms"] > 0
    assert out["overhead_ms"] == pytest.approx(out["served_ms"] - out["inprocess_ms"], abs=1e-3)
    assert out["frame_bytes"] > 64 * 64 * 3  # the image really travelled


def test_bench_serve_reports_config_errors(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bench", "serve", "tabletop", "--arm", "nope"]) == 2
    assert "tabletop: no arm named 'nope' (arms: " in capsys.readouterr().err
