import json

import numpy as np
import pytest
import torch

from etts.config import parse_component
from etts.data.pairs import synthesize_preferences
from etts.train.action_verifier import TrainConfig, main, pair_accuracy, train_reward_model
from etts.train.lora import LoRALinear, apply_lora, fold_adapters
from etts.verifiers.base import ActionVerifierConfig
from etts.verifiers.reward_net import RewardNet
from tests.train.util import random_demo_file

LOW, HIGH = -np.ones(3), np.ones(3)


def _pool(samples=6, seed=0):
    rng = np.random.default_rng(seed)
    imgs = rng.integers(0, 256, (samples, 56, 56, 3), dtype=np.uint8)
    instr = np.array(["pick up the bowl", "open the drawer"] * (samples // 2))
    experts = np.tile([0.5, -0.5, 0.2], (samples, 1))
    return synthesize_preferences(imgs, instr, experts, rng, LOW, HIGH, n_candidates=5, max_pairs=6)


def test_loss_falls_and_pair_accuracy_rises_on_a_fixed_pool():
    data = _pool()
    cfg = TrainConfig(backbone="tiny:32", epochs=3, lr=5e-3, finetune="lora", lora_impl="inhouse",
                      batch_pairs=8, val_fraction=0.0, seed=0)
    net, res = train_reward_model(data, cfg)
    steps = len(res.losses) // cfg.epochs
    first, last = np.mean(res.losses[:steps]), np.mean(res.losses[-steps:])
    assert last < first - 0.03, (first, last)
    assert res.train_acc[-1] > res.train_acc[0] + 0.1, res.train_acc
    assert not any(isinstance(m, LoRALinear) for m in net.backbone.modules())  # merged at the end


def test_lora_adapters_start_as_identity_and_fold_exactly():
    import copy

    from tests.backends.helpers import tiny

    model, proc = tiny()
    model = copy.deepcopy(model)
    net = RewardNet(model, proc, __import__("etts.verifiers.reward_model", fromlist=["ActionBins"]).ActionBins(
        tuple(LOW), tuple(HIGH)))
    img = np.zeros((56, 56, 3), np.uint8)
    acts = np.random.default_rng(0).uniform(-1, 1, (3, 3))
    before = net.score(img, "open the drawer", acts)
    handle = apply_lora(net.backbone, rank=4, impl="inhouse")
    np.testing.assert_allclose(net.score(img, "open the drawer", acts), before, atol=1e-6)  # B = 0
    with torch.no_grad():
        for p in handle.parameters():
            p.add_(0.05)
    adapted = net.score(img, "open the drawer", acts)
    assert not np.allclose(adapted, before)
    fold_adapters(net.backbone)
    np.testing.assert_allclose(net.score(img, "open the drawer", acts), adapted, atol=1e-5)
    assert all(p.requires_grad is False for p in net.backbone.parameters())


def test_peft_lora_path_trains_and_checkpoints(tmp_path):
    pytest.importorskip("peft")  # the in-house path above covers installs without peft
    data = _pool(samples=4, seed=1)
    cfg = TrainConfig(backbone="tiny:32", epochs=1, lr=5e-3, finetune="lora", lora_impl="peft", batch_pairs=8, val_fraction=0.5)
    net, res = train_reward_model(data, cfg, out=tmp_path / "rm")
    assert len(res.losses) > 0 and len(res.val_acc) == 2
    assert (tmp_path / "rm" / "ckpt-1" / "reward_model.json").is_file()
    loaded = RewardNet.load(tmp_path / "rm")
    s = int(data.pairs[0, 0])
    np.testing.assert_allclose(
        loaded.score(data.images[s], str(data.instructions[s]), data.candidates[s]),
        net.score(data.images[s], str(data.instructions[s]), data.candidates[s]), atol=1e-5)
    ckpt = RewardNet.load(tmp_path / "rm" / "ckpt-1")  # per-epoch checkpoints are plain folders too
    assert np.isfinite(pair_accuracy(ckpt, data, np.arange(len(data.pairs))))


def test_cli_trains_from_a_demo_file(tmp_path, capsys):
    demo = random_demo_file(tmp_path)
    out = tmp_path / "av"
    assert main(["--data", str(demo), "--out", str(out), "--backbone", "tiny:32", "--epochs", "1",
                 "--finetune", "head", "--candidates", "4", "--low", "-1", "-1", "-1", "--high", "1", "1", "1"]) == 0
    last = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert last["out"] == str(out) and len(last["train_acc"]) == 2
    assert json.loads((out / "train_metrics.json").read_text())["config"]["finetune"] == "head"
    v = parse_component(ActionVerifierConfig, {"type": "reward_model", "path": str(out)}, "av").build()
    assert v.net.bins.low == (-1.0, -1.0, -1.0)


@pytest.mark.parametrize("finetune", ["full", "lora"])
def test_a_killed_run_resumes_where_it_stopped_with_the_same_batches(tmp_path, finetune):
    data = _pool()
    cfg = TrainConfig(backbone="tiny:32", epochs=2, lr=5e-3, finetune=finetune, lora_impl="inhouse",
                      batch_pairs=8, val_fraction=0.3, seed=0)
    whole, res_whole = train_reward_model(data, cfg, tmp_path / "whole")
    first = TrainConfig(**{**cfg.__dict__, "epochs": 1})
    train_reward_model(data, first, tmp_path / "split")  # "killed" after epoch 1
    resumed, res = train_reward_model(data, cfg, tmp_path / "split", log=True)
    assert res.losses == pytest.approx(res_whole.losses) and res.val_acc == pytest.approx(res_whole.val_acc)
    assert len(res.val_acc) == 3  # before training, after epochs 1 and 2: nothing redone
    for (k, a), (_, b) in zip(whole.state_dict().items(), resumed.state_dict().items(), strict=True):
        assert torch.allclose(a, b, atol=1e-6), k


def test_cli_joins_data_files_and_fine_tunes_from_init(tmp_path, capsys):
    rng = np.random.default_rng(0)
    files = []
    for k in range(2):
        demo = tmp_path / f"demo{k}.npz"
        np.savez(demo, images=rng.integers(0, 256, (3, 56, 56, 3), dtype=np.uint8),
                 instructions=np.array(["pick up the bowl"] * 3), actions=rng.uniform(-1, 1, (3, 3)))
        files.append(str(demo))
    bounds = ["--low", "-1", "-1", "-1", "--high", "1", "1", "1"]
    first = tmp_path / "first"
    assert main(["--data", files[0], "--out", str(first), "--backbone", "tiny:32", "--epochs", "1", "--finetune", "head",
                 "--candidates", "4", *bounds]) == 0
    capsys.readouterr()
    out = tmp_path / "second"
    assert main(["--data", *files, "--init", str(first), "--out", str(out), "--epochs", "0", "--finetune", "head",
                 "--candidates", "4", "--best-of", *bounds]) == 0
    lines = [json.loads(line) for line in capsys.readouterr().out.strip().splitlines()]
    assert lines[0]["samples"] == 6 and lines[0]["backbone"] == str(first)
    from etts.verifiers.reward_net import RewardNet

    before, after = RewardNet.load(first).state_dict(), RewardNet.load(out).state_dict()
    assert before.keys() == after.keys()
    assert all(torch.equal(before[k], after[k]) for k in before)  # 0 epochs: the init, saved as it was


def test_init_with_other_action_bounds_is_refused_and_writes_nothing(tmp_path, capsys):
    demo = random_demo_file(tmp_path, 3)
    first = tmp_path / "first"
    assert main(["--data", str(demo), "--out", str(first), "--backbone", "tiny:32", "--epochs", "1", "--finetune", "head",
                 "--candidates", "4", "--low", "-1", "-1", "-1", "--high", "1", "1", "1"]) == 0
    capsys.readouterr()
    out = tmp_path / "second"
    with pytest.raises(SystemExit) as e:
        main(["--data", str(demo), "--init", str(first), "--out", str(out), "--epochs", "1", "--finetune", "head",
              "--candidates", "4", "--low", "-2", "-2", "-2", "--high", "2", "2", "2"])
    assert e.value.code == 2 and "pass --low/--high to match" in capsys.readouterr().err
    assert not out.exists()
