"""Tiny random-initialised VLMs of real transformers classes, built offline, for adapter tests.

The reasoning VLAs' own classes are remote code (OpenVLA/E-CoT's `OpenVLAForActionPrediction`,
MolmoAct's `MolmoActForActionReasoning`) that cannot be downloaded here. The nearest real thing is
LLaVA (`LlavaForConditionalGeneration`: a CLIP vision tower, a projector and a Llama or Qwen2
decoder — the Prismatic/OpenVLA and Molmo layout), with a hand-built character tokenizer whose
last 256 base-vocabulary entries are action tokens (OpenVLA's convention), saved in the standard
folder layout and loaded back through `AutoModelForImageTextToText` / `AutoProcessor` exactly as a
real checkpoint is. `overfit` teaches one (prompt, image) -> answer mapping in a few hundred steps,
so generation emits well-formed reasoning and the whole parse/decode path can be checked end to end.
"""

from __future__ import annotations

import string
from pathlib import Path
from typing import Any

import numpy as np

N_BINS = 256
SPECIALS = ["<unk>", "<s>", "</s>", "<pad>"]
CHARS = [*string.printable[:95], "\n"]
ACTION_CHARS = [chr(0x100 + i) for i in range(N_BINS)]
IMAGE_SIZE = 32


def char_tokenizer(extra_tokens: list[str] | None = None) -> Any:
    """A character-level fast tokenizer; the last 256 base-vocab ids are action tokens."""
    from tokenizers import Tokenizer, decoders, models
    from transformers import PreTrainedTokenizerFast

    vocab = {t: i for i, t in enumerate(SPECIALS + CHARS + ACTION_CHARS)}
    tok = Tokenizer(models.BPE(vocab=vocab, merges=[], unk_token="<unk>"))
    tok.decoder = decoders.Fuse()
    ht = PreTrainedTokenizerFast(
        tokenizer_object=tok, unk_token="<unk>", bos_token="<s>", eos_token="</s>", pad_token="<pad>"
    )
    ht.add_special_tokens({"additional_special_tokens": ["<image>"]})
    if extra_tokens:
        ht.add_tokens(extra_tokens)  # non-special, like MolmoAct's depth tokens: kept by decode
    return ht


CHAT_TEMPLATE = (
    "{% for m in messages %}USER: {% for c in m['content'] %}{% if c['type'] == 'image' %}<image>"
    "{% else %}{{ c['text'] }}{% endif %}{% endfor %} {% endfor %}{% if add_generation_prompt %}ASSISTANT:{% endif %}"
)


def tiny_llava(tokenizer: Any, decoder: str = "llama", hidden: int = 64, seed: int = 0) -> tuple[Any, Any]:
    """(model, processor): a 2-layer LLaVA with a Llama or Qwen2 decoder and its processor."""
    import torch
    from transformers import CLIPVisionConfig, LlamaConfig, LlavaConfig, LlavaForConditionalGeneration, Qwen2Config
    from transformers import LlavaProcessor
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


def overfit(model: Any, processor: Any, prompt: str, answer: str, image: np.ndarray, steps: int = 300) -> float:
    """Trains `model` to continue `prompt` (with `image`) with `answer` + EOS; returns the final loss."""
    import torch
    from PIL import Image

    tok = processor.tokenizer
    enc = processor(text=prompt, images=Image.fromarray(image), return_tensors="pt")
    target = torch.tensor([tok(answer, add_special_tokens=False).input_ids + [tok.eos_token_id]])
    ids = torch.cat([enc["input_ids"], target], dim=1)
    labels = ids.clone()
    labels[:, : enc["input_ids"].shape[1]] = -100
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    model.train()
    loss = torch.tensor(0.0)
    for _ in range(steps):
        opt.zero_grad()
        loss = model(input_ids=ids, pixel_values=enc["pixel_values"], labels=labels).loss
        loss.backward()
        opt.step()
        if loss.item() < 1e-3:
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
