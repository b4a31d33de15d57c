"""`etts report DIR --paired ARM --against A,B` and `--plan-share ARM` on a real (tabletop) run store."""

from __future__ import annotations

import pytest

from etts.cli import main
from etts.eval.runner import run_local
from etts.eval.store.reader import read_run
from etts.eval.store.results import ResultsStore
from etts.spec.plan import load_plan


def _run(tmp_path, tasks: str, episodes: int, arms: list[str]):
    plan = load_plan("tabletop_table", [f"tasks=[{tasks}]"], episodes=episodes, out=str(tmp_path), only=arms)
    with ResultsStore(tmp_path / "results.sqlite") as store:
        run_local(plan, store, progress=False)
        return read_run(store).episodes()


def test_paired_counts_each_arms_lone_wins_against_the_others(tmp_path, capsys):
    eps = _run(tmp_path, "tabletop/0,tabletop/1", 2, ["base", "etts", "best_of_n"])
    ok = {(e.arm, e.task, e.episode): e.success for e in eps}
    wins = sum(ok[("etts", t, k)] and not ok[("base", t, k)] for a, t, k in ok if a == "etts")
    losses = sum(ok[("base", t, k)] and not ok[("etts", t, k)] for a, t, k in ok if a == "etts")
    assert main(["report", str(tmp_path), "--paired", "etts", "--against", "base,best_of_n"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0] == "| etts against | episodes | etts | other | etts alone / other alone | exact McNemar p |"
    base_row = next(line for line in out if line.startswith("| base | 4 |"))
    assert f"| +{wins} / −{losses} |" in base_row
    assert any(line.startswith("| etts | ") and line.count("/2") == 2 for line in out)  # per task, 2 episodes each
    assert not (tmp_path / "report.md").exists()  # a section is printed, no report written


def test_paired_names_the_runs_arms_when_asked_for_one_it_lacks(tmp_path, capsys):
    _run(tmp_path, "tabletop/0", 1, ["base", "etts"])
    with pytest.raises(SystemExit) as e:
        main(["report", str(tmp_path), "--paired", "etts", "--against", "base,etss"])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "no finished episodes of etss" in err and "its arms: base, etts" in err


def test_paired_needs_against_and_a_store(tmp_path, capsys):
    with pytest.raises(SystemExit):
        main(["report", str(tmp_path), "--paired", "etts"])
    assert "--paired ARM and --against A,B go together" in capsys.readouterr().err
    assert main(["report", str(tmp_path), "--paired", "etts", "--against", "base"]) == 2
    assert "no results.sqlite" in capsys.readouterr().err


def test_plan_share_splits_executed_traces_by_the_mode_that_chose_them():
    from etts.eval.report.plan_share import executed_by_mode
    from etts.eval.store.rows import CandidateRow, ReasoningRow, StepRow

    right = ReasoningRow("TASK: t PLAN: pick up the black bowl, place the black bowl on the plate SUBTASK: move to the black bowl")
    wrong = ReasoningRow("TASK: t PLAN: pick up the cream cheese, place the cream cheese in the bowl SUBTASK: move to the cream cheese")
    cands = (CandidateRow(1, 0, reasoning_id=0), CandidateRow(1, 1, reasoning_id=1))

    def step(mode: str, executed: int, is_decision: bool = True) -> StepRow:
        return StepRow("a", "t", 0, 0, 0, is_decision, mode, executed=executed, reasonings=(right, wrong), candidates=cands)

    steps = [step("greedy", 0), step("explore", 1), step("explore", 0), step("fallback", 1), step("base", 1, False)]
    got = executed_by_mode(steps, "pick up the black bowl, place the black bowl on the plate")
    assert got == {("greedy", True): 1, ("explore", False): 1, ("explore", True): 1, ("fallback", False): 1}


def test_plan_share_names_the_runs_arms_when_asked_for_one_it_lacks(tmp_path, capsys):
    _run(tmp_path, "tabletop/0", 1, ["base", "etts"])
    with pytest.raises(SystemExit) as e:
        main(["report", str(tmp_path), "--plan-share", "etss"])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "no finished episodes of arm 'etss'" in err and "its arms: base, etts" in err
