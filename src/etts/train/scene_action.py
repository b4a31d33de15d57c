"""`etts train scene-action`: a reasoning VLA's action head taught what the expert does at the
states a policy reaches in closed loop (a model of the expert for the `scene_action` verifier).

    etts train scene-action --data PAIRS.npz [PAIRS.npz ...] --model etts:weights/libero_goal/consistency \\
        --out DIR [--export src/etts/weights/...]

A model trained on demonstrations knows what the demonstrator did at the states the
demonstrations visit; a policy that drifts reaches others, where that model's action is a guess
(its `scene_action` ranks the policy's samples there little better than chance). The pairs files of
`etts data action-pairs --suite ...` hold exactly those states, each with what the privileged
expert would do there (`experts`, the label), the whole observation and graded candidates.

This command keeps the model's encoder and reasoning heads as they are, reads each state's
features and the model's own most likely trace once, and trains the action path (observation
bottleneck, point features, action MLP) with the cross-entropy of the expert's action bins
given that trace: what DAgger does to a policy, done to the verifier. Whole episodes
(`--val-fraction`) are held out; after every epoch the held-out pair accuracy of the
`scene_action` score (minus the distance to the expected action, under the model's own trace) is
measured, and the epoch where it is highest is kept. Score it with
`action_verifier: {type: scene_action, model: DIR/model, mode: distance, trace: own}`.

Written: `DIR/model` (the reasoning-VLA folder), `DIR/summary.json` (per epoch: loss, held-out
pair accuracy over all graded pairs and over pairs of two policy samples, MSE of the expected
action to the expert's; the kept epoch), `DIR/train_config.yaml`; `--export` adds a float16 copy.
A minute or two on a CPU for a few thousand states.
"""

from __future__ import annotations

import copy
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from etts.config import knob
from etts.data.pairs import PreferenceData
from etts.train.command import parse_command, save_config

TRAINED = ("obs_proj", "point_feat", "action")
"""The modules this command trains: the action head's path from the features and the trace."""


@dataclass
class SceneActionTrainConfig:
    """`etts train scene-action` (flags, `--config FILE.yaml` or `--set`; saved as `train_config.yaml`)."""

    data: list[str] = field(default_factory=list, metadata={
        "doc": "pairs files with the whole observation (`etts data action-pairs --suite ...`), joined"})
    model: str = knob("", doc="the reasoning-VLA folder to start from (`etts train policy`'s <out>/model, or etts: weights)")
    out: str = knob("", doc="run folder: model/, summary.json, train_config.yaml")
    epochs: int = knob(30, ge=1)
    batch: int = knob(64, ge=1)
    lr: float = knob(1e-3, gt=0)
    weight_decay: float = knob(1e-4, ge=0)
    val_fraction: float = knob(0.2, gt=0, lt=1, doc="share of episodes held out to choose the epoch")
    seed: int = 0
    threads: int = knob(2, ge=1)
    export: str = knob("", doc="also write the kept model here in float16 (e.g. src/etts/weights/libero_goal/action_expert)")


def load_pairs(paths: list[str]) -> PreferenceData:
    """The joined pairs files; a file without the whole observation is refused with the fix."""
    if not paths:
        raise ValueError("--data: name at least one pairs file (`etts data action-pairs --suite ... --out PAIRS.npz`)")
    missing = [p for p in paths if not Path(p).is_file()]
    if missing:
        raise FileNotFoundError(f"--data: no such file: {', '.join(missing)}")
    parts = [PreferenceData.load(p) for p in paths]
    bare = [p for p, d in zip(paths, parts, strict=True) if d.wrist is None or d.states is None]
    if bare:
        raise ValueError(f"--data: {', '.join(bare)} keep the agentview image only (no `wrist`, `states`); rebuild "
                         "them with `etts data action-pairs`, which keeps the whole observation")
    return PreferenceData.concat(parts)


def state_inputs(model: Any, data: PreferenceData, batch: int = 64) -> tuple[Any, dict[str, Any]]:
    """Every state's features (S, feature_dim) and the model's own most likely trace (label
    indices, one row per state), computed once: the encoder and reasoning heads stay fixed. The
    features are `batch_features`, the preprocessing the `scene_action` verifier scores with."""
    import torch

    from etts.models.consistency import batch_features

    hs, rs = [], []
    with torch.no_grad():
        for b in range(0, len(data.images), batch):
            sl = slice(b, b + batch)
            h = batch_features(model, data.images[sl], data.wrist[sl], data.states[sl], data.instructions[sl])  # type: ignore[index]
            hs.append(h)
            rs.append(model.sample_reasoning(h, 0.0, torch.Generator().manual_seed(0)))
    return torch.cat(hs), {k: torch.cat([r[k] for r in rs]) for k in rs[0]}


def expected_actions(model: Any, h: Any, r: dict[str, Any]) -> np.ndarray:
    """The action head's expected action (S, D) at each state under the trace of its row in `r`."""
    import torch

    with torch.no_grad():
        return model.expected_action(model.action_logits(h, r)).double().numpy()


def distance_scores(mu: np.ndarray, candidates: np.ndarray) -> np.ndarray:
    """`scene_action`'s distance score of every candidate (S, K): minus the mean squared distance
    to its state's expected action `mu` (S, D)."""
    return -(((np.asarray(candidates)[:, :, : mu.shape[1]] - mu[:, None]) ** 2).mean(-1))


def evaluate(model: Any, data: PreferenceData, h: Any, r: dict[str, Any]) -> dict[str, float]:
    """Pair accuracy (all graded pairs, two policy samples) and the expected action's MSE to the expert's."""
    mu = expected_actions(model, h, r)
    acc, acc_policy = data.pair_accuracy(distance_scores(mu, data.candidates))
    mse = float(((mu - data.experts[:, : mu.shape[1]]) ** 2).mean())
    return {"pair_accuracy": round(acc, 4), "pair_accuracy_policy": round(acc_policy, 4), "expert_mse": round(mse, 5)}


def train(cfg: SceneActionTrainConfig, progress: bool = True) -> dict[str, Any]:
    """Runs the command (see the module doc); returns the summary it writes."""
    import torch
    from torch.nn import functional as F
    from tqdm import tqdm

    from etts.models.checkpoint import load_model, save_model
    from etts.weights import resolve

    if not cfg.model:
        raise ValueError("--model: name the reasoning-VLA folder to start from (e.g. etts:weights/libero_goal/consistency)")
    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    t0 = time.time()
    data = load_pairs(cfg.data)
    base = load_model(resolve(cfg.model))
    h, r = state_inputs(base, data, cfg.batch)
    rng = np.random.default_rng(cfg.seed)
    val_idx = data.held_out_samples(cfg.val_fraction, rng)
    train_idx = np.setdiff1d(np.arange(len(data.images)), val_idx)
    if len(val_idx) == 0 or len(train_idx) == 0:
        raise ValueError(f"--val-fraction {cfg.val_fraction} leaves no {'held-out' if len(val_idx) == 0 else 'training'} "
                         f"episode among the {len(np.unique(np.asarray(data.episodes)))} of --data")
    val = data.subset(val_idx)
    vi = torch.as_tensor(val_idx)

    def rows(i: Any) -> dict[str, Any]:
        return {k: v[i] for k, v in r.items()}

    model = copy.deepcopy(base)
    for p in model.parameters():
        p.requires_grad_(False)
    params = [p for name in TRAINED for p in getattr(model, name).parameters()]
    for p in params:
        p.requires_grad_(True)
    opt = torch.optim.AdamW(params, lr=cfg.lr, weight_decay=cfg.weight_decay)
    d = model.config.action_dim
    target = model.actions_to_bins(torch.as_tensor(np.asarray(data.experts)[:, :d], dtype=torch.float32))
    history = [{"epoch": 0, "loss": None, **evaluate(model, val, h[vi], rows(vi))}]
    best, best_state = history[0], copy.deepcopy(model.state_dict())
    bar = tqdm(range(1, cfg.epochs + 1), desc="scene-action", unit="epoch", disable=not progress)
    for epoch in bar:
        model.train()
        order = rng.permutation(train_idx)
        total = 0.0
        for b in range(0, len(order), cfg.batch):
            i = torch.as_tensor(order[b : b + cfg.batch])
            logits = model.action_logits(h[i], rows(i))
            loss = F.cross_entropy(logits.reshape(-1, logits.shape[-1]), target[i].reshape(-1))
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += float(loss.detach()) * len(i)
        model.eval()
        row = {"epoch": epoch, "loss": round(total / len(order), 4), **evaluate(model, val, h[vi], rows(vi))}
        history.append(row)
        if row["pair_accuracy"] > best["pair_accuracy"]:
            best, best_state = row, copy.deepcopy(model.state_dict())
        bar.set_postfix(val=row["pair_accuracy"], best=best["pair_accuracy"])
    model.load_state_dict(best_state)
    out = Path(cfg.out)
    save_model(model.eval(), out / "model")
    if cfg.export:
        save_model(model, cfg.export, half=True)
    save_config(cfg, out)
    summary = {"out": str(out), "states": len(data.images), "held_out_states": len(val_idx),
               "pairs": len(data.pairs), "kept_epoch": best["epoch"], "held_out": {k: best[k] for k in
               ("pair_accuracy", "pair_accuracy_policy", "expert_mse")}, "start": history[0],
               "epochs": history, "seconds": round(time.time() - t0, 1)}
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    return summary


def main(argv: list[str]) -> int:
    """`etts train scene-action`."""
    cfg = parse_command("etts train scene-action", "teach a reasoning VLA's action head the expert's actions at closed-loop states",
                        SceneActionTrainConfig, argv, required=("data", "model", "out"))
    try:
        summary = train(cfg)
    except (ValueError, FileNotFoundError) as e:
        raise SystemExit(f"etts train scene-action: {e}") from None
    print(json.dumps({k: v for k, v in summary.items() if k != "epochs"}))
    return 0
