"""The `etts` command line: run, config, list, errors."""

from __future__ import annotations

import shutil
import sqlite3
import subprocess

import pytest

from etts.cli import main


def test_run_all_strategies_prints_table_and_writes_store(tmp_path, capsys):
    out = tmp_path / "run"
    rc = main(["run", "tabletop_table", "--out", str(out), "--episodes", "1", "--set", "tasks=[tabletop/0]", "--no-progress"])
    assert rc == 0
    text = capsys.readouterr().out
    arms = ["base", "best_of_n", "robomonkey", "wo_feedback", "wo_reasoning_scaling", "wo_action_scaling",
            "wo_joint_scoring", "wo_history", "wo_epsilon_greedy", "etts"]
    for arm in arms:
        assert f"| {arm} |" in text
    con = sqlite3.connect(out / "results.sqlite")
    rows = con.execute("SELECT arm, task, episode, seed, success, steps, status FROM episodes").fetchall()
    assert sorted(r[0] for r in rows) == sorted(arms)
    assert all(r[1] == "tabletop/0" and r[3] == 42 and r[6] == "ok" and r[5] > 0 for r in rows)
    assert (out / "config.yaml").is_file() and (out / "summary.md").is_file()


def test_repeats_run_every_arm_with_the_same_three_seeds_and_report_mean_sd(tmp_path, capsys):
    import json

    from etts.spec.plan import repeat_seed

    out = tmp_path / "rep"
    rc = main(["run", "tabletop", "--out", str(out), "--episodes", "2", "--repeats", "3", "--no-progress",
               "--set", "tasks=[tabletop/0]", "--set", "arms=[{name: base, include: [strategies/base.yaml]}, "
               "{name: etts, include: [strategies/etts.yaml]}]"])
    assert rc == 0
    text = capsys.readouterr().out
    con = sqlite3.connect(out / "results.sqlite")
    seeds = {arm: sorted({s for (s,) in con.execute("SELECT DISTINCT seed FROM episodes WHERE arm=?", (arm,))})
             for arm in ("base", "etts")}
    assert seeds["base"] == seeds["etts"] == sorted([42, repeat_seed(42, 1), repeat_seed(42, 2)])
    assert con.execute("SELECT COUNT(*) FROM episodes").fetchone()[0] == 2 * 3 * 2
    assert "SR mean ± s.d. (repeats)" in text and "(3) |" in text
    summary = json.loads((out / "summary.json").read_text())
    assert all(len(s["repeat_sr"]) == 3 for s in summary)
    assert "SR mean ± s.d. (repeats)" in (out / "report.md").read_text()


def test_run_summary_shows_the_share_of_decisions_per_mode(tmp_path, capsys):
    """accept / explore / fallback shares of the verified decisions, counted from the store."""
    out = tmp_path / "modes"
    assert main(["run", "tabletop", "--out", str(out), "--episodes", "1", "--no-progress", "--no-report",
                 "--set", "tasks=[tabletop/0]"]) == 0
    text = capsys.readouterr().out
    con = sqlite3.connect(out / "results.sqlite")
    counts = dict(con.execute("SELECT mode, COUNT(*) FROM decisions WHERE is_decision=1 GROUP BY mode").fetchall())
    n = sum(counts.values())
    cell = " / ".join(f"{100 * counts.get(m, 0) / n:.0f}" for m in ("greedy", "explore", "fallback"))
    assert "accept / explore / fallback (%)" in text and f"| {cell} |" in text


def test_run_refuses_to_mix_into_existing_store_without_resume(tmp_path, capsys):
    args = ["run", "tabletop", "--out", str(tmp_path), "--episodes", "1", "--set", "tasks=[tabletop/1]",
            "--no-progress"]
    assert main(args) == 0
    assert main(args) == 2
    assert "--resume" in capsys.readouterr().err
    assert main([*args, "--resume"]) == 0
    con = sqlite3.connect(tmp_path / "results.sqlite")
    assert con.execute("SELECT COUNT(*) FROM episodes").fetchone()[0] == 1


def test_config_prints_resolved(capsys):
    assert main(["config", "tabletop", "--set", "strategy.epsilon=0.25"]) == 0
    assert "epsilon: 0.25" in capsys.readouterr().out
    assert main(["config", "tabletop_table"]) == 0
    assert "wo_feedback:" in capsys.readouterr().out


def test_config_shows_the_values_the_arms_run_with_not_an_overridden_top_level(capsys):
    import yaml

    # tabletop's base strategy says interval 10, but all_arms gives every arm 2
    assert main(["config", "tabletop"]) == 0
    data = yaml.safe_load(capsys.readouterr().out)
    assert [a["strategy"]["interval"] for a in data["arms"].values()] == [2]
    assert data["strategy"]["interval"] == 2
    assert main(["config", "tabletop_table"]) == 0
    data = yaml.safe_load(capsys.readouterr().out)
    assert "strategy" not in data  # the arms' strategies differ: none is shown as the run's
    assert data["env"]["type"] == "tabletop" and len(data["arms"]) == 10
    assert {a["strategy"]["interval"] for a in data["arms"].values()} == {2}


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("strategy.epsilon=1.5", "strategy.epsilon must be in [0, 1], got 1.5"),
        ("strategy.type=etss", "unknown strategy 'etss'; did you mean 'etts'?"),
        ("strategy.normalizer=zscore", "strategy.normalizer must be one of"),
        ("env.type=tabletopp", "unknown env 'tabletopp'; did you mean 'tabletop'"),
    ],
)
def test_bad_config_exits_nonzero_naming_key(override, message, capsys):
    assert main(["config", "tabletop", "--set", override]) == 2
    assert message in capsys.readouterr().err


@pytest.mark.parametrize("kind", ["strategies", "policies", "verifiers", "envs", "configs"])
def test_list(kind, capsys):
    assert main(["list", kind]) == 0
    assert capsys.readouterr().out.strip()


def test_unknown_command(capsys):
    assert main(["frobnicate"]) == 2
    assert "unknown command" in capsys.readouterr().err


def test_entry_point_installed():
    exe = shutil.which("etts")
    assert exe is not None
    r = subprocess.run([exe, "list", "strategies"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and "robomonkey" in r.stdout


def test_run_arms_runs_only_the_selected_arms_and_resumes_into_the_whole_preset(tmp_path, capsys):
    out = tmp_path / "run"
    args = ["run", "tabletop_table", "--out", str(out), "--episodes", "1", "--set", "tasks=[tabletop/0]", "--no-progress",
            "--no-report"]
    assert main([*args, "--arms", "base,etts"]) == 0
    con = sqlite3.connect(out / "results.sqlite")
    assert sorted(r[0] for r in con.execute("SELECT arm FROM episodes")) == ["base", "etts"]
    before = con.execute("SELECT arm, success, steps, finished_at FROM episodes ORDER BY arm").fetchall()
    assert main([*args, "--resume", "--arms", "base,etts,robomonkey"]) == 0
    after = con.execute("SELECT arm, success, steps, finished_at FROM episodes ORDER BY arm").fetchall()
    assert [r[0] for r in after] == ["base", "etts", "robomonkey"] and after[:2] == before  # not rerun
    # the store lists the arms in the whole preset's order, and the printed table has all of them
    assert [r[0] for r in con.execute("SELECT name FROM arms ORDER BY position")] == ["base", "robomonkey", "etts"]
    text = capsys.readouterr().out
    assert all(f"| {arm} |" in text for arm in ("base", "robomonkey", "etts"))
    assert main([*args, "--resume", "--arms", "base,etts"]) == 0  # nothing left to run
    text = capsys.readouterr().out
    assert all(f"| {arm} |" in text for arm in ("base", "robomonkey", "etts"))
    assert main([*args, "--resume", "--arms", "base,etss"]) == 2
    assert "arms: no arm named 'etss'" in capsys.readouterr().err


def test_empty_arms_list_is_refused_with_an_example(capsys):
    with pytest.raises(SystemExit) as e:
        main(["config", "tabletop_table", "--arms", " , "])
    assert e.value.code == 2 and "give at least one arm name, e.g. --arms base,etts" in capsys.readouterr().err


@pytest.mark.faults
@pytest.mark.parametrize(("setting", "message"), [
    ("seed=-1", "etts: error: seed must be in [0, 2^63), got -1"),
    (f"seed={2**64}", "etts: error: seed must be an integer in [-2^63, 2^63), got 18446744073709551616"),
    ("all_arms.strategy.threshold=.nan", "etts: error: arm 'etts': strategy.threshold must be a finite number, got nan"),
    ("all_arms.strategy.reasoning_samples=1000000", "samples per decision, over the cap of 10000"),
])
def test_a_run_with_an_out_of_bounds_value_is_refused_before_it_starts(tmp_path, capsys, setting, message):
    out = tmp_path / "run"
    assert main(["run", "tabletop", "--out", str(out), "--no-report", "--no-progress", "--set", setting]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1 and not out.exists()


@pytest.mark.faults
@pytest.mark.parametrize(("text", "message"), [
    (b'include: tabletop\nname: "\xff"\n', "c.yaml: not UTF-8 text"),
    (b"include: 5\n", "c.yaml: include must be a config name or a list of config names, got 5"),
    (b"include: tabletop\nall_arms: " + b"[" * 3000 + b"]" * 3000 + b"\n", "c.yaml: not valid YAML: nested more than 64"),
])
def test_a_malformed_config_file_is_one_line_and_exit_2(tmp_path, capsys, text, message):
    (tmp_path / "c.yaml").write_bytes(text)
    assert main(["config", str(tmp_path / "c.yaml")]) == 2
    err = capsys.readouterr().err
    assert message in err and err.startswith("etts: error: ") and err.count("\n") == 1


@pytest.mark.faults
def test_an_out_that_names_a_file_is_a_message_and_exit_2(tmp_path, capsys):
    afile = tmp_path / "notes.txt"
    afile.write_text("mine\n")
    for out in (afile, afile / "run"):
        assert main(["run", "tabletop", "--out", str(out), "--episodes", "1", "--no-progress", "--no-report"]) == 2
        err = capsys.readouterr().err
        assert f"{afile} is a file where a directory belongs" in err and "Traceback" not in err
    assert afile.read_text() == "mine\n"


@pytest.mark.faults
def test_ctrl_c_is_one_line_exit_130_and_a_resume_finishes_the_run_exactly(tmp_path):
    import signal
    import sys
    import time

    from tests.eval.util import episode_count

    args = ["run", "tabletop", "--episodes", "30", "--set", "tasks=[tabletop/0]", "--no-progress", "--no-report"]
    out, ref = tmp_path / "run", tmp_path / "ref"
    # a child inherits an ignored SIGINT (pytest started in the background by a non-interactive shell
    # has one), and Python then installs no KeyboardInterrupt handler: give the run the default
    proc = subprocess.Popen([sys.executable, "-m", "etts.cli", *args, "--out", str(out)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.monotonic() + 90
    while episode_count(out / "results.sqlite") < 3 and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err
    assert [line for line in err.splitlines() if "interrupted" in line] == [
        f"etts: interrupted; every episode that finished is in {out / 'results.sqlite'}: rerun with --resume "
        "to run the rest"]
    assert not (out / "results.sqlite.lock").exists()
    assert main([*args, "--out", str(out), "--resume"]) == 0
    assert main([*args, "--out", str(ref)]) == 0
    q = "SELECT arm, task, episode, seed, success, steps, status FROM episodes ORDER BY arm, task, episode"
    assert (sqlite3.connect(out / "results.sqlite").execute(q).fetchall()
            == sqlite3.connect(ref / "results.sqlite").execute(q).fetchall())


def test_run_replan_executes_chunks_and_records_the_protocol(tmp_path):
    """`--replan K` runs each query's chunk of K actions open loop (held for the per-step tabletop
    policy) and is part of the arm's recorded config."""
    import json
    import sqlite3

    out = tmp_path / "r"
    assert main(["run", "tabletop", "--episodes", "1", "--replan", "3", "--set", "tasks=[tabletop/0]",
                 "--no-report", "--no-progress", "--out", str(out)]) == 0
    with sqlite3.connect(out / "results.sqlite") as con:
        cfg = json.loads(con.execute("SELECT config FROM arms").fetchone()[0])
        steps = [r[0] for r in con.execute("SELECT step FROM decisions ORDER BY step")]
    assert cfg["replan"] == 3 and cfg["chunk_fill"] == "auto"
    assert steps[:3] == [0, 3, 6]  # one query every 3 control steps
