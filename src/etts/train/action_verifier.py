"""Training the action verifier: graded Bradley-Terry on preference pairs, AdamW, optional LoRA.

    etts train action-verifier --data demos.npz --out runs/action_verifier --backbone tiny:64

`--data` is a preference file or a demo file (see `etts.data.pairs`). Each epoch writes a
checkpoint (`ckpt-<epoch>/`) and reports the training loss and held-out pair accuracy; the
final checkpoint is `--out` itself, loadable by `action_verifier: {type: reward_model, path: ...}`.
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import torch

from etts.config import knob
from etts.data.pairs import PreferenceData, load_preferences
from etts.train.command import parse_command, save_config
from etts.train.losses import graded_bt_loss
from etts.verifiers.reward_net import RewardNet


@dataclass
class TrainConfig:
    """Trainer knobs.

    Attributes:
        backbone: model folder, hub name or `tiny:<hidden>`.
        finetune: `head` (backbone frozen), `lora` (adapters + head) or `full`.
        alpha: weight of the graded term of the loss.
        val_fraction: share of samples (observations; whole episodes when the data has them) held
            out for pair accuracy.
        batch_samples: when > 0, a step takes every pair of this many observations, each
            candidate run once (K forward passes instead of 2 per pair); else `batch_pairs` pairs.
        max_seconds: stop after the step that passes this much training time (0: no limit).
        eval_train: also report the training-pair accuracy each epoch (one scoring pass).
    """

    backbone: str = "tiny:64"
    epochs: int = 3
    lr: float = 1e-3
    weight_decay: float = 0.0
    batch_pairs: int = 8
    batch_samples: int = 0
    alpha: float = 1.0
    finetune: Literal["head", "lora", "full"] = "lora"
    lora_rank: int = 8
    lora_alpha: float = 16.0
    lora_impl: Literal["auto", "peft", "inhouse"] = "auto"
    val_fraction: float = 0.2
    seed: int = 0
    device: str = "cpu"
    max_steps: int = 0
    max_seconds: float = 0.0
    eval_train: bool = True


@dataclass
class TrainResult:
    """Per-step losses and per-epoch accuracies (before training at index 0)."""

    losses: list[float] = field(default_factory=list)
    train_acc: list[float] = field(default_factory=list)
    val_acc: list[float] = field(default_factory=list)
    seconds: float = 0.0


def pair_rewards(net: RewardNet, data: PreferenceData, idx: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
    """Rewards (B, 2) of (winner, loser) with autograd, and errors (B, 2); each candidate runs once."""
    rows = data.pairs[idx]
    slot: dict[tuple[int, int], int] = {}
    encs = []
    for s in np.unique(rows[:, 0]):
        used = np.unique(rows[rows[:, 0] == s, 1:])
        encs += net.encode(data.images[s], str(data.instructions[s]), data.candidates[s][used])
        base = len(slot)
        slot.update({(int(s), int(c)): base + k for k, c in enumerate(used)})
    flat = net.rewards(encs, grad=True)
    r = flat[torch.tensor([[slot[int(s), int(w)], slot[int(s), int(lo)]] for s, w, lo in rows], device=flat.device)]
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


@torch.no_grad()
def best_of_n(net: RewardNet, data: PreferenceData, samples: np.ndarray, ns: tuple[int, ...] = (4, 8), seed: int = 0
              ) -> dict[str, float]:
    """Error of the verifier's pick among N policy samples vs a random pick and the oracle.

    For each sample, N of its policy candidates (`sources == 0`, all when unknown) are drawn at
    random and scored in one call; errors are the data's normalised RMSE to the expert.
    """
    rng = np.random.default_rng(seed)
    out: dict[str, list[float]] = {}
    for s in samples:
        pool = np.arange(data.candidates.shape[1]) if data.sources is None else np.flatnonzero(data.sources[s] == 0)
        for n in ns:
            if len(pool) < n:
                continue
            pick = rng.choice(pool, size=n, replace=False)
            e = data.errors[s][pick]
            scores = net.score(data.images[s], str(data.instructions[s]), data.candidates[s][pick])
            for key, value in (("verifier", e[int(np.argmax(scores))]), ("random", e.mean()), ("oracle", e.min())):
                out.setdefault(f"n{n}_{key}", []).append(float(value))
    return {k: float(np.mean(v)) for k, v in out.items()}


def _batches(data: PreferenceData, train_idx: np.ndarray, cfg: TrainConfig, rng: np.random.Generator) -> list[np.ndarray]:
    """One epoch of pair-index batches: by pairs, or by observations (`batch_samples`)."""
    if cfg.batch_samples <= 0:
        order = train_idx[rng.permutation(len(train_idx))]
        return [order[i : i + cfg.batch_pairs] for i in range(0, len(order), cfg.batch_pairs)]
    owner = data.pairs[train_idx, 0]
    samples = rng.permutation(np.unique(owner))
    groups = [samples[i : i + cfg.batch_samples] for i in range(0, len(samples), cfg.batch_samples)]
    return [train_idx[np.isin(owner, g)] for g in groups]


def _out_of_budget(cfg: TrainConfig, step: int, t0: float) -> bool:
    return bool(cfg.max_steps and step >= cfg.max_steps) or bool(
        cfg.max_seconds and time.perf_counter() - t0 >= cfg.max_seconds)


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
    """Trains (a fresh or given) reward net on `data`; writes checkpoints under `out` if given.

    With `out`, the state after every epoch (weights, optimiser, RNGs, metrics, elapsed time) is
    in `out/trainer_state.pt`, and a rerun continues from it: the same batches as an
    uninterrupted run, `max_seconds`/`max_steps` counted over both.
    """
    rng = np.random.default_rng(cfg.seed)
    torch.manual_seed(cfg.seed)
    net = net or RewardNet.create(cfg.backbone, data.low, data.high, device=cfg.device)
    train_idx, val_idx = data.split(cfg.val_fraction, rng)
    opt, lora = _optimizer(net, cfg)
    res = TrainResult()
    state_file = Path(out) / "trainer_state.pt" if out is not None else None
    done_epochs, step, elapsed = 0, 0, 0.0
    if state_file is not None and state_file.is_file():
        ts = torch.load(state_file, weights_only=False)
        net.load_state_dict(ts["net"])
        opt.load_state_dict(ts["optim"])
        rng.bit_generator.state = ts["rng"]
        torch.set_rng_state(ts["torch_rng"])
        res = TrainResult(**ts["result"])
        done_epochs, step, elapsed = ts["epoch"], ts["step"], ts["seconds"]
        if log:
            print(json.dumps({"resumed_at_epoch": done_epochs, "step": step}), flush=True)
    t0 = time.perf_counter() - elapsed
    if not done_epochs:
        res.train_acc.append(pair_accuracy(net, data, train_idx) if cfg.eval_train else float("nan"))
        res.val_acc.append(pair_accuracy(net, data, val_idx))
    for epoch in range(done_epochs + 1, cfg.epochs + 1):
        if _out_of_budget(cfg, step, t0):
            break
        net.train()
        first = len(res.losses)
        for batch in _batches(data, train_idx, cfg, rng):
            r, e = pair_rewards(net, data, batch)
            loss = graded_bt_loss(r[:, 0], r[:, 1], e[:, 0], e[:, 1], cfg.alpha)
            opt.zero_grad()
            loss.backward()
            opt.step()
            res.losses.append(float(loss.detach()))
            step += 1
            if _out_of_budget(cfg, step, t0):
                break
        net.eval()
        res.train_acc.append(pair_accuracy(net, data, train_idx) if cfg.eval_train else float("nan"))
        res.val_acc.append(pair_accuracy(net, data, val_idx))
        if log:
            print(json.dumps({"epoch": epoch, "loss": float(np.mean(res.losses[first:])), "train_acc": res.train_acc[-1],
                              "val_acc": res.val_acc[-1]}), flush=True)
        if out is not None:
            _save(net, lora, Path(out) / f"ckpt-{epoch}")
            assert state_file is not None
            torch.save({"net": net.state_dict(), "optim": opt.state_dict(), "rng": rng.bit_generator.state,
                        "torch_rng": torch.get_rng_state(), "result": asdict(res), "epoch": epoch, "step": step,
                        "seconds": time.perf_counter() - t0}, state_file)
        if _out_of_budget(cfg, step, t0):
            break
    if lora is not None:
        net.backbone = lora.merge()  # type: ignore[attr-defined]
        net.backend.model = net.backbone
    if out is not None:
        net.save(out)
        (Path(out) / "train_metrics.json").write_text(json.dumps({"config": asdict(cfg), **asdict(res)}, indent=2))
    res.seconds = time.perf_counter() - t0
    return net, res


@dataclass
class ActionVerifierCommand(TrainConfig):
    """`etts train action-verifier`: the trainer knobs plus its data and folders (flags,
    `--config FILE.yaml` or `--set`; saved as `<out>/train_config.yaml`)."""

    data: list[str] = field(default_factory=list, metadata={
        "doc": "preference or demo .npz file(s) (see etts.data.pairs); several are joined"})
    init: str = knob("", doc="start from this action-verifier folder (e.g. etts:weights/action_verifier; "
                     "backbone is then ignored)")
    out: str = knob("", doc="checkpoint folder")
    low: list[float] | None = field(default=None, metadata={"doc": "action lower bounds (demo files; default: data min)"})
    high: list[float] | None = field(default=None, metadata={"doc": "action upper bounds (demo files; default: data max)"})
    candidates: int = knob(8, ge=1, doc="candidates per demo step when synthesising")
    best_of: list[int] = field(default_factory=lambda: [4, 8], metadata={
        "doc": "report the held-out error of the verifier's pick among N policy samples (none: skip)"})


def main(argv: list[str]) -> int:
    """`etts train action-verifier`."""
    args = cfg = parse_command("etts train action-verifier", "train the reward-model action verifier",
                               ActionVerifierCommand, argv, required=("data", "out"))
    low, high = (None if b is None else np.asarray(b, np.float64) for b in (args.low, args.high))
    data = PreferenceData.concat([load_preferences(d, np.random.default_rng(cfg.seed), low, high, args.candidates)
                                  for d in args.data])
    net = None
    if args.init:
        from etts.weights import resolve

        net = RewardNet.load(resolve(args.init), device=cfg.device)
        if not (np.allclose(net.bins.low, data.low) and np.allclose(net.bins.high, data.high)):
            print(f"etts train action-verifier: error: --init {args.init} bins actions over {list(net.bins.low)}.."
                  f"{list(net.bins.high)}, the data over {data.low.tolist()}..{data.high.tolist()}; pass --low/--high "
                  "to match", file=sys.stderr)
            raise SystemExit(2)
    save_config(cfg, cfg.out)
    print(json.dumps({"samples": len(data.images), "pairs": len(data.pairs),
                      "backbone": args.init or cfg.backbone}), flush=True)
    net, res = train_reward_model(data, cfg, args.out, net=net, log=True)
    summary: dict[str, object] = {"out": str(args.out), "final_loss": float(np.mean(res.losses[-5:])) if res.losses else None,
               "val_acc": res.val_acc, "train_acc": res.train_acc, "seconds": round(res.seconds, 2)}
    if args.best_of:
        val = data.held_out_samples(cfg.val_fraction, np.random.default_rng(cfg.seed))  # the split's draw
        summary["best_of_n"] = best_of_n(net, data, val, tuple(args.best_of), seed=cfg.seed)
    print(json.dumps(summary))
    return 0
