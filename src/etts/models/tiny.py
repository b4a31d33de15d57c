"""Tiny random-initialised Qwen2.5-VL-class models, built offline.

`build_tiny_vlm(hidden=64)` returns a real `Qwen2_5_VLForConditionalGeneration` (vision tower,
M-RoPE, chat template) and a processor made of a hand-built byte-level BPE tokenizer carrying
the Qwen special tokens and the PIL (torchvision-free) Qwen2-VL image processor. `save_tiny` /
`load_tiny` use the standard HF folder layout (`config.json`, `model.safetensors`,
`tokenizer.json`, `processor_config.json`...), so every engine that loads a model folder loads
these too.

Why a processor subclass: in transformers 5 `Qwen2_5_VLProcessor` requires a video processor,
and every video processor needs torchvision, which this project does not install. The subclass
drops the video slot and otherwise behaves like the stock processor.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch
from tokenizers import Tokenizer, decoders, models, pre_tokenizers, trainers
from transformers import (
    PreTrainedTokenizerFast,
    Qwen2_5_VLConfig,
    Qwen2_5_VLForConditionalGeneration,
    Qwen2_5_VLProcessor,
    Qwen2VLImageProcessorPil,
)

QWEN_SPECIAL_TOKENS = (
    "<|endoftext|>",
    "<|im_start|>",
    "<|im_end|>",
    "<|object_ref_start|>",
    "<|object_ref_end|>",
    "<|box_start|>",
    "<|box_end|>",
    "<|quad_start|>",
    "<|quad_end|>",
    "<|vision_start|>",
    "<|vision_end|>",
    "<|vision_pad|>",
    "<|image_pad|>",
    "<|video_pad|>",
)

# Qwen2.5-VL's chat layout: a default system turn, images as vision_start/pad/end.
CHAT_TEMPLATE = (
    "{% if messages[0]['role'] != 'system' %}"
    "<|im_start|>system\nYou are a helpful assistant.<|im_end|>\n"
    "{% endif %}"
    "{% for m in messages %}"
    "<|im_start|>{{ m['role'] }}\n"
    "{% if m['content'] is string %}{{ m['content'] }}"
    "{% else %}{% for c in m['content'] %}"
    "{% if c['type'] == 'image' %}<|vision_start|><|image_pad|><|vision_end|>"
    "{% elif c['type'] == 'text' %}{{ c['text'] }}{% endif %}"
    "{% endfor %}{% endif %}"
    "<|im_end|>\n"
    "{% endfor %}"
    "{% if add_generation_prompt %}<|im_start|>assistant\n{% endif %}"
)

_CORPUS_WORDS = (
    "yes Yes no No yes. no. YES NO the a an of to in on and is it robot gripper arm end effector "
    "pick up place put open close drawer bowl plate mug cup bottle box basket cabinet stove top "
    "left right front back above below near far move lift lower rotate grasp release object table "
    "task plan subtask reasoning visible objects gripper position action feedback score reward "
    "expert supervisor observation history step current previous trajectory point points trace "
    "should first then next finally because toward away from with without red blue green black "
    "white yellow ketchup butter milk cheese soup sauce cream salad orange juice alphabet tomato "
    "0 1 2 3 4 5 6 7 8 9 10 64 128 255 256 [ ] , : ; . ? ! ( ) - + = \" ' * / # < > _"
)


def _corpus(extra: Sequence[str] = ()) -> list[str]:
    from etts.reasoning import prompts  # the prompts are the text this model will see most

    texts = [_CORPUS_WORDS] * 40 + ["yes", "Yes", "no", "No"] * 200  # answers start a turn: no space
    texts += [v for k, v in vars(prompts).items() if k.isupper() and isinstance(v, str)] * 4
    return texts + list(extra)


def build_tiny_tokenizer(vocab_size: int = 1024, corpus: Sequence[str] = ()) -> PreTrainedTokenizerFast:
    """A byte-level BPE tokenizer with the Qwen special tokens, trained on a built-in corpus.

    Deterministic: the same call gives the same vocabulary. "yes", "Yes", "no" and "No" are
    single tokens, as they are in real Qwen tokenizers. `corpus` adds texts of the domain (a
    trainer passes its training reasoning, so that object names, field headers and pixel
    coordinates become single tokens and prompts get several times shorter).
    """
    tok = Tokenizer(models.BPE())
    tok.pre_tokenizer = pre_tokenizers.ByteLevel(add_prefix_space=False)
    tok.decoder = decoders.ByteLevel()
    trainer = trainers.BpeTrainer(
        vocab_size=vocab_size,
        special_tokens=list(QWEN_SPECIAL_TOKENS),
        initial_alphabet=pre_tokenizers.ByteLevel.alphabet(),
        show_progress=False,
    )
    tok.train_from_iterator(_corpus(corpus), trainer)
    fast = PreTrainedTokenizerFast(
        tokenizer_object=tok,
        eos_token="<|im_end|>",
        pad_token="<|endoftext|>",
        padding_side="left",
        chat_template=CHAT_TEMPLATE,
        clean_up_tokenization_spaces=False,
    )
    for word in ("yes", "Yes", "no", "No"):
        ids = fast.encode(word, add_special_tokens=False)
        if len(ids) != 1:  # pragma: no cover - guards the corpus above
            raise RuntimeError(f"tiny tokenizer split {word!r} into {ids}")
    return fast


class TinyQwenVLProcessor(Qwen2_5_VLProcessor):
    """`Qwen2_5_VLProcessor` without the video slot (which needs torchvision)."""

    def __init__(self, image_processor: Any = None, tokenizer: Any = None, chat_template: Any = None, **kwargs: Any):
        super().__init__(image_processor=image_processor, tokenizer=tokenizer, chat_template=chat_template, **kwargs)


def build_tiny_processor(
    max_pixels: int = 112 * 112, vocab_size: int = 1024, corpus: Sequence[str] = ()
) -> TinyQwenVLProcessor:
    """The processor: tiny tokenizer + PIL Qwen2-VL image processor (patch 14, merge 2).

    Args:
        max_pixels: images are resized to at most this many pixels (112x112 -> 16 image tokens).
        vocab_size: BPE vocabulary size.
        corpus: domain texts the tokenizer is also trained on (`build_tiny_tokenizer`).
    """
    image_processor = Qwen2VLImageProcessorPil(min_pixels=56 * 56, max_pixels=max_pixels)
    tokenizer = build_tiny_tokenizer(vocab_size, corpus)
    return TinyQwenVLProcessor(image_processor=image_processor, tokenizer=tokenizer, chat_template=CHAT_TEMPLATE)


def tiny_config(tokenizer: PreTrainedTokenizerFast, hidden: int = 64, layers: int = 2, extra_vocab: int = 256) -> Qwen2_5_VLConfig:
    """A Qwen2.5-VL config with `hidden` text width (32-256), `layers` text and vision blocks.

    The embedding has `extra_vocab` rows past the tokenizer (like real Qwen's padded vocabulary):
    the reward model uses the last 256 ids as action-bin tokens.
    """
    if hidden % 16 != 0 or not 16 <= hidden <= 1024:
        raise ValueError(f"hidden must be a multiple of 16 in [16, 1024], got {hidden}")
    heads = max(2, hidden // 32)
    head_dim = hidden // heads
    # M-RoPE splits head_dim/2 frequencies into (temporal, height, width) sections.
    half = head_dim // 2
    section = [half - 2 * (half // 3), half // 3, half // 3]
    ids = {t: int(tokenizer.convert_tokens_to_ids(t)) for t in QWEN_SPECIAL_TOKENS}  # type: ignore[arg-type]
    text = {
        "hidden_size": hidden,
        "intermediate_size": 2 * hidden,
        "num_hidden_layers": layers,
        "num_attention_heads": heads,
        "num_key_value_heads": max(1, heads // 2),
        "vocab_size": len(tokenizer) + extra_vocab,
        "max_position_embeddings": 4096,
        "rope_scaling": {"type": "mrope", "mrope_section": section},
        "rope_parameters": {"rope_type": "default", "rope_theta": 10000.0, "mrope_section": section},
        "bos_token_id": ids["<|endoftext|>"],
        "eos_token_id": ids["<|im_end|>"],
        "pad_token_id": ids["<|endoftext|>"],
        "tie_word_embeddings": True,
    }
    vision = {
        "depth": layers,
        "hidden_size": 32,
        "intermediate_size": 64,
        "num_heads": 2,
        "out_hidden_size": hidden,
        "patch_size": 14,
        "spatial_merge_size": 2,
        "temporal_patch_size": 2,
        "window_size": 56,
        "fullatt_block_indexes": [layers - 1],
    }
    return Qwen2_5_VLConfig(
        text_config=text,
        vision_config=vision,
        image_token_id=ids["<|image_pad|>"],
        video_token_id=ids["<|video_pad|>"],
        vision_start_token_id=ids["<|vision_start|>"],
        vision_end_token_id=ids["<|vision_end|>"],
        tie_word_embeddings=True,
    )


def build_tiny_vlm(
    hidden: int = 64, layers: int = 2, seed: int = 0, max_pixels: int = 112 * 112,
    vocab_size: int = 1024, corpus: Sequence[str] = (),
) -> tuple[Qwen2_5_VLForConditionalGeneration, TinyQwenVLProcessor]:
    """Builds a random-initialised tiny Qwen2.5-VL and its processor (offline, deterministic).

    Args:
        hidden: text hidden size (32-256 in tests and benchmarks).
        layers: decoder and vision blocks.
        seed: torch seed for the initial weights.
        max_pixels: image budget of the processor.
        vocab_size: BPE vocabulary size.
        corpus: domain texts for the tokenizer (`build_tiny_tokenizer`).
    """
    processor = build_tiny_processor(max_pixels=max_pixels, vocab_size=vocab_size, corpus=corpus)
    config = tiny_config(processor.tokenizer, hidden=hidden, layers=layers)
    gen = torch.random.fork_rng(devices=[])
    with gen:
        torch.manual_seed(seed)
        model = Qwen2_5_VLForConditionalGeneration(config)
    text_cfg: Any = config.text_config
    model.generation_config.pad_token_id = text_cfg.pad_token_id
    model.generation_config.eos_token_id = text_cfg.eos_token_id
    return model.eval(), processor


def save_tiny(model: Any, processor: Any, path: str | Path) -> Path:
    """Saves any model and processor in the standard HF folder layout; returns the folder."""
    from transformers.utils import logging as hf_logging

    out = Path(path)
    out.mkdir(parents=True, exist_ok=True)
    bars = hf_logging.is_progress_bar_enabled()
    hf_logging.disable_progress_bar()
    try:
        model.save_pretrained(out)
        processor.save_pretrained(out)
    finally:
        if bars:
            hf_logging.enable_progress_bar()
    if isinstance(processor, TinyQwenVLProcessor):  # marks the folder for `load_processor`
        meta = {"factory": "etts.models.tiny", "processor_class": type(processor).__name__}
        (out / "etts_tiny.json").write_text(json.dumps(meta, indent=2))
    return out


def is_tiny_folder(path: str | Path) -> bool:
    """True when `path` was written by `save_tiny`."""
    return (Path(path) / "etts_tiny.json").is_file()


def load_processor(path: str | Path) -> Any:
    """Loads a processor from a folder: ours for tiny folders, else `AutoProcessor`.

    Qwen2-VL-family folders fall back to `TinyQwenVLProcessor` (no video support) when the stock
    processor cannot be built because torchvision is missing.
    """
    if is_tiny_folder(path):
        return TinyQwenVLProcessor.from_pretrained(str(path))
    from transformers import AutoProcessor

    try:
        return AutoProcessor.from_pretrained(str(path))
    except (ImportError, AttributeError, ValueError, TypeError):
        cfg = json.loads((Path(path) / "config.json").read_text()) if (Path(path) / "config.json").is_file() else {}
        if cfg.get("model_type") in ("qwen2_vl", "qwen2_5_vl"):
            return TinyQwenVLProcessor.from_pretrained(str(path))
        raise


def load_tiny(path: str | Path, dtype: torch.dtype = torch.float32) -> tuple[Any, Any]:
    """Loads a folder written by `save_tiny` (or any Qwen2.5-VL folder) -> (model, processor)."""
    model = Qwen2_5_VLForConditionalGeneration.from_pretrained(str(path), dtype=dtype)
    return model.eval(), load_processor(path)
