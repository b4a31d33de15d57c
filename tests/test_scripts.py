"""The analysis scripts under scripts/ on a real (tabletop) run store."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

from etts.eval.reader import read_run
from etts.eval.runner import run_local
from etts.eval.spec import load_plan
from etts.eval.store import ResultsStore

ROOT = Path(__file__).resolve().parents[1]


def _script(name: str):
    spec = importlib.util.spec_from_file_location(name, ROOT / "scripts" / f"{name}.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_paired_table_counts_each_arms_lone_wins_against_the_others(tmp_path, capsys):
    plan = load_plan("tabletop_table", ["tasks=[tabletop/0,tabletop/1]"], episodes=2, out=str(tmp_path), only=["base", "etts", "best_of_n"])
    with ResultsStore(tmp_path / "results.sqlite") as store:
        run_local(plan, store, progress=False)
        eps = read_run(store).episodes()
    ok = {(e.arm, e.task, e.episode): e.success for e in eps}
    wins = sum(ok[("etts", t, k)] and not ok[("base", t, k)] for _, t, k in ok if _ == "etts")
    losses = sum(ok[("base", t, k)] and not ok[("etts", t, k)] for _, t, k in ok if _ == "etts")
    assert _script("paired_table").main([str(tmp_path), "--arm", "etts", "--against", "base,best_of_n"]) == 0
    out = capsys.readouterr().out.splitlines()
    base_row = next(line for line in out if line.startswith("| base | 4 |"))
    assert f"| +{wins} / −{losses} |" in base_row
    assert any(line.startswith("| etts | ") and line.count("/2") == 2 for line in out)  # per task, 2 episodes each


def test_paired_table_names_the_runs_arms_when_asked_for_one_it_lacks(tmp_path, capsys):
    plan = load_plan("tabletop_table", ["tasks=[tabletop/0]"], episodes=1, out=str(tmp_path), only=["base", "etts"])
    with ResultsStore(tmp_path / "results.sqlite") as store:
        run_local(plan, store, progress=False)
    with pytest.raises(SystemExit) as e:
        _script("paired_table").main([str(tmp_path), "--arm", "etts", "--against", "base,etss"])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "no finished episodes of etss" in err and "its arms: base, etts" in err


def test_eval_action_verifiers_scores_every_row_on_the_whole_observation(tmp_path, capsys, monkeypatch):
    import json

    from etts.models.checkpoint import random_model, save_model
    from etts.models.vocab import Vocab
    from tests.models import synthetic
    from tests.train.util import closed_loop_pairs

    data = closed_loop_pairs()
    pairs = data.pairs
    path = data.save(tmp_path / "pairs.npz")
    model = save_model(random_model(Vocab.from_labels(synthetic.steps().labels), seed=0, **synthetic.SMALL), tmp_path / "m")
    out = tmp_path / "rows.json"
    monkeypatch.setattr("sys.argv", ["x", "--data", str(path), "--scene", str(model), "--traces", "candidate,own",
                                     "--json", str(out)])
    assert _script("eval_action_verifiers").main() == 0
    rows = json.loads(out.read_text())
    assert set(rows) == {"consensus"} | {f"scene_action:{model}:{m}:{t}" for m in ("likelihood", "distance")
                                         for t in ("candidate", "own")}
    for r in rows.values():
        assert 0 <= r["pair_accuracy"] <= 1 and r["pairs"] == len(pairs) and r["best_error"] <= r["random_error"]
    assert len(capsys.readouterr().out.strip().splitlines()) == 5
    # a file that keeps the agentview image alone cannot feed a verifier that reads the whole observation
    data.wrist = data.states = None
    monkeypatch.setattr("sys.argv", ["x", "--data", str(data.save(tmp_path / "bare.npz")), "--scene", str(model)])
    with pytest.raises(SystemExit, match="no `wrist`, `states`"):
        _script("eval_action_verifiers").main()


def test_plan_share_splits_executed_traces_by_the_mode_that_chose_them():
    from etts.eval.rows import CandidateRow, ReasoningRow, StepRow

    right = ReasoningRow("TASK: t PLAN: pick up the black bowl, place the black bowl on the plate SUBTASK: move to the black bowl")
    wrong = ReasoningRow("TASK: t PLAN: pick up the cream cheese, place the cream cheese in the bowl SUBTASK: move to the cream cheese")
    cands = (CandidateRow(1, 0, reasoning_id=0), CandidateRow(1, 1, reasoning_id=1))

    def step(mode: str, executed: int, is_decision: bool = True) -> StepRow:
        return StepRow("a", "t", 0, 0, 0, is_decision, mode, executed=executed, reasonings=(right, wrong), candidates=cands)

    steps = [step("greedy", 0), step("explore", 1), step("explore", 0), step("fallback", 1), step("base", 1, False)]
    got = _script("plan_share").executed_by_mode(steps, "pick up the black bowl, place the black bowl on the plate")
    assert got == {("greedy", True): 1, ("explore", False): 1, ("explore", True): 1, ("fallback", False): 1}


def test_plan_share_names_the_runs_arms_when_asked_for_one_it_lacks(tmp_path, capsys):
    plan = load_plan("tabletop_table", ["tasks=[tabletop/0]"], episodes=1, out=str(tmp_path), only=["base", "etts"])
    with ResultsStore(tmp_path / "results.sqlite") as store:
        run_local(plan, store, progress=False)
    with pytest.raises(SystemExit) as e:
        _script("plan_share").main([str(tmp_path), "--arm", "etss"])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "no finished episodes of arm 'etss'" in err and "its arms: base, etts" in err
