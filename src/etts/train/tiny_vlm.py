"""What the tiny-VLM trainers share (`etts train reasoning-verifier`, `etts train feedback`).

The model (fresh or resumed), the resumable AdamW loop with warm-up, gradient clipping and a
wall-time budget counted over resumes, checkpoints (`<out>/ckpt`: model, optimiser, state), the
float16 export, and the CLI flags generated from a trainer's config dataclass.
"""

from __future__ import annotations

import copy
import json
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, TypeVar

import numpy as np
import torch

from etts.config import knob

T = TypeVar("T")


class LoopConfig(Protocol):
    """The knobs `fit` reads (both trainers' configs have them)."""

    hidden: int
    layers: int
    max_pixels: int
    vocab: int
    lr: float
    batch: int
    max_steps: int
    max_minutes: float
    ckpt_every: int
    seed: int


def tiny_model(
    cfg: LoopConfig, path: Path | None = None, corpus: Callable[[], Sequence[str]] | None = None
) -> tuple[Any, Any]:
    """(model, processor): the one saved at `path` when it exists, else a fresh tiny Qwen2.5-VL
    whose `cfg.vocab`-token BPE is also trained on `corpus()` (the trainer's domain text; only
    built for a fresh model)."""
    from etts.models.tiny import build_tiny_vlm, load_tiny

    if path is not None and path.is_dir():
        return load_tiny(path)
    return build_tiny_vlm(
        hidden=cfg.hidden, layers=cfg.layers, seed=cfg.seed, max_pixels=cfg.max_pixels, vocab_size=cfg.vocab,
        corpus=corpus() if corpus is not None else (),
    )


def start_from(out: Path, init: str = "") -> Path:
    """The model folder a trainer starts from: its own checkpoint when resuming, else `init`
    (a model folder or an `etts:` path, fine-tuned), else `out/ckpt/model`, which does not
    exist yet, so a fresh model is built."""
    from etts.weights import resolve

    ckpt = out / "ckpt" / "model"
    if ckpt.is_dir() or not init:
        return ckpt
    path = Path(resolve(init))
    if not (path / "config.json").is_file():
        raise FileNotFoundError(f"--init {init}: not a model folder (no config.json in {path})")
    return path


def corpus_sample(items: Sequence[T], seed: int, n: int = 400) -> list[T]:
    """`n` of `items` in a seeded random order: the examples whose prompts train a tokenizer."""
    return [items[i] for i in np.random.default_rng(seed).permutation(len(items))[:n]]


def prompt_texts(convs: Sequence[Any]) -> list[str]:
    """The text parts of the conversations `convs` (a tokenizer corpus)."""
    out = []
    for conv in convs:
        for msg in conv:
            content = msg.content if isinstance(msg.content, (list, tuple)) else [msg.content]
            out += [c for c in content if isinstance(c, str)]
    return out


def save_fp16(model: Any, processor: Any, path: Path) -> None:
    """The model in float16 (the engine loads it back as float32 on CPU)."""
    from etts.models.tiny import save_tiny

    save_tiny(copy.deepcopy(model).half(), processor, path)


def fit(
    backend: Any, items: Sequence[T], loss_of: Callable[[list[T]], torch.Tensor], cfg: LoopConfig,
    out: Path | None = None, log: bool = False,
) -> dict[str, Any]:
    """AdamW over random batches of `items`; resumes from `out/ckpt` when present.

    `backend` holds `.model` and `.processor` (the transformers engine). Stops after
    `cfg.max_steps` steps or `cfg.max_minutes` of training (counted over resumes). Returns the
    state: step, wall seconds, losses.
    """
    model = backend.model
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=0.0)
    state: dict[str, Any] = {"step": 0, "train_s": 0.0, "losses": []}
    ckpt = out / "ckpt" if out is not None else None
    if ckpt is not None and (ckpt / "state.json").is_file():
        state = json.loads((ckpt / "state.json").read_text())
        opt.load_state_dict(torch.load(ckpt / "optimizer.pt", weights_only=True))
        if log:
            print(json.dumps({"resumed_at_step": state["step"]}), flush=True)
    t0, done0 = time.perf_counter(), state["train_s"]
    while state["step"] < cfg.max_steps and state["train_s"] < 60 * cfg.max_minutes:
        rng = np.random.default_rng([cfg.seed, state["step"]])
        batch = [items[i] for i in rng.choice(len(items), size=min(cfg.batch, len(items)), replace=False)]
        for g in opt.param_groups:  # linear warm-up, then constant
            g["lr"] = cfg.lr * min(1.0, (state["step"] + 1) / 20)
        loss = loss_of(batch)
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()
        state["step"] += 1
        state["losses"].append(round(float(loss.detach()), 5))
        state["train_s"] = done0 + time.perf_counter() - t0
        if log and state["step"] % 10 == 0:
            recent = float(np.mean(state["losses"][-10:]))
            print(json.dumps({"step": state["step"], "loss": round(recent, 4), "train_s": round(state["train_s"], 1)}), flush=True)
        if ckpt is not None and state["step"] % cfg.ckpt_every == 0:
            _checkpoint(backend, opt, state, ckpt)
    if ckpt is not None:
        _checkpoint(backend, opt, state, ckpt)
    return state


def _checkpoint(backend: Any, opt: torch.optim.Optimizer, state: dict[str, Any], ckpt: Path) -> None:
    from etts.models.tiny import save_tiny

    save_tiny(backend.model, backend.processor, ckpt / "model")
    torch.save(opt.state_dict(), ckpt / "optimizer.pt")
    (ckpt / "state.json").write_text(json.dumps(state))


@dataclass
class TinyRunFiles:
    """What both tiny-VLM trainers read and write (the first settings of their configs)."""

    demos: str = knob("", doc="directory of LIBERO HDF5 demos with E-CoT labels (several: comma-separated)")
    policy: str = knob("", doc="embedded policy checkpoint whose sampled traces join the data (empty: none)")
    out: str = knob("", doc="run folder (resumed when it holds a checkpoint; train_config.yaml is written there)")
    cache: str = knob("", doc="npz cache of the loaded demo steps (default: <out>/steps128.npz)")
    init: str = knob("", doc="fine-tune this model folder (e.g. etts:weights/reasoning_verifier) instead of a fresh "
                     "tiny model; its tokenizer is kept (ignored when the run folder has a checkpoint)")
