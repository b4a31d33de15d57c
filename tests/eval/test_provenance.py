"""Package versions recorded in a results store, compared on resume, printed by the report."""

from __future__ import annotations

import json
import platform
import sqlite3
from importlib import metadata

from etts.cli import main
from etts.eval.store import provenance
from etts.eval.store.results import ResultsStore


def test_environment_names_python_and_the_installed_packages():
    env = provenance.environment()
    assert env["python"] == platform.python_version()
    assert env["packages"]["torch"] == metadata.version("torch") and "numpy" in env["packages"]
    assert "not-a-package" not in provenance.environment(("numpy", "not-a-package"))["packages"]


def test_differences_name_each_changed_package():
    a = {"python": "3.11.2", "packages": {"torch": "2.13.0", "transformers": "5.1.0", "vllm": "0.9"}}
    b = {"python": "3.11.2", "packages": {"torch": "2.13.0", "transformers": "5.27.1"}}
    assert provenance.differences(a, b) == ["transformers: 5.1.0 -> 5.27.1", "vllm: 0.9 -> absent"]
    assert provenance.differences(a, a) == []
    assert provenance.describe(b) == "python 3.11.2, torch 2.13.0, transformers 5.27.1"


def test_record_keeps_each_distinct_environment_once(tmp_path):
    with ResultsStore(tmp_path / "results.sqlite") as store:
        assert provenance.record(store) == [] and provenance.record(store) == []
        assert len(store.get_meta("environments")) == 1
        old = {"python": "3.0.0", "packages": {"torch": "0.1"}}
        store.set_meta("environments", [old])
        changed = provenance.record(store)
        assert "python: 3.0.0 -> " + platform.python_version() in changed and "torch: 0.1 -> " + metadata.version("torch") in changed
        assert store.get_meta("environments")[0] == old and len(store.get_meta("environments")) == 2


def test_resume_under_other_versions_warns_and_the_report_says_so(tmp_path, capsys):
    args = ["run", "tabletop", "--out", str(tmp_path), "--episodes", "1", "--set", "tasks=[tabletop/0]", "--no-progress"]
    assert main(args) == 0
    assert "Software: python " in (tmp_path / "report.md").read_text()
    con = sqlite3.connect(tmp_path / "results.sqlite")
    envs = json.loads(con.execute("SELECT value FROM meta WHERE key='environments'").fetchone()[0])
    envs[0]["packages"]["torch"] = "0.1"
    with con:
        con.execute("UPDATE meta SET value=? WHERE key='environments'", (json.dumps(envs),))
    con.close()
    capsys.readouterr()
    assert main([*args, "--resume"]) == 0
    err = capsys.readouterr().err
    assert "was started under other package versions (torch: 0.1 -> " in err
    report = (tmp_path / "report.md").read_text()
    assert "filled under 2 package environments (torch: 0.1 -> " in report


def test_a_store_with_episodes_but_no_versions_says_they_are_unknown(tmp_path, capsys):
    args = ["run", "tabletop", "--out", str(tmp_path), "--episodes", "1", "--set", "tasks=[tabletop/0]", "--no-progress"]
    assert main(args) == 0
    con = sqlite3.connect(tmp_path / "results.sqlite")
    with con:
        con.execute("DELETE FROM meta WHERE key='environments'")  # as a store from before etts recorded them
    capsys.readouterr()
    assert main([*args, "--resume"]) == 0
    assert "(earlier episodes: package versions not recorded)" in capsys.readouterr().err
    assert "package environments (earlier episodes: package versions not recorded)" in (tmp_path / "report.md").read_text()
    # odd shapes are dropped, not a crash
    with con:
        con.execute("UPDATE meta SET value=? WHERE key='environments'", (json.dumps(["junk", {"packages": None}]),))
    assert main([*args, "--resume"]) == 0
    con.close()
