"""`etts train chunk-head`: targets, a training run on a tiny frozen policy, and the export."""


import numpy as np
import pytest
import torch

from etts.models.checkpoint import load_model, random_model, save_model
from etts.models.chunk_head import has_chunk_head, load_chunk_head
from etts.models.vocab import Vocab
from etts.train import chunk_head as train_chunk
from tests.models import synthetic

pytestmark = pytest.mark.usefixtures("torch_one_thread")


def test_targets_are_the_next_actions_of_the_same_episode_held_at_its_end():
    s = synthetic.steps(n=8, episodes=2)  # episodes of steps 0-3 and 4-7
    y = train_chunk.chunk_targets(s, 3)
    assert y.shape == (8, 2, 7)
    np.testing.assert_array_equal(y[0], s.actions[[1, 2]])
    np.testing.assert_array_equal(y[2], s.actions[[3, 3]])  # episode 0 ends at step 3
    np.testing.assert_array_equal(y[3], s.actions[[3, 3]])
    np.testing.assert_array_equal(y[4], s.actions[[5, 6]])


def _args(tmp_path, policy, **kw):
    base = dict(policy=str(policy), demos=["unused"], out=str(tmp_path / "run"), horizon=4, hidden=32, epochs=60,
                batch=32, lr=3e-3, weight_decay=0.0, views=1, shift=1, held_out=0.25, eval_every=30, threads=1,
                seed=0, export="")
    base.update(kw)
    return train_chunk.ChunkHeadConfig(**base)


def test_training_leaves_the_policy_frozen_and_predicts_the_chunk_better_than_holding(tmp_path, monkeypatch):
    s = synthetic.steps(n=96, episodes=4)  # the next actions follow from the current move label
    policy = save_model(random_model(Vocab.from_labels(s.labels), seed=1, **synthetic.SMALL), tmp_path / "policy")
    before = {k: v.clone() for k, v in load_model(policy).state_dict().items()}
    monkeypatch.setattr(train_chunk, "load_steps", lambda *a, **k: s)
    summary = train_chunk.train(_args(tmp_path, policy))
    final = summary["final"]
    assert len(final["mse_rows"]) == 3 and final["mse"] < 0.5 * final["mse_hold"], final
    out = tmp_path / "run" / "model"
    assert has_chunk_head(out) and not has_chunk_head(policy)
    for k, v in load_model(out).state_dict().items():
        assert torch.equal(v, before[k]), k  # the policy weights are copied, not trained
    assert load_chunk_head(out).config.horizon == 4


def test_export_writes_the_trained_head_only_into_a_folder_with_the_same_weights(tmp_path, monkeypatch):
    s = synthetic.steps(n=32, episodes=2)
    vocab = Vocab.from_labels(s.labels)
    policy = save_model(random_model(vocab, seed=1, **synthetic.SMALL), tmp_path / "policy")
    other = save_model(random_model(vocab, seed=2, **synthetic.SMALL), tmp_path / "other")
    monkeypatch.setattr(train_chunk, "load_steps", lambda *a, **k: s)
    with pytest.raises(ValueError, match="differs"):
        train_chunk.train(_args(tmp_path, policy, epochs=1, export=str(other)))
    train_chunk.train(_args(tmp_path, policy, epochs=1, export=str(policy)))
    assert has_chunk_head(policy) and load_chunk_head(policy).config.horizon == 4
    exported, trained = load_chunk_head(policy).state_dict(), load_chunk_head(tmp_path / "run" / "model").state_dict()
    assert all(torch.equal(exported[k], trained[k]) for k in trained)  # bit for bit: what serve was measured with


def test_cli_rejects_a_horizon_below_two():
    with pytest.raises(SystemExit):
        train_chunk.main(["--demos", "x", "--out", "y", "--horizon", "1"])
