"""`etts eval verifier|advisor|action-verifier|action-verifiers|calibration` on tiny trained models."""

from __future__ import annotations

import json

import numpy as np
import pytest

from etts.cli import main
from etts.data import verifier_data as D
from tests.models import synthetic

pytestmark = pytest.mark.usefixtures("torch_one_thread")


@pytest.fixture(scope="module")
def steps():
    return synthetic.steps(n=16, size=16, episodes=4)


def test_eval_verifier_scores_a_trained_folder_on_its_runs_held_out_examples(tmp_path, steps, capsys):
    from etts.train import reasoning_verifier as RV

    cache = D.save_steps_cache(steps, tmp_path / "steps.npz")
    out = tmp_path / "run"
    assert RV.main(["--demos", "unused", "--out", str(out), "--cache", str(cache), "--hidden", "32", "--layers", "1",
                    "--stride", "4", "--test-stride", "4", "--batch", "4", "--max-steps", "1"]) == 0
    capsys.readouterr()
    args = ["eval", "verifier", "--demos", "unused", "--cache", str(cache), "--examples", str(out / "examples_test.jsonl")]
    assert main([*args, "--model", str(out / "model")]) == 0
    got = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    trained = json.loads((out / "summary.json").read_text())["held_out"]
    assert got["n"] == trained["n"] > 0 and got["auroc"] == pytest.approx(trained["auroc"])  # the trainer's own held-out set
    with pytest.raises(SystemExit, match="--model none needs --plan-grounding"):
        main([*args, "--model", "none"])


def test_eval_advisor_and_verifier_name_a_missing_setting(capsys):
    for cmd in ("verifier", "advisor"):
        with pytest.raises(SystemExit) as e:
            main(["eval", cmd, "--demos", "d"])
        assert e.value.code == 2
        assert "missing required setting(s): --examples" in capsys.readouterr().err


def _pairs(n: int = 12, k: int = 5, seed: int = 5):
    from etts.data.pairs import PreferenceData, make_pairs

    rng = np.random.default_rng(seed)
    errors = rng.uniform(0, 0.3, (n, k))
    return PreferenceData(
        images=rng.integers(0, 256, (n, 32, 32, 3), dtype=np.uint8), instructions=np.array(["pick up the bowl"] * n),
        experts=np.zeros((n, 7)), candidates=rng.uniform(-1, 1, (n, k, 7)), errors=errors,
        pairs=np.concatenate([np.c_[np.full(len(p), s), p] for s in range(n) if len(p := make_pairs(errors[s], rng))]),
        low=-np.ones(7), high=np.ones(7), episodes=np.arange(n) // 2, sources=np.zeros((n, k), np.int64),
    )


def test_eval_action_verifier_scores_the_validation_split_of_each_file(tmp_path, capsys):
    a, b = _pairs().save(tmp_path / "a.npz"), _pairs(seed=6).save(tmp_path / "b.npz")
    args = ["eval", "action-verifier", "--data", str(a), str(b), "--val-fraction", "0.5", "--best-of", "2"]
    assert main(args) == 0
    whole = json.loads(capsys.readouterr().out)
    assert whole["model"] == "etts:weights/action_verifier" and 0 <= whole["pair_accuracy"] <= 1
    assert main([*args, "--part", "1"]) == 0
    part = json.loads(capsys.readouterr().out)
    assert 0 < part["val_pairs"] < whole["val_pairs"]
    with pytest.raises(SystemExit, match="--part 2: there are 2 --data files"):
        main([*args, "--part", "2"])


def test_eval_action_verifiers_scores_every_row_on_the_whole_observation(tmp_path, capsys):
    from etts.models.checkpoint import random_model, save_model
    from etts.models.vocab import Vocab
    from tests.train.util import closed_loop_pairs

    data = closed_loop_pairs()
    path = data.save(tmp_path / "pairs.npz")
    model = save_model(random_model(Vocab.from_labels(synthetic.steps().labels), seed=0, **synthetic.SMALL), tmp_path / "m")
    out = tmp_path / "rows.json"
    assert main(["eval", "action-verifiers", "--data", str(path), "--scene", str(model), "--traces", "candidate,own",
                 "--json", str(out)]) == 0
    rows = json.loads(out.read_text())
    assert set(rows) == {"consensus"} | {f"scene_action:{model}:{m}:{t}" for m in ("likelihood", "distance")
                                         for t in ("candidate", "own")}
    for r in rows.values():
        assert 0 <= r["pair_accuracy"] <= 1 and r["pairs"] == len(data.pairs) and r["best_error"] <= r["random_error"]
    assert len(capsys.readouterr().out.strip().splitlines()) == 5
    # a file that keeps the agentview image alone cannot feed a verifier that reads the whole observation
    data.wrist = data.states = None
    with pytest.raises(SystemExit, match="no `wrist`, `states`"):
        main(["eval", "action-verifiers", "--data", str(data.save(tmp_path / "bare.npz")), "--scene", str(model)])


def test_eval_calibration_prints_one_row_per_calibration_file(tmp_path, capsys):
    import shutil

    from etts.train.calibration import main as calibrate
    from etts.weights import resolve

    model = tmp_path / "av"
    shutil.copytree(resolve("etts:weights/action_verifier"), model)
    path = _pairs().save(tmp_path / "held_out.npz")
    for method in ("temperature", "platt"):
        assert calibrate(["--model", str(model), "--data", str(path), "--method", method,
                          "--out", str(tmp_path / f"{method}.json")]) == 0
    capsys.readouterr()
    assert main(["eval", "calibration", str(tmp_path / "temperature.json"), str(tmp_path / "platt.json")]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("| method | a | b |") and len(lines) == 4
    assert lines[2].startswith("| temperature | ") and lines[3].startswith("| platt | ")
    assert all(line.count("|") == lines[0].count("|") for line in lines)


def test_eval_advisor_scores_a_trained_folder_on_its_runs_held_out_requests(tmp_path, steps, capsys):
    from etts.train import feedback as FB

    cache = D.save_steps_cache(steps, tmp_path / "steps.npz")
    out = tmp_path / "run"
    assert FB.main(["--demos", "unused", "--out", str(out), "--cache", str(cache), "--hidden", "32", "--layers", "1",
                    "--stride", "4", "--test-stride", "4", "--batch", "4", "--max-steps", "1", "--max-new-tokens", "8",
                    "--eval-examples", "4"]) == 0
    capsys.readouterr()
    assert main(["eval", "advisor", "--demos", "unused", "--cache", str(cache), "--examples", str(out / "examples_test.jsonl"),
                 "--model", str(out / "model"), "--n", "4", "--max-new-tokens", "8"]) == 0
    got = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    trained = json.loads((out / "summary.json").read_text())["held_out"]
    assert {k: got[k] for k in ("exact", "n")} == {k: trained[k] for k in ("exact", "n")}  # the trainer's own requests
