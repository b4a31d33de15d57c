"""`etts train scene-action`: the action head taught the expert's actions at closed-loop states."""

import json

import numpy as np
import pytest
import torch

from etts.models.checkpoint import load_model, random_model, save_model
from etts.models.vocab import Vocab
from etts.registry import ACTION_VERIFIERS
from etts.train.scene_action import (
    TRAINED,
    SceneActionTrainConfig,
    distance_scores,
    evaluate,
    expected_actions,
    main,
    state_inputs,
    train,
)
from etts.types import Observation
from tests.models import synthetic
from tests.train.util import closed_loop_pairs

EXPERT = np.array([0.8, -0.6, 0.4, 0.0, 0.2, -0.3, 1.0])
"""What the expert does at every state of the test's pairs file (one action, so that a tiny random
model, whose features barely tell its random states apart, can learn it)."""


@pytest.fixture(scope="module")
def start(tmp_path_factory):
    path = tmp_path_factory.mktemp("scene_action") / "model"
    save_model(random_model(Vocab.from_labels(synthetic.steps().labels), seed=1, text_scope="plan", **synthetic.SMALL), path)
    return str(path)


@pytest.fixture(scope="module")
def pairs(tmp_path_factory):
    folder = tmp_path_factory.mktemp("pairs")
    data = closed_loop_pairs(s=60, k=8, policy=6, seed=3, episodes=15, expert=EXPERT)
    return data, str(data.save(folder / "pairs.npz"))


def test_training_learns_the_expert_and_keeps_the_best_held_out_epoch(start, pairs, tmp_path):
    data, path = pairs
    cfg = SceneActionTrainConfig(data=[path], model=start, out=str(tmp_path / "run"), epochs=15, lr=3e-3, batch=16,
                                 val_fraction=0.2, export=str(tmp_path / "shipped"))
    summary = train(cfg, progress=False)
    assert summary["states"] == 60 and summary["held_out_states"] == 12  # 3 of 15 episodes, 4 states each
    epochs = summary["epochs"]
    assert [e["epoch"] for e in epochs] == list(range(16)) and epochs[0]["loss"] is None
    assert epochs[-1]["loss"] < epochs[1]["loss"]  # the cross-entropy to the expert's bins falls
    kept = max(epochs, key=lambda e: e["pair_accuracy"])
    assert summary["kept_epoch"] == kept["epoch"]
    assert summary["held_out"]["pair_accuracy"] == kept["pair_accuracy"] >= epochs[0]["pair_accuracy"]
    assert json.loads((tmp_path / "run" / "summary.json").read_text())["kept_epoch"] == kept["epoch"]
    assert (tmp_path / "run" / "train_config.yaml").is_file()
    # the saved model is the kept epoch's: re-scoring the held-out states reproduces its figure
    model = load_model(tmp_path / "run" / "model")
    val = data.subset(data.held_out_samples(0.2, np.random.default_rng(0)))
    h, r = state_inputs(model, val)
    assert evaluate(model, val, h, r)["pair_accuracy"] == pytest.approx(summary["held_out"]["pair_accuracy"])
    # only the action path changed; the encoder and the reasoning heads are the start model's
    before, after = load_model(start).state_dict(), model.state_dict()
    changed = {k.split(".")[0] for k in after if not torch.equal(before[k], after[k])}
    assert changed and changed <= set(TRAINED)
    # the float16 export scores as the verifier the config names, like the kept model
    shipped = ACTION_VERIFIERS.get("scene_action")(model=str(tmp_path / "shipped"), mode="distance", trace="own").build()
    obs = Observation(images={"agentview": data.images[0], "wrist": data.wrist[0]}, state=data.states[0],
                      instruction=str(data.instructions[0]))
    h0, r0 = state_inputs(model, data.subset(np.array([0])))
    np.testing.assert_allclose(shipped.score(obs, obs.instruction, None, data.candidates[0]),
                               distance_scores(expected_actions(model, h0, r0), data.candidates[:1])[0], atol=1e-3)


def test_the_trained_verifier_ranks_unseen_states_by_the_expert_under_its_own_trace(start, pairs, tmp_path):
    """On held-out episodes the trained head's distance orders the pairs far better than the start
    model's (it has learnt what the expert does), and `trace: own` ignores the candidate's trace."""
    from etts.types import Reasoning

    data, path = pairs
    summary = train(SceneActionTrainConfig(data=[path], model=start, out=str(tmp_path / "run"), epochs=40, lr=3e-3,
                                           batch=16), progress=False)
    assert summary["held_out"]["pair_accuracy"] > summary["start"]["pair_accuracy"] + 0.15
    assert summary["held_out"]["expert_mse"] < summary["start"]["expert_mse"]
    v = ACTION_VERIFIERS.get("scene_action")(model=str(tmp_path / "run" / "model"), mode="distance", trace="own").build()
    obs = Observation(images={"agentview": data.images[0], "wrist": data.wrist[0]}, state=data.states[0],
                      instruction=str(data.instructions[0]))
    with_trace = v.score(obs, obs.instruction, Reasoning(text="t", format="ecot", fields=synthetic.label(1)), data.candidates[0])
    np.testing.assert_array_equal(with_trace, v.score(obs, obs.instruction, None, data.candidates[0]))
    candidate = ACTION_VERIFIERS.get("scene_action")(model=str(tmp_path / "run" / "model"), mode="distance").build()
    assert not np.array_equal(candidate.score(obs, obs.instruction, Reasoning(text="t", format="ecot",
                                                                              fields=synthetic.label(1)), data.candidates[0]),
                              with_trace)


def test_bad_input_is_refused_with_the_fix(start, pairs, tmp_path, capsys):
    data, path = pairs
    bare = closed_loop_pairs(s=4)
    bare.wrist = bare.states = None
    bare_path = str(bare.save(tmp_path / "bare.npz"))
    with pytest.raises(SystemExit, match=r"keep the agentview image only \(no `wrist`, `states`\).*etts data action-pairs"):
        main(["--data", bare_path, "--model", start, "--out", str(tmp_path / "o")])
    with pytest.raises(SystemExit, match="no such file: nowhere.npz"):
        main(["--data", "nowhere.npz", "--model", start, "--out", str(tmp_path / "o")])
    with pytest.raises(SystemExit) as e:
        main(["--data", path, "--model", start, "--out", str(tmp_path / "o"), "--val-fraction", "1.5"])
    assert e.value.code == 2 and "val_fraction" in capsys.readouterr().err
    one_episode = closed_loop_pairs(s=4, episodes=1)
    with pytest.raises(SystemExit, match="leaves no training episode"):
        main(["--data", str(one_episode.save(tmp_path / "one.npz")), "--model", start, "--out", str(tmp_path / "o"),
              "--val-fraction", "0.9"])
    assert not (tmp_path / "o").exists()


def test_the_command_prints_its_summary(start, pairs, tmp_path, capsys):
    _, path = pairs
    assert main(["--data", path, path, "--model", start, "--out", str(tmp_path / "run"), "--epochs", "2"]) == 0
    line = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert line["states"] == 120 and "epochs" not in line and line["kept_epoch"] in (0, 1, 2)
