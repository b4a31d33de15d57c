"""`etts train policy`: behaviour cloning of the embedded reasoning VLA on LIBERO demos.

Loss = cross-entropy of every reasoning head (teacher-forced: each head conditioned on the label
fields before it) + box presence/corners + the action head's 256-bin cross-entropy with soft
(Gaussian) targets, conditioned on the *label* reasoning. A fraction of steps gets a
feedback-augmented prompt whose feedback states the correct subtask and move, so that feedback
steers the reasoning heads. Checkpoints (model folder + optimiser/RNG state) are written every
epoch into `--out`; rerunning the same command resumes from the last one. Settings:
`PolicyTrainConfig` (flags, `--config FILE.yaml`, `--set key=value`), saved as `<out>/train_config.yaml`.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
from torch.nn import functional as F

from etts.config import knob
from etts.data.steps import Steps, load_steps, split_episodes
from etts.models.checkpoint import load_model, save_model
from etts.models.critique import critique
from etts.models.reasoning_vla import ReasoningVLA, ReasoningVLAConfig
from etts.models.vocab import REASONING_FIELDS, Vocab, encode_labels
from etts.train.command import parse_command, save_config
from etts.weights import resolve


class Batches:
    """Tensors of a `Steps` set plus its encoded labels, sliced into (augmented) batches."""

    def __init__(self, steps: Steps, vocab: Vocab, config: ReasoningVLAConfig) -> None:
        self.steps, self.vocab = steps, vocab
        lab = encode_labels(steps.labels, vocab, config.n_points, config.coord_size, config.coord_bins)
        self.t = {k: torch.from_numpy(v) for k, v in lab.items()}
        self.t.update(
            agentview=torch.from_numpy(steps.agentview),
            wrist=torch.from_numpy(steps.wrist),
            state=torch.from_numpy(steps.state),
            actions=torch.from_numpy(steps.actions),
        )

    def get(self, idx: np.ndarray, rng: np.random.Generator, p_feedback: float = 0.0, shift: int = 0) -> dict[str, Any]:
        b: dict[str, Any] = {k: v[idx] for k, v in self.t.items()}
        if shift:
            b["agentview"], b["wrist"] = (random_shift(b[k], shift, rng) for k in ("agentview", "wrist"))
        b["instructions"] = [self.steps.instructions[i] for i in idx]
        b["feedback"] = [self.feedback(i, rng) if rng.random() < p_feedback else "" for i in idx]
        return b

    def feedback(self, i: int, rng: np.random.Generator) -> str:
        """The advisor's critique of a random wrong-or-right trace at step `i` (correct directive)."""
        lab = self.steps.labels[i]
        fields = self.vocab.fields
        wrong = {f: fields[f][rng.integers(1, len(fields[f]))] if rng.random() < 0.5 else lab[f] for f in ("subtask", "move")}
        return critique(lab, wrong)


def random_shift(images: torch.Tensor, pad: int, rng: np.random.Generator) -> torch.Tensor:
    """Random translation by up to `pad` pixels (replicate padding), one offset per batch."""
    x = F.pad(images.permute(0, 3, 1, 2).float(), (pad,) * 4, mode="replicate")
    dy, dx = rng.integers(0, 2 * pad + 1, size=2)
    s = images.shape[1]
    return x[:, :, dy : dy + s, dx : dx + s].permute(0, 2, 3, 1).to(images.dtype)


def soft_ce(logits: torch.Tensor, target: torch.Tensor, sigma: float) -> torch.Tensor:
    """Cross-entropy against a Gaussian over neighbouring bins (sigma in bins; 0 = one-hot)."""
    if sigma <= 0:
        return F.cross_entropy(logits.flatten(0, -2), target.flatten())
    k = torch.arange(logits.shape[-1])
    w = torch.exp(-0.5 * ((k - target.unsqueeze(-1)) / sigma) ** 2)
    w = w / w.sum(-1, keepdim=True)
    return -(w * F.log_softmax(logits, -1)).sum(-1).mean()


def losses(model: ReasoningVLA, b: dict[str, Any]) -> dict[str, torch.Tensor]:
    """Per-part training losses of one batch (teacher-forced reasoning)."""
    h = model.encode(b["agentview"], b["wrist"], b["state"], b["instructions"], b["feedback"])
    out = model.reasoning_logits(h, b)
    parts = {f: F.cross_entropy(out[f], b[f]) for f in REASONING_FIELDS}
    parts["points"] = soft_ce(out["points"], b["points"], 1.0)
    box = out["boxes"]
    parts["box_present"] = F.binary_cross_entropy_with_logits(box[..., 0], b["box_present"])
    coords = box[..., 1:].reshape(*box.shape[:2], 4, -1)
    m = b["box_present"].bool()
    parts["boxes"] = soft_ce(coords[m], b["boxes"][m], 1.0) if m.any() else box.sum() * 0
    parts["action"] = soft_ce(model.action_logits(h, b), model.actions_to_bins(b["actions"]), 2.0)
    return parts


@torch.no_grad()
def evaluate(model: ReasoningVLA, data: Batches, batch: int = 256, seed: int = 0) -> dict[str, float]:
    """Held-out action MSE to the expert: given label reasoning, sampled (greedy) reasoning, shuffled reasoning."""
    model.eval()
    gen = torch.Generator().manual_seed(seed)
    rng = np.random.default_rng(seed)
    sums = {"mse_label_reasoning": 0.0, "mse_greedy_reasoning": 0.0, "mse_shuffled_reasoning": 0.0, "subtask_acc": 0.0, "move_acc": 0.0,
            "subtask_acc_feedback": 0.0, "move_acc_feedback": 0.0}
    n = len(data.steps)
    for lo in range(0, n, batch):
        idx = np.arange(lo, min(n, lo + batch))
        b = data.get(idx, rng)
        h = model.encode(b["agentview"], b["wrist"], b["state"], b["instructions"], b["feedback"])
        target = b["actions"]
        greedy = model.sample_reasoning(h, 0.0, gen)
        perm = torch.from_numpy(rng.permutation(len(idx)))
        shuffled = {k: b[k][perm] for k in (*REASONING_FIELDS, "points")}
        for key, r in (("mse_label_reasoning", b), ("mse_greedy_reasoning", greedy), ("mse_shuffled_reasoning", shuffled)):
            sums[key] += float(((model.expected_action(model.action_logits(h, r)) - target) ** 2).mean(1).sum())
        sums["subtask_acc"] += float((greedy["subtask"] == b["subtask"]).sum())
        sums["move_acc"] += float((greedy["move"] == b["move"]).sum())
        fb = [data.feedback(int(i), rng) for i in idx]  # does the critique steer the reasoning?
        hf = model.encode(b["agentview"], b["wrist"], b["state"], b["instructions"], fb)
        steered = model.sample_reasoning(hf, 0.0, gen)
        sums["subtask_acc_feedback"] += float((steered["subtask"] == b["subtask"]).sum())
        sums["move_acc_feedback"] += float((steered["move"] == b["move"]).sum())
    model.train()
    return {k: round(v / max(n, 1), 5) for k, v in sums.items()}


def check_vocab(vocab: Vocab, labels: list[dict[str, Any]], init: str) -> None:
    """Fine-tuning keeps the checkpoint's heads, so every label value must already be in its vocabulary."""
    missing = sorted({f"{f}={lab.get(f)!r}" for lab in labels for f in REASONING_FIELDS if vocab.index(f, lab.get(f)) == 0})
    objects = sorted({name for lab in labels for name in lab.get("boxes", {})} - set(vocab.objects))
    if missing or objects:
        raise ValueError(f"--init {init}: the demos have reasoning labels its vocabulary lacks "
                         f"({', '.join([*missing[:5], *(f'object {o!r}' for o in objects[:5])])}"
                         f"{' ...' if len(missing) + len(objects) > 10 else ''}); train from scratch instead")


@dataclass
class PolicyTrainConfig:
    """`etts train policy` (flags, `--config FILE.yaml` or `--set`; saved as `<out>/train_config.yaml`)."""

    demos: list[str] = field(default_factory=list, metadata={"doc": "HDF5 demo files or directories (etts data demos)"})
    out: str = knob("", doc="run folder: model/, trainer_state.pt, summary.json, train_config.yaml")
    epochs: int = knob(30, ge=1)
    max_minutes: float = knob(1e9, gt=0, doc="stop after this much training wall time")
    batch: int = knob(64, ge=1)
    lr: float = knob(1e-3, gt=0)
    image_size: int = knob(64, ge=8)
    channels: int = knob(32, ge=1)
    hidden: int = knob(256, ge=1)
    obs_bottleneck: int = knob(128, ge=1, doc="width of the observation features the action head sees next to the reasoning")
    text_scope: Literal["all", "reasoning", "plan"] = knob(
        "all", doc="which heads read the instruction and feedback: all; reasoning (not the action head: the task reaches "
                   "the action through the trace); plan (only the plan head: the plan carries the task)")
    p_feedback: float = knob(0.25, ge=0, le=1, doc="share of steps with a feedback-augmented prompt")
    shift: int = knob(3, ge=0, doc="random image shift augmentation (px)")
    held_out: float = knob(0.2, ge=0, lt=1, doc="fraction of episodes per task held out")
    eval_every: int = knob(1, ge=1)
    threads: int = knob(1, ge=1)
    seed: int = 0
    init: str = knob("", doc="fine-tune this policy folder (e.g. etts:weights/policy) instead of a fresh model; its "
                     "architecture wins over the size settings; ignored when `out` holds a checkpoint to resume")
    export: str = knob("", doc="also write the final model here in float16 (e.g. src/etts/weights/policy)")


def train(args: PolicyTrainConfig) -> dict[str, Any]:
    """Trains (or resumes) and returns the summary written to `<out>/summary.json`."""
    torch.set_num_threads(args.threads)
    out = Path(args.out)
    rng = np.random.default_rng(args.seed)
    state_file = out / "trainer_state.pt"
    resuming = state_file.is_file()
    # a resumed run's or a fine-tuned checkpoint's architecture (image size included), vocabulary
    # and state normalisation win over the size flags
    start = load_model(out / "model") if resuming else load_model(resolve(args.init)) if args.init else None
    steps = load_steps(args.demos, image_size=start.config.image_size if start is not None else args.image_size)
    train_steps, test_steps = split_episodes(steps, args.held_out, np.random.default_rng(args.seed))
    if resuming:
        assert start is not None
        model = start.train()
        ts = torch.load(state_file, weights_only=False)
    elif start is not None:
        check_vocab(start.vocab, steps.labels, args.init)
        model, ts = start.train(), {"epoch": 0, "history": [], "wall_s": 0.0, "init": args.init}
    else:
        st = train_steps.state
        cfg = ReasoningVLAConfig(image_size=args.image_size, channels=args.channels, hidden=args.hidden,
                                 obs_bottleneck=args.obs_bottleneck, text_scope=args.text_scope,
                                 state_mean=st.mean(0).tolist(), state_std=(st.std(0) + 1e-3).tolist())
        torch.manual_seed(args.seed)
        model = ReasoningVLA(cfg, Vocab.from_labels(train_steps.labels)).train()
        ts = {"epoch": 0, "history": [], "wall_s": 0.0}
    opt = torch.optim.AdamW(model.parameters(), lr=args.lr, weight_decay=1e-4)
    if "optim" in ts:
        opt.load_state_dict(ts["optim"])
        rng = np.random.default_rng(ts["rng_seed"])
    tr, te = Batches(train_steps, model.vocab, model.config), Batches(test_steps, model.vocab, model.config)
    t_start = time.perf_counter()
    while ts["epoch"] < args.epochs and ts["wall_s"] < 60 * args.max_minutes:
        t0 = time.perf_counter()
        for g in opt.param_groups:  # cosine decay to 5% over --epochs
            g["lr"] = args.lr * (0.05 + 0.95 * 0.5 * (1 + math.cos(math.pi * ts["epoch"] / args.epochs)))
        perm = rng.permutation(len(train_steps))
        total: dict[str, float] = {}
        for lo in range(0, len(perm) - args.batch + 1, args.batch):
            parts = losses(model, tr.get(perm[lo : lo + args.batch], rng, args.p_feedback, args.shift))
            loss = sum(parts.values())
            opt.zero_grad()
            loss.backward()  # type: ignore[union-attr]
            opt.step()
            for k, v in parts.items():
                total[k] = total.get(k, 0.0) + float(v.detach()) * args.batch / len(perm)
        ts["epoch"] += 1
        ts["wall_s"] += time.perf_counter() - t0
        row = {"epoch": ts["epoch"], "epoch_s": round(time.perf_counter() - t0, 2), **{k: round(v, 4) for k, v in total.items()}}
        if ts["epoch"] % args.eval_every == 0 or ts["epoch"] >= args.epochs:
            row.update(evaluate(model, te) if len(test_steps) else {})
        ts["history"].append(row)
        print(json.dumps(row), flush=True)
        save_model(model, out / "model")
        ts.update(optim=opt.state_dict(), rng_seed=int(rng.integers(2**31)))
        torch.save(ts, state_file)
    summary = {
        "train_steps": len(train_steps), "test_steps": len(test_steps), "epochs": ts["epoch"],
        "train_wall_s": round(ts["wall_s"], 1), "this_run_s": round(time.perf_counter() - t_start, 1),
        "params": sum(p.numel() for p in model.parameters()),
        "final": evaluate(model, te) if len(test_steps) else {},
    }
    out.mkdir(parents=True, exist_ok=True)
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    if args.export:
        save_model(model, args.export, half=True)
    return summary


def main(argv: list[str]) -> int:
    """`etts train policy --demos DIR --out DIR`: BC-train the embedded reasoning VLA (resumable)."""
    cfg = parse_command("etts train policy", main.__doc__ or "", PolicyTrainConfig, argv, required=("demos", "out"))
    save_config(cfg, cfg.out)
    summary = train(cfg)
    print(json.dumps(summary))
    return 0
