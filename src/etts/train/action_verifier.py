"""Training the action verifier: graded Bradley-Terry on preference pairs, AdamW, optional LoRA.

    etts train action-verifier --data demos.npz --out runs/action_verifier --backbone tiny:64

`--data` is a preference file or a demo file (see `etts.train.pairs`). Each epoch writes a
checkpoint (`ckpt-<epoch>/`) and reports the training loss and held-out pair accuracy; the
final checkpoint is `--out` itself, loadable by `action_verifier: {type: reward_model, path: ...}`.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import torch

from etts.train.losses import graded_bt_loss
from etts.train.pairs import PreferenceData, load_preferences
from etts.verifiers.reward_net import RewardNet


@dataclass
class TrainConfig:
    """Trainer knobs.

    Attributes:
        backbone: model folder, hub name or `tiny:<hidden>`.
        finetune: `head` (backbone frozen), `lora` (adapters + head) or `full`.
        alpha: weight of the graded term of the loss.
        val_fraction: share of samples (observations) held out for pair accuracy.
    """

    backbone: str = "tiny:64"
    epochs: int = 3
    lr: float = 1e-3
    weight_decay: float = 0.0
    batch_pairs: int = 8
    alpha: float = 1.0
    finetune: Literal["head", "lora", "full"] = "lora"
    lora_rank: int = 8
    lora_alpha: float = 16.0
    lora_impl: Literal["auto", "peft", "inhouse"] = "auto"
    val_fraction: float = 0.2
    seed: int = 0
    device: str = "cpu"
    max_steps: int = 0


@dataclass
class TrainResult:
    """Per-step losses and per-epoch accuracies (before training at index 0)."""

    losses: list[float] = field(default_factory=list)
    train_acc: list[float] = field(default_factory=list)
    val_acc: list[float] = field(default_factory=list)
    seconds: float = 0.0


def pair_rewards(net: RewardNet, data: PreferenceData, idx: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
    """Rewards (B, 2) of (winner, loser) with autograd, and errors (B, 2)."""
    encs = []
    for s, w, lo in data.pairs[idx]:
        actions = data.candidates[s][[w, lo]]
        encs += net.encode(data.images[s], str(data.instructions[s]), actions)
    r = net.rewards(encs, grad=True).view(-1, 2)
    e = torch.tensor(np.stack([data.errors[s][[w, lo]] for s, w, lo in data.pairs[idx]]), dtype=r.dtype, device=r.device)
    return r, e


@torch.no_grad()
def pair_accuracy(net: RewardNet, data: PreferenceData, idx: np.ndarray) -> float:
    """Share of pairs with r_w > r_l (ties count half); each observation scored in one call."""
    if len(idx) == 0:
        return float("nan")
    scores = {}
    for s in np.unique(data.pairs[idx, 0]):
        scores[int(s)] = net.score(data.images[s], str(data.instructions[s]), data.candidates[s])
    hits = [np.sign(scores[int(s)][w] - scores[int(s)][lo]) for s, w, lo in data.pairs[idx]]
    return float(np.mean([(h + 1) / 2 for h in hits]))


def _optimizer(net: RewardNet, cfg: TrainConfig) -> tuple[torch.optim.Optimizer, object | None]:
    lora = None
    if cfg.finetune == "lora":
        from etts.train.lora import apply_lora

        lora = apply_lora(net.backbone, cfg.lora_rank, cfg.lora_alpha, impl=cfg.lora_impl)
        params = [*lora.parameters(), *net.head.parameters()]
    elif cfg.finetune == "head":
        net.backbone.requires_grad_(False)
        params = list(net.head.parameters())
    else:
        params = [p for p in net.parameters() if p.requires_grad]
    return torch.optim.AdamW(params, lr=cfg.lr, weight_decay=cfg.weight_decay), lora


def _save(net: RewardNet, lora: object | None, path: Path) -> None:
    if lora is None:
        net.save(path)
        return
    # Checkpoints are plain folders: save a merged copy and keep training the adapters.
    import copy

    from etts.train.lora import fold_adapters

    clone = copy.deepcopy(net)
    fold_adapters(clone.backbone)
    clone.save(path)


def train_reward_model(
    data: PreferenceData, cfg: TrainConfig, out: str | Path | None = None, net: RewardNet | None = None, log: bool = False
) -> tuple[RewardNet, TrainResult]:
    """Trains (a fresh or given) reward net on `data`; writes checkpoints under `out` if given."""
    rng = np.random.default_rng(cfg.seed)
    torch.manual_seed(cfg.seed)
    net = net or RewardNet.create(cfg.backbone, data.low, data.high, device=cfg.device)
    train_idx, val_idx = data.split(cfg.val_fraction, rng)
    opt, lora = _optimizer(net, cfg)
    res = TrainResult()
    t0 = time.perf_counter()
    res.train_acc.append(pair_accuracy(net, data, train_idx))
    res.val_acc.append(pair_accuracy(net, data, val_idx))
    step = 0
    for epoch in range(1, cfg.epochs + 1):
        net.train()
        order = train_idx[rng.permutation(len(train_idx))]
        for lo in range(0, len(order), cfg.batch_pairs):
            batch = order[lo : lo + cfg.batch_pairs]
            r, e = pair_rewards(net, data, batch)
            loss = graded_bt_loss(r[:, 0], r[:, 1], e[:, 0], e[:, 1], cfg.alpha)
            opt.zero_grad()
            loss.backward()
            opt.step()
            res.losses.append(float(loss.detach()))
            step += 1
            if cfg.max_steps and step >= cfg.max_steps:
                break
        net.eval()
        res.train_acc.append(pair_accuracy(net, data, train_idx))
        res.val_acc.append(pair_accuracy(net, data, val_idx))
        if log:
            recent = res.losses[-max(1, len(train_idx) // cfg.batch_pairs) :]
            print(json.dumps({"epoch": epoch, "loss": float(np.mean(recent)), "train_acc": res.train_acc[-1],
                              "val_acc": res.val_acc[-1]}), flush=True)
        if out is not None:
            _save(net, lora, Path(out) / f"ckpt-{epoch}")
        if cfg.max_steps and step >= cfg.max_steps:
            break
    if lora is not None:
        net.backbone = lora.merge()  # type: ignore[attr-defined]
        net.backend.model = net.backbone
    if out is not None:
        net.save(out)
        (Path(out) / "train_metrics.json").write_text(json.dumps({"config": asdict(cfg), **asdict(res)}, indent=2))
    res.seconds = time.perf_counter() - t0
    return net, res


def main(argv: list[str]) -> int:
    """`etts train action-verifier`."""
    ap = argparse.ArgumentParser(prog="etts train action-verifier", description="train the reward-model action verifier")
    ap.add_argument("--data", required=True, help="preference or demo .npz (see etts.train.pairs)")
    ap.add_argument("--out", required=True, help="checkpoint folder")
    ap.add_argument("--low", type=float, nargs="+", help="action lower bounds (demo files; default: data min)")
    ap.add_argument("--high", type=float, nargs="+", help="action upper bounds (demo files; default: data max)")
    ap.add_argument("--candidates", type=int, default=8, help="candidates per demo step when synthesising")
    defaults = TrainConfig()
    choices = {"finetune": ["head", "lora", "full"], "lora_impl": ["auto", "peft", "inhouse"]}
    for name, value in asdict(defaults).items():
        flag = "--" + name.replace("_", "-")
        ap.add_argument(flag, type=type(value), default=value, choices=choices.get(name))
    args = ap.parse_args(argv)
    cfg = TrainConfig(**{k: getattr(args, k) for k in asdict(defaults)})
    data = load_preferences(args.data, np.random.default_rng(cfg.seed), args.low, args.high, args.candidates)
    print(json.dumps({"samples": len(data.images), "pairs": len(data.pairs), "backbone": cfg.backbone}), flush=True)
    _, res = train_reward_model(data, cfg, args.out, log=True)
    print(json.dumps({"out": str(args.out), "final_loss": float(np.mean(res.losses[-5:])) if res.losses else None,
                      "val_acc": res.val_acc, "train_acc": res.train_acc, "seconds": round(res.seconds, 2)}))
    return 0
