"""Shared pieces of the transformers-based adapters (`ecot`, `molmoact`, `er1`, the `hf` planner).

Importing this module is light: torch and transformers are imported inside the functions.
The action de-tokenisation here is the OpenVLA / MolmoAct scheme, written from their papers and
`predict_action` / `parse_action`: action token id t encodes bin ``b = V - t`` (V the base
tokenizer's vocabulary size, so the last `n_bins` ids are actions), the normalised value is the
centre of bin ``clip(b - 1, 0, n_bins - 2)`` of ``linspace(-1, 1, n_bins)``, and dimensions whose
`mask` is true are un-normalised from [-1, 1] to [q01, q99].
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

HF_EXTRA = "pip install 'etts[hf]'"


def require_hf() -> tuple[Any, Any]:
    """Imports torch and transformers, or raises an ImportError naming the extra."""
    try:
        import torch
        import transformers
    except ImportError as e:  # pragma: no cover - CI installs the extra
        raise ImportError(f"this policy needs torch and transformers: {HF_EXTRA} ({e})") from e
    return torch, transformers


# ----------------------------------------------------------------------------- action bins


def bin_centers(n_bins: int = 256) -> np.ndarray:
    """The n_bins - 1 bin centres of ``linspace(-1, 1, n_bins)``."""
    edges = np.linspace(-1.0, 1.0, n_bins)
    return (edges[:-1] + edges[1:]) / 2.0


def action_token_range(vocab_size: int, n_bins: int = 256) -> tuple[int, int]:
    """[lo, hi) of the token ids that encode action bins (the last n_bins of the base vocabulary)."""
    return vocab_size - n_bins, vocab_size


def decode_action_tokens(
    token_ids: Sequence[int] | np.ndarray, vocab_size: int, stats: Mapping[str, Any] | None, n_bins: int = 256
) -> np.ndarray:
    """Token ids (..., D) -> continuous actions (..., D), un-normalised with `stats` when given.

    Args:
        token_ids: generated action token ids.
        vocab_size: V, the base tokenizer vocabulary size.
        stats: the checkpoint's action statistics (`q01`, `q99`, optional `mask`), or None to
            return normalised actions in [-1, 1].
        n_bins: number of bins (256 for OpenVLA, E-CoT and MolmoAct).
    """
    ids = np.asarray(token_ids, dtype=np.int64)
    centers = bin_centers(n_bins)
    normalized = centers[np.clip(vocab_size - ids - 1, 0, centers.shape[0] - 1)]
    if stats is None:
        return normalized
    q01, q99 = np.asarray(stats["q01"], dtype=np.float64), np.asarray(stats["q99"], dtype=np.float64)
    mask = np.asarray(stats.get("mask", np.ones_like(q01, dtype=bool)), dtype=bool)
    return np.where(mask, 0.5 * (normalized + 1.0) * (q99 - q01) + q01, normalized)


def gripper_range(stats: Mapping[str, Any] | None, dim: int = -1) -> tuple[float, float]:
    """The two values the gripper dimension decodes to, in the action space the policy returns.

    Un-normalised dims decode onto [q01, q99]. A dim the statistics leave un-normalised (`mask`
    false: OpenVLA's, E-CoT's and MolmoAct's gripper) was binned from the dataset's raw values, so
    it decodes to those raw values, whose range the same statistics give: Bridge's gripper lives in
    [0, 1] (q01 0, q99 1), not in the bins' [-1, 1]. Falls back to (min, max), then to (-1, 1)
    where the statistics give no usable range.
    """
    if not stats:
        return (-1.0, 1.0)
    for lo_key, hi_key in (("q01", "q99"), ("min", "max")):
        if lo_key in stats and hi_key in stats:
            lo = float(np.asarray(stats[lo_key], dtype=np.float64)[dim])
            hi = float(np.asarray(stats[hi_key], dtype=np.float64)[dim])
            if np.isfinite(lo) and np.isfinite(hi) and hi > lo:
                return (lo, hi)
    return (-1.0, 1.0)


def select_stats(norm_stats: Mapping[str, Any] | None, unnorm_key: str | None) -> Mapping[str, Any] | None:
    """The `action` statistics for `unnorm_key` (the only key when None), as OpenVLA resolves them."""
    if not norm_stats:
        return None
    if unnorm_key is None:
        if len(norm_stats) != 1:
            raise ValueError(f"the checkpoint has statistics for {sorted(norm_stats)}; set unnorm_key")
        unnorm_key = next(iter(norm_stats))
    if unnorm_key not in norm_stats:
        raise ValueError(f"unnorm_key {unnorm_key!r} not in the checkpoint's statistics {sorted(norm_stats)}")
    entry = norm_stats[unnorm_key]
    return entry.get("action", entry)


def load_norm_stats(model: Any, path: str | None) -> Mapping[str, Any] | None:
    """Action statistics from `path` (dataset_statistics.json), else the model or its config."""
    if path:
        return json.loads(Path(path).read_text())
    stats = getattr(model, "norm_stats", None)
    if not stats:
        stats = getattr(getattr(model, "config", None), "norm_stats", None)
    return stats or None


# ----------------------------------------------------------------------------- loading + sampling


def load_model(checkpoint: str, *, dtype: str, device: str, trust_remote_code: bool) -> tuple[Any, Any]:
    """Loads (model, processor) from a hub id or local folder.

    Remote-code checkpoints (OpenVLA/E-CoT, MolmoAct) declare their classes in `auto_map`; the
    class is taken from there, so checkpoints written for `AutoModelForVision2Seq` load too.
    """
    torch, tf = require_hf()
    from transformers.dynamic_module_utils import get_class_from_dynamic_module

    cfg = tf.AutoConfig.from_pretrained(checkpoint, trust_remote_code=trust_remote_code)
    auto_map = getattr(cfg, "auto_map", None) or {}
    kwargs: dict[str, Any] = {"dtype": getattr(torch, dtype), "trust_remote_code": trust_remote_code}
    cls: Any
    for key in ("AutoModelForImageTextToText", "AutoModelForVision2Seq", "AutoModelForCausalLM"):
        if trust_remote_code and key in auto_map:
            cls = get_class_from_dynamic_module(auto_map[key], checkpoint)
            break
    else:
        mapping = tf.models.auto.modeling_auto.MODEL_FOR_IMAGE_TEXT_TO_TEXT_MAPPING_NAMES
        cls = tf.AutoModelForImageTextToText if cfg.model_type in mapping else tf.AutoModelForCausalLM
    model = cls.from_pretrained(checkpoint, **kwargs)
    model.to(resolve_device(device)).eval()
    return model, load_processor(checkpoint, trust_remote_code)


def load_processor(checkpoint: str, trust_remote_code: bool) -> Any:
    """`AutoProcessor`, or the tiny-model factory's loader for folders it wrote."""
    _, tf = require_hf()
    from etts.models import tiny

    if tiny.is_tiny_folder(checkpoint):  # its Qwen2.5-VL processor has no video slot
        return tiny.load_processor(checkpoint)
    return tf.AutoProcessor.from_pretrained(checkpoint, trust_remote_code=trust_remote_code)


def resolve_device(device: str) -> str:
    """`auto` -> cuda when available, else cpu."""
    if device != "auto":
        return device
    torch, _ = require_hf()
    return "cuda" if torch.cuda.is_available() else "cpu"


def seed_from(rng: np.random.Generator) -> int:
    """Draws a torch seed from the caller's generator, so a seeded run is reproducible."""
    torch, _ = require_hf()
    seed = int(rng.integers(0, 2**31 - 1))
    torch.manual_seed(seed)
    return seed


def tokenizer_of(processor: Any) -> Any:
    """The text tokenizer of a processor (or the processor itself when it is a tokenizer)."""
    return getattr(processor, "tokenizer", processor)


def to_device(inputs: Mapping[str, Any], model: Any) -> dict[str, Any]:
    """Moves tensors to the model's device; floating tensors (pixels) to its dtype."""
    out = {}
    for k, v in inputs.items():
        if hasattr(v, "to"):
            v = v.to(model.device, dtype=model.dtype) if v.is_floating_point() else v.to(model.device)
        out[k] = v
    return out


class AllowedTokens:
    """A logits processor that keeps only ids in [lo, hi) (action tokens)."""

    def __init__(self, lo: int, hi: int) -> None:
        self.lo, self.hi = lo, hi

    def __call__(self, input_ids: Any, scores: Any) -> Any:
        masked = scores.clone()
        masked[:, : self.lo] = float("-inf")
        masked[:, self.hi :] = float("-inf")
        return masked


def sample(
    model: Any,
    inputs: Mapping[str, Any],
    n: int,
    *,
    temperature: float,
    max_new_tokens: int,
    batched: bool,
    min_new_tokens: int = 0,
    allowed: tuple[int, int] | None = None,
    top_p: float = 1.0,
) -> list[list[int]]:
    """Samples `n` continuations of `inputs`; returns the new token ids of each (EOS stripped).

    `batched=False` makes n calls of batch size 1, for remote code (OpenVLA) that refuses larger
    generation batches; `temperature=0` is greedy decoding.
    """
    torch, tf = require_hf()
    kwargs: dict[str, Any] = {"max_new_tokens": max_new_tokens, "min_new_tokens": min_new_tokens}
    if temperature > 0:
        kwargs.update(do_sample=True, temperature=temperature, top_p=top_p, top_k=0)
    else:
        kwargs.update(do_sample=False)
    if allowed is not None:
        kwargs["logits_processor"] = tf.LogitsProcessorList([AllowedTokens(*allowed)])
    gen_cfg = getattr(model, "generation_config", None)
    eos = getattr(gen_cfg, "eos_token_id", None)
    eos_ids = set(eos if isinstance(eos, list) else [] if eos is None else [eos])
    if gen_cfg is not None and getattr(gen_cfg, "pad_token_id", None) is None and eos_ids:
        kwargs["pad_token_id"] = min(eos_ids)
    prompt_len = int(inputs["input_ids"].shape[1])
    outs: list[list[int]] = []
    if temperature <= 0:  # greedy decoding is deterministic: decode once
        batched, reps, n = True, n, 1
    else:
        reps = 1
    with torch.inference_mode():
        for k in [n] if batched else [1] * n:
            ids = model.generate(**inputs, num_return_sequences=k, **kwargs)
            for row in ids[:, prompt_len:].tolist():
                outs.append(_strip(row, eos_ids))
    return [o for o in outs for _ in range(reps)]


def _strip(row: list[int], eos_ids: set[int]) -> list[int]:
    for i, t in enumerate(row):
        if t in eos_ids:
            return row[:i]
    return row


def cut_after(tokenizer: Any, ids: list[int], marker: str) -> int | None:
    """The smallest k such that ``decode(ids[:k])`` contains `marker`, or None."""
    if marker not in tokenizer.decode(ids, skip_special_tokens=True):
        return None
    lo, hi = 1, len(ids)
    while lo < hi:  # decode(ids[:k]) containing the marker is monotone in k
        mid = (lo + hi) // 2
        if marker in tokenizer.decode(ids[:mid], skip_special_tokens=True):
            hi = mid
        else:
            lo = mid + 1
    return lo


def append_ids(inputs: dict[str, Any], ids: Sequence[int]) -> dict[str, Any]:
    """`inputs` with token ids appended to `input_ids` (and ones to `attention_mask`)."""
    torch, _ = require_hf()
    x = inputs["input_ids"]
    extra = torch.tensor([list(ids)], dtype=x.dtype, device=x.device)
    out = dict(inputs, input_ids=torch.cat([x, extra], dim=1))
    if "attention_mask" in inputs:
        m = inputs["attention_mask"]
        out["attention_mask"] = torch.cat([m, torch.ones_like(extra, dtype=m.dtype)], dim=1)
    return out


def chat_inputs(
    processor: Any, model: Any, images: Sequence[np.ndarray], text: str, image_in_chat: bool, nest_images: bool = False
) -> tuple[dict[str, Any], str]:
    """Encodes one user turn (`text` plus `images`) with the processor's chat template.

    `image_in_chat` puts image entries in the chat content (Qwen2.5-VL, LLaVA); MolmoAct's
    processor inserts its image tokens itself from `images=`, so its turn is text only, and it takes
    the images of one prompt as a nested list (`nest_images`).
    Returns (model inputs on the model's device, the templated prompt text).
    """
    from PIL import Image

    content: list[dict[str, Any]] = [{"type": "image"} for _ in images] if image_in_chat else []
    content.append({"type": "text", "text": text})
    prompt = processor.apply_chat_template(
        [{"role": "user", "content": content}], tokenize=False, add_generation_prompt=True
    )
    pil = [Image.fromarray(np.asarray(im)) for im in images]
    arg: Any = [pil] if nest_images else (pil if len(pil) != 1 else pil[0])
    enc = processor(text=prompt, images=arg, return_tensors="pt")
    return to_device(dict(enc), model), prompt
