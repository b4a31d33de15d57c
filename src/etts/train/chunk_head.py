"""`etts train chunk-head`: the embedded policy's action-chunk head, trained with the policy frozen.

For every demo step t the target is the expert's actions t+1..t+H-1 (past an episode's end: its
last action, so a chunk that outlives the demo holds still). The head sees the policy's action-head
input (`ReasoningVLA.action_inputs`) at step t with the step's label reasoning, as the action head
was trained. The policy is frozen, so its input vectors are computed once (the clean images plus
`--views` randomly shifted copies) and the head trains on them. Loss: the 256-bin cross-entropy
with Gaussian soft targets of `etts train policy`'s action head. The head is written next to the
policy's weights in `--out/model` (a copy of the policy folder), and with `--export DIR` the same
head (float32, 0.8 MB: what `etts serve` was measured with) into DIR, which must hold the same
policy weights (e.g. src/etts/weights/policy).
"""

from __future__ import annotations

import json
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from etts.config import knob
from etts.data.steps import Steps, load_steps, split_episodes
from etts.models.checkpoint import load_model
from etts.models.chunk_head import ChunkHead, for_policy, save_chunk_head, weights_digest
from etts.models.reasoning_vla import ReasoningVLA
from etts.models.vocab import REASONING_FIELDS, encode_labels
from etts.train.command import parse_command, save_config
from etts.train.policy import random_shift, soft_ce
from etts.weights import resolve


def chunk_targets(steps: Steps, horizon: int) -> np.ndarray:
    """(T, H-1, D): the expert's actions t+1..t+H-1 of each step's episode (its last action past the end)."""
    n = len(steps)
    idx = np.arange(n)
    last = np.empty(n, dtype=np.int64)
    for e in np.unique(steps.episode):
        rows = np.flatnonzero(steps.episode == e)
        last[rows] = rows[-1]
    ahead = np.minimum(idx[:, None] + np.arange(1, horizon)[None], last[:, None])
    return steps.actions[ahead]


@torch.no_grad()
def head_inputs(model: ReasoningVLA, steps: Steps, shift: int, rng: np.random.Generator, batch: int = 256) -> torch.Tensor:
    """(T, input_dim) action-head inputs with the label reasoning (`shift` > 0: shifted images)."""
    c = model.config
    lab = encode_labels(steps.labels, model.vocab, c.n_points, c.coord_size, c.coord_bins)
    out = []
    for lo in range(0, len(steps), batch):
        sl = slice(lo, lo + batch)
        av, wr = torch.from_numpy(steps.agentview[sl]), torch.from_numpy(steps.wrist[sl])
        if shift:
            av, wr = random_shift(av, shift, rng), random_shift(wr, shift, rng)
        h = model.encode(av, wr, torch.from_numpy(steps.state[sl]), steps.instructions[sl], [""] * len(av))
        r = {k: torch.from_numpy(lab[k][sl]) for k in (*REASONING_FIELDS, "points")}
        out.append(model.action_inputs(h, r))
    return torch.cat(out)


@torch.no_grad()
def evaluate(model: ReasoningVLA, head: ChunkHead, z: torch.Tensor, first: torch.Tensor, target: torch.Tensor) -> dict[str, Any]:
    """Held-out per-row MSE of the head's expected actions, and of holding the step's own expert action."""
    head.eval()
    pred = model.expected_action(head(z))
    mse = ((pred - target) ** 2).mean((0, 2))
    hold = ((first[:, None] - target) ** 2).mean((0, 2))
    head.train()
    return {"mse_rows": [round(float(v), 5) for v in mse], "mse_hold_rows": [round(float(v), 5) for v in hold],
            "mse": round(float(mse.mean()), 5), "mse_hold": round(float(hold.mean()), 5)}


def train(args: ChunkHeadConfig) -> dict[str, Any]:
    """Trains the head and returns the summary written to `<out>/summary.json`."""
    torch.set_num_threads(args.threads)
    rng = np.random.default_rng(args.seed)
    folder = resolve(args.policy)
    model = load_model(folder)
    for p in model.parameters():
        p.requires_grad_(False)
    steps = load_steps(args.demos, image_size=model.config.image_size)
    tr, te = split_episodes(steps, args.held_out, np.random.default_rng(args.seed))
    t0 = time.perf_counter()
    z_tr = torch.cat([head_inputs(model, tr, 0, rng), *(head_inputs(model, tr, args.shift, rng) for _ in range(args.views))])
    y_tr = torch.from_numpy(np.concatenate([chunk_targets(tr, args.horizon)] * (1 + args.views)))
    z_te, y_te = head_inputs(model, te, 0, rng), torch.from_numpy(chunk_targets(te, args.horizon))
    features_s = time.perf_counter() - t0
    head = for_policy(model, args.horizon, args.hidden, args.seed).train()
    head.config.policy_digest = weights_digest(folder)
    opt = torch.optim.AdamW(head.parameters(), lr=args.lr, weight_decay=args.weight_decay)
    bins = model.actions_to_bins(y_tr)
    history = []
    t1 = time.perf_counter()
    for epoch in range(1, args.epochs + 1):
        for g in opt.param_groups:  # cosine decay to 5%
            g["lr"] = args.lr * (0.05 + 0.95 * 0.5 * (1 + np.cos(np.pi * (epoch - 1) / args.epochs)))
        perm = torch.from_numpy(rng.permutation(len(z_tr)))
        total = 0.0
        for lo in range(0, len(perm) - args.batch + 1, args.batch):
            i = perm[lo : lo + args.batch]
            loss = soft_ce(head(z_tr[i]), bins[i], 2.0)
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += float(loss.detach()) * len(i) / len(perm)
        row: dict[str, Any] = {"epoch": epoch, "loss": round(total, 4)}
        if len(te) and (epoch % args.eval_every == 0 or epoch == args.epochs):
            row.update(evaluate(model, head, z_te, torch.from_numpy(te.actions), y_te))
        history.append(row)
        print(json.dumps(row), flush=True)
    out = Path(args.out)
    target = out / "model"
    if target.exists():
        shutil.rmtree(target)
    shutil.copytree(folder, target, ignore=shutil.ignore_patterns("chunk_head.*"))
    save_chunk_head(head, target)
    summary = {
        "policy": str(args.policy), "policy_digest": head.config.policy_digest, "horizon": args.horizon,
        "train_steps": len(tr), "test_steps": len(te), "views": args.views, "epochs": args.epochs,
        "features_s": round(features_s, 1), "train_s": round(time.perf_counter() - t1, 1),
        "params": sum(p.numel() for p in head.parameters()),
        "final": evaluate(model, head, z_te, torch.from_numpy(te.actions), y_te) if len(te) else {},
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    if args.export:
        export = Path(args.export)
        if weights_digest(export) != head.config.policy_digest:
            raise ValueError(f"--export {export}: its model.safetensors differs from --policy {args.policy}'s")
        save_chunk_head(head, export)
    return summary


@dataclass
class ChunkHeadConfig:
    """`etts train chunk-head` (flags, `--config FILE.yaml` or `--set`; saved as
    `train_config.yaml` in `--out`)."""

    policy: str = knob("etts:weights/policy", doc="policy folder (frozen); etts:<path> allowed")
    demos: list[str] = field(default_factory=list, metadata={"doc": "HDF5 demo files or directories (etts data demos)"})
    out: str = knob("", doc="run folder: model/ (the policy with its head), summary.json")
    horizon: int = knob(5, ge=2, doc="chunk length H including the policy's first action")
    hidden: int = knob(96, ge=1, doc="hidden width of the head")
    epochs: int = knob(40, ge=1, doc="training epochs")
    batch: int = knob(256, ge=1, doc="batch size")
    lr: float = knob(2e-3, gt=0, doc="peak learning rate (cosine decay to 5 %)")
    weight_decay: float = knob(1e-4, ge=0, doc="AdamW weight decay")
    views: int = knob(1, ge=0, doc="randomly shifted copies of the images besides the clean one")
    shift: int = knob(3, ge=0, doc="image shift of those copies (px)")
    held_out: float = knob(0.1, ge=0, lt=1, doc="fraction of episodes per task held out")
    eval_every: int = knob(5, ge=1, doc="held-out evaluation every N epochs")
    threads: int = knob(1, ge=1, doc="torch threads")
    seed: int = 0
    export: str = knob("", doc="also write the head into this policy folder (it must hold the same "
                                "weights; e.g. src/etts/weights/policy)")


def main(argv: list[str]) -> int:
    """`etts train chunk-head --policy DIR --demos DIR --out DIR`: the embedded policy's chunk head."""
    args = parse_command("etts train chunk-head", main.__doc__ or "", ChunkHeadConfig, argv, required=("demos", "out"))
    summary = train(args)
    save_config(args, args.out)
    print(json.dumps(summary))
    return 0
