"""The reward network behind the `reward_model` action verifier (torch).

`RewardNet` = a VLM backbone (any `AutoModelForImageTextToText`; Qwen2-VL family: prefix cache) + a linear
head on the final hidden state of the last action token. Scoring N actions for one observation
runs the shared prompt once (prefix KV cache) and only the N action-token suffixes.

Checkpoint folder: `backbone/` (HF layout, LoRA merged), `reward_head.pt`, `reward_model.json`
(bins, bounds, token offset, prompt options).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from etts.backends.base import Message, as_image
from etts.backends.hf_forward import Encoded
from etts.backends.transformers import TransformersBackend, load_model
from etts.verifiers.reward_model import ACTION_PROMPT, ACTION_PROMPT_WITH_REASONING, ActionBins


def default_action_offset(vocab: int, processor: Any, bins: int) -> int:
    """First id of the highest run of `bins` embedding rows holding no special or added token
    (OpenVLA's "last 256 tokens", skipping e.g. an `<image>` token appended after them)."""
    tok = getattr(processor, "tokenizer", processor)
    reserved = set(getattr(tok, "all_special_ids", [])) | set(getattr(tok, "added_tokens_decoder", {}))
    offset = vocab - bins
    while offset >= 0 and any(offset <= r < offset + bins for r in reserved):
        offset = min(r for r in reserved if offset <= r < offset + bins) - bins
    if offset < 0:
        raise ValueError(f"no run of {bins} ordinary token ids in a vocabulary of {vocab}")
    return offset


class RewardNet(nn.Module):
    """Backbone + scalar head.

    Args:
        model: the VLM backbone.
        processor: its processor.
        bins: action binning (bounds, 256 bins).
        offset: token id of bin 0 (default: the last `bins.bins` embedding rows).
    """

    def __init__(self, model: Any, processor: Any, bins: ActionBins, offset: int | None = None) -> None:
        super().__init__()
        self.backbone = model
        self.processor = processor
        self.bins = bins
        vocab = model.get_input_embeddings().num_embeddings
        self.offset = default_action_offset(vocab, processor, bins.bins) if offset is None else offset
        if not 0 <= self.offset <= vocab - bins.bins:
            raise ValueError(f"action token offset {self.offset} + {bins.bins} bins exceeds the vocabulary ({vocab})")
        self.backend = TransformersBackend(model, processor, prefix_cache=True)
        hidden = model.get_input_embeddings().embedding_dim
        self.head = nn.Linear(hidden, 1)
        nn.init.normal_(self.head.weight, std=0.02)
        nn.init.zeros_(self.head.bias)
        self.head.to(model.device)
        self._vision_cache: dict[bytes, torch.Tensor] = {}  # frozen-tower features while training

    @classmethod
    def create(cls, backbone: str, low: Any, high: Any, device: str = "cpu", dtype: str = "auto") -> RewardNet:
        """A fresh reward net on a backbone folder, hub name or `tiny:<hidden>`."""
        model, processor = load_model(backbone, device, dtype)
        return cls(model, processor, ActionBins(tuple(map(float, low)), tuple(map(float, high))))

    def encode(self, image: np.ndarray, instruction: str, actions: np.ndarray, reasoning: str | None = None) -> list[Encoded]:
        """One sequence per action: the prompt, then the action's bin tokens."""
        text = (
            ACTION_PROMPT_WITH_REASONING.format(instruction=instruction, reasoning=reasoning)
            if reasoning
            else ACTION_PROMPT.format(instruction=instruction)
        )
        base = self.backend.encode([[Message("user", (as_image(image), text))]])[0]
        ids = self.bins.token_ids(np.asarray(actions), self.offset)
        return [Encoded(base.ids + row.tolist(), base.images, base.keys, base.spans) for row in ids]

    def rewards(self, encs: list[Encoded], grad: bool = False) -> torch.Tensor:
        """Raw rewards (B,); `grad=True` runs a plain batch with autograd (training)."""
        cache = None
        if grad:
            visual = getattr(getattr(self.backbone, "model", self.backbone), "visual", None)
            frozen = visual is not None and not any(p.requires_grad for p in visual.parameters())
            cache = self._vision_cache if frozen else None
        hidden = self.backend.last_hidden(encs, grad=grad, vision_cache=cache)
        return self.head(hidden.to(self.head.weight.dtype)).squeeze(-1)

    @torch.no_grad()
    def score(self, image: np.ndarray, instruction: str, actions: np.ndarray, reasoning: str | None = None) -> np.ndarray:
        """Raw scores of `actions` (N, D) or (N, H, D) for one observation -> (N,)."""
        actions = np.asarray(actions)
        if len(actions) == 0:
            return np.zeros(0)
        return self.rewards(self.encode(image, instruction, actions, reasoning)).double().cpu().numpy()

    def save(self, path: str | Path) -> Path:
        """Writes the checkpoint folder (merge LoRA adapters before calling)."""
        from etts.models.tiny import save_tiny

        out = Path(path)
        out.mkdir(parents=True, exist_ok=True)
        save_tiny(self.backbone, self.processor, out / "backbone")
        torch.save({k: v.detach().cpu() for k, v in self.head.state_dict().items()}, out / "reward_head.pt")
        meta = {"bins": self.bins.bins, "low": list(self.bins.low), "high": list(self.bins.high), "offset": self.offset}
        (out / "reward_model.json").write_text(json.dumps(meta, indent=2))
        return out

    @classmethod
    def load(cls, path: str | Path, device: str = "cpu", dtype: str = "auto") -> RewardNet:
        """Loads a checkpoint folder written by `save`."""
        root = Path(path)
        meta_path = root / "reward_model.json"
        if not meta_path.is_file():
            raise FileNotFoundError(f"{root} is not a reward-model checkpoint (no reward_model.json); "
                                    "train one with `etts train action-verifier --data ... --out ...`")
        meta = json.loads(meta_path.read_text())
        model, processor = load_model(str(root / "backbone"), device, dtype)
        bins = ActionBins(tuple(meta["low"]), tuple(meta["high"]), int(meta["bins"]))
        net = cls(model, processor, bins, offset=int(meta["offset"]))
        net.head.load_state_dict(torch.load(root / "reward_head.pt", map_location=model.device, weights_only=True))
        return net.eval()
