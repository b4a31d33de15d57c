"""`etts reasoning parse`: JSON fields for a model's raw output, exit 0 even when partial."""

from __future__ import annotations

import json
import subprocess
import sys

from etts.cli import main
from tests.reasoning.examples import ECOT_FIELDS, ECOT_TRACE, MOLMOACT_PAPER, MOLMOACT_TRACE


def run(argv, capsys):
    rc = main(["reasoning", "parse", *argv])
    out = capsys.readouterr()
    return rc, out.out, out.err


def test_complete_ecot_file(tmp_path, capsys):
    f = tmp_path / "ecot.txt"
    f.write_text(ECOT_TRACE + " ACTION: \u0100\u0101\n")
    rc, out, _ = run(["--format", "ecot", str(f)], capsys)
    data = json.loads(out)
    assert rc == 0 and data["complete"] is True and data["missing"] == []
    assert data["fields"]["boxes"] == ECOT_FIELDS["boxes"]  # numbers, not strings
    assert data["fields"]["points"][0] == [140, 70]


def test_truncated_output_exits_zero_and_lists_missing(tmp_path, capsys):
    f = tmp_path / "cut.txt"
    f.write_text(MOLMOACT_PAPER[: MOLMOACT_PAPER.index("[[108")] + "[[108,59], [81, 8")
    rc, out, _ = run(["-f", "molmoact", str(f)], capsys)
    data = json.loads(out)
    assert rc == 0 and data["complete"] is False and data["missing"] == ["points"]
    assert len(data["fields"]["depth"]) == 100


def test_er1_image_size(tmp_path, capsys):
    f = tmp_path / "er1.txt"
    f.write_text("<think>t</think><answer><point>[[320, 240]]</point></answer>")
    rc, out, _ = run(["-f", "er1", "--image-size", "640x480", str(f)], capsys)
    assert rc == 0 and json.loads(out)["fields"]["points"] == [[128, 128]]


def test_usage_errors_exit_two(tmp_path, capsys):
    rc, _, err = run(["-f", "ecto", str(tmp_path / "x")], capsys)
    assert rc == 2 and "unknown format 'ecto'" in err
    rc, _, err = run(["-f", "text", str(tmp_path / "missing.txt")], capsys)
    assert rc == 2 and "cannot read" in err


def test_stdin_through_the_installed_entry_point():
    text = MOLMOACT_PAPER + " Based on this information, the action that the robot should take is [..."
    proc = subprocess.run(
        [sys.executable, "-m", "etts.cli", "reasoning", "parse", "--format", "molmoact", "-"],
        input=text, capture_output=True, text=True, timeout=60,
    )
    assert proc.returncode == 0, proc.stderr
    data = json.loads(proc.stdout)
    assert data["complete"] is True and data["fields"]["points"] == MOLMOACT_TRACE
