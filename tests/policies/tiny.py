"""Tiny random-initialised VLMs of real transformers classes, built offline, for adapter tests.

The reasoning VLAs' own classes are remote code (OpenVLA/E-CoT's `OpenVLAForActionPrediction`,
MolmoAct's `MolmoActForActionReasoning`) that cannot be downloaded here. The nearest real thing is
LLaVA (`LlavaForConditionalGeneration`: a CLIP vision tower, a projector and a Llama or Qwen2
decoder — the Prismatic/OpenVLA and Molmo layout), with a hand-built Unigram tokenizer whose
last 256 base-vocabulary entries are action tokens (OpenVLA's convention), saved in the standard
folder layout and loaded back through `AutoModelForImageTextToText` / `AutoProcessor` exactly as a
real checkpoint is. `overfit` teaches it (prompt, image) -> answer pairs in a few dozen steps,
so generation emits well-formed reasoning and the whole parse/decode path can be checked end to end.
"""

from __future__ import annotations

import re
import string
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

N_BINS = 256
SPECIALS = ["<unk>", "<s>", "</s>", "<pad>"]
CHARS = [*string.printable[:95], "\n"]
ACTION_CHARS = [chr(0x100 + i) for i in range(N_BINS)]
IMAGE_SIZE = 32


def char_tokenizer(corpus: Sequence[str] = (), extra_tokens: list[str] | None = None) -> Any:
    """A Unigram tokenizer: every printable character, the words of `corpus` (so sequences stay
    short), and — as the last 256 base-vocabulary ids — the action tokens. `extra_tokens` are added
    as non-special tokens (like MolmoAct's depth tokens: kept by `decode(skip_special_tokens=True)`).
    """
    from tokenizers import Tokenizer, decoders, models
    from transformers import PreTrainedTokenizerFast

    words = sorted({w for text in corpus for w in re.findall(r"\s?[A-Za-z']+|\s?\d+|\s?[!-/:-@\[-`{-~]", text)})
    pieces = [(t, 0.0) for t in SPECIALS] + [(c, -10.0) for c in CHARS]
    pieces += [(w, -1.0) for w in words if len(w) > 1] + [(c, -10.0) for c in ACTION_CHARS]
    tok = Tokenizer(models.Unigram(pieces, unk_id=0, byte_fallback=False))
    tok.decoder = decoders.Fuse()
    ht = PreTrainedTokenizerFast(
        tokenizer_object=tok, unk_token="<unk>", bos_token="<s>", eos_token="</s>", pad_token="<pad>"
    )
    ht.add_special_tokens({"additional_special_tokens": ["<image>"]})
    if extra_tokens:
        ht.add_tokens(extra_tokens)
    return ht


CHAT_TEMPLATE = (
    "{% for m in messages %}USER: {% for c in m['content'] %}{% if c['type'] == 'image' %}<image>"
    "{% else %}{{ c['text'] }}{% endif %}{% endfor %} {% endfor %}{% if add_generation_prompt %}ASSISTANT:{% endif %}"
)


def tiny_llava(tokenizer: Any, decoder: str = "llama", hidden: int = 64, seed: int = 0) -> tuple[Any, Any]:
    """(model, processor): a 2-layer LLaVA with a Llama or Qwen2 decoder and its processor."""
    import torch
    from transformers import (
        CLIPVisionConfig,
        LlamaConfig,
        LlavaConfig,
        LlavaForConditionalGeneration,
        LlavaProcessor,
        Qwen2Config,
    )
    from transformers.models.clip.image_processing_pil_clip import CLIPImageProcessorPil

    vc = CLIPVisionConfig(
        hidden_size=32, intermediate_size=64, num_hidden_layers=1, num_attention_heads=2,
        image_size=IMAGE_SIZE, patch_size=16, projection_dim=32,
    )
    text_cls = LlamaConfig if decoder == "llama" else Qwen2Config
    tc = text_cls(
        vocab_size=len(tokenizer), hidden_size=hidden, intermediate_size=2 * hidden, num_hidden_layers=2,
        num_attention_heads=4, num_key_value_heads=4, max_position_embeddings=2048,
        bos_token_id=1, eos_token_id=2, pad_token_id=3,
    )
    cfg = LlavaConfig(
        vision_config=vc, text_config=tc, image_token_index=tokenizer.convert_tokens_to_ids("<image>"),
        vision_feature_layer=-1, vision_feature_select_strategy="default",
    )
    torch.manual_seed(seed)
    model = LlavaForConditionalGeneration(cfg).eval()
    model.generation_config.eos_token_id = 2
    model.generation_config.pad_token_id = 3
    ip = CLIPImageProcessorPil(
        size={"shortest_edge": IMAGE_SIZE}, crop_size={"height": IMAGE_SIZE, "width": IMAGE_SIZE}
    )
    proc = LlavaProcessor(
        image_processor=ip, tokenizer=tokenizer, patch_size=16, vision_feature_select_strategy="default",
        num_additional_image_tokens=1, chat_template=CHAT_TEMPLATE,
    )
    return model, proc


def overfit(model: Any, processor: Any, pairs: list[tuple[str, str]], image: np.ndarray, steps: int = 400) -> float:
    """Trains `model` to answer each (prompt, answer) pair (with `image`) then stop; returns the loss."""
    import torch
    from PIL import Image

    tok = processor.tokenizer
    rows, labels = [], []
    for prompt, answer in pairs:
        p = processor(text=prompt, images=Image.fromarray(image), return_tensors="pt")["input_ids"][0].tolist()
        a = [*tok(answer, add_special_tokens=False).input_ids, tok.eos_token_id]
        rows.append(p + a)
        labels.append([-100] * len(p) + a)
    width = max(map(len, rows))
    ids = torch.tensor([r + [tok.pad_token_id] * (width - len(r)) for r in rows])
    lab = torch.tensor([r + [-100] * (width - len(r)) for r in labels])
    mask = torch.tensor([[1] * len(r) + [0] * (width - len(r)) for r in rows])
    pixels = processor(text="<image>", images=Image.fromarray(image), return_tensors="pt")["pixel_values"]
    pixels = pixels.repeat(len(rows), 1, 1, 1)
    opt = torch.optim.Adam(model.parameters(), lr=1e-2)
    model.train()
    loss = torch.tensor(0.0)
    for _ in range(steps):
        opt.zero_grad()
        loss = model(input_ids=ids, attention_mask=mask, pixel_values=pixels, labels=lab).loss
        loss.backward()
        opt.step()
        if loss.item() < 0.02:  # enough for greedy decoding to reproduce every answer
            break
    model.eval()
    return float(loss.item())


def save(model: Any, processor: Any, path: Path, norm_stats: dict | None = None) -> Path:
    """Writes the checkpoint folder (config.json carries `norm_stats`, as OpenVLA's does)."""
    if norm_stats is not None:
        model.config.norm_stats = norm_stats
    model.save_pretrained(path)
    processor.save_pretrained(path)
    return path


def scene_image(seed: int = 0, size: int = 64) -> np.ndarray:
    """A fixed random RGB image (upright HxWx3 uint8)."""
    return np.random.default_rng(seed).integers(0, 256, size=(size, size, 3), dtype=np.uint8)
