"""The maintainer scripts under scripts/ (what users run is a command of the package)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _script(name: str):
    spec = importlib.util.spec_from_file_location(name, ROOT / "scripts" / f"{name}.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_every_script_is_tested_here():
    assert sorted(p.stem for p in (ROOT / "scripts").glob("*.py")) == ["readme_results"]


def test_readme_results_pastes_the_runs_summary_with_its_command_between_the_markers(tmp_path, capsys):
    (tmp_path / "README.md").write_text("# x\n<!-- results:start -->\nold table\n<!-- results:end -->\nafter\n")
    calls = []

    def run(cmd, check, cwd):
        calls.append(cmd)
        (Path(cwd) / "runs/r").mkdir(parents=True, exist_ok=True)
        (Path(cwd) / "runs/r/summary.md").write_text("| arm | SR |\n|---|---|\n| etts | 3/4 |\n")
        (Path(cwd) / "runs/r/results.sqlite").touch()

    argv = ["--config", "tabletop", "--out", "runs/r", "--runner", "ray", "--workers", "2"]
    mod = _script("readme_results")
    assert mod.main(argv, root=tmp_path, run=run) == 0
    assert calls == [["etts", "run", "tabletop", "--out", "runs/r", "--no-progress", "--runner", "ray", "--workers", "2"]]
    text = (tmp_path / "README.md").read_text()
    assert text == ("# x\n<!-- results:start -->\nProduced by `etts run tabletop --out runs/r --runner ray --workers 2` "
                    "(regenerate: `python scripts/readme_results.py " + " ".join(argv) + "`):\n\n"
                    "| arm | SR |\n|---|---|\n| etts | 3/4 |\n<!-- results:end -->\nafter\n")
    assert mod.main(argv, root=tmp_path, run=run) == 0 and calls[-1][-1] == "--resume"  # the store is there: resume
    assert mod.main([*argv, "--marker", "ablations"], root=tmp_path, run=run) == 2
    assert "README.md has no <!-- ablations:start -->" in capsys.readouterr().err


def test_readme_results_fills_the_method_block_with_what_the_headline_arm_runs(tmp_path):
    from etts.explain import summary
    from etts.spec.plan import load_plan

    (tmp_path / "README.md").write_text("<!-- method:start -->\nold\n<!-- method:end -->\n"
                                        "<!-- results:start -->\n<!-- results:end -->\n")

    def run(cmd, check, cwd):
        (Path(cwd) / "runs/r").mkdir(parents=True, exist_ok=True)
        (Path(cwd) / "runs/r/summary.md").write_text("| arm |\n")

    assert _script("readme_results").main(["--config", "tabletop_table", "--out", "runs/r"], root=tmp_path, run=run) == 0
    plan = load_plan("tabletop_table")
    text = (tmp_path / "README.md").read_text()
    assert f"<!-- method:start -->\n{summary(plan.arms[plan.reference], plan.reference)}\n" in text
    assert f"(`etts config tabletop_table --summary --arms {plan.reference}`)\n<!-- method:end -->" in text
