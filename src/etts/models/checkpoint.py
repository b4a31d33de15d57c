"""Reasoning-VLA checkpoints: a folder with `config.json` (sizes + vocab) and `model.safetensors`."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import torch
from safetensors.torch import load_file, save_file

from etts.models.reasoning_vla import ReasoningVLA, ReasoningVLAConfig
from etts.models.vocab import Vocab

KIND = "etts.reasoning_vla"


def save_model(model: ReasoningVLA, path: str | Path, half: bool = False) -> Path:
    """Writes `model` to folder `path` (created); returns the folder. `half` stores float16 weights
    (half the size, for shipping; `load_model` casts them back to float32)."""
    out = Path(path)
    out.mkdir(parents=True, exist_ok=True)
    cast = (lambda v: v.half() if v.is_floating_point() else v) if half else (lambda v: v)
    state = {k: cast(v.detach()).contiguous().clone() for k, v in model.state_dict().items()}
    save_file(state, str(out / "model.safetensors"))
    (out / "config.json").write_text(json.dumps({"model_type": KIND, **model.meta()}, indent=1))
    return out


def is_model_folder(path: str | Path) -> bool:
    """True when `path` holds a reasoning-VLA checkpoint."""
    cfg = Path(path) / "config.json"
    return cfg.is_file() and json.loads(cfg.read_text()).get("model_type") == KIND


def load_model(path: str | Path) -> ReasoningVLA:
    """Loads a folder written by `save_model` (eval mode, float32)."""
    folder = Path(path)
    if not is_model_folder(folder):
        raise FileNotFoundError(f"{folder} is not a reasoning-VLA checkpoint (no config.json with model_type={KIND})")
    meta = json.loads((folder / "config.json").read_text())
    meta["config"].setdefault("film", False)  # checkpoints from before instruction FiLM
    meta["config"].setdefault("plan_mask", False)  # ... and before plan-constrained subtasks
    if "action_reads_text" in meta["config"]:  # the text scope's first, two-valued form
        meta["config"]["text_scope"] = "all" if meta["config"].pop("action_reads_text") else "reasoning"
    model = ReasoningVLA(ReasoningVLAConfig(**meta["config"]), Vocab.from_dict(meta["vocab"]))
    model.load_state_dict(load_file(str(folder / "model.safetensors")))
    return model.eval()


def random_model(vocab: Vocab, seed: int = 0, **sizes: Any) -> ReasoningVLA:
    """A random-initialised model (tests, smoke runs)."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        return ReasoningVLA(ReasoningVLAConfig(**sizes), vocab).eval()
