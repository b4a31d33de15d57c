"""The `transformers` engine: any `AutoModelForImageTextToText` + processor, in-process.

Yes/no scoring reads the next-token distribution after the assistant prompt. Batches are
left-padded; when the conversations of a batch share a prefix (the verifier's system prompt,
observation and history), the prefix is encoded once and its KV cache reused for every
candidate (`prefix_cache=True`, Qwen2-VL-family models; see `hf_forward`).
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

from etts.backends.base import (
    NO_TOKENS,
    YES_TOKENS,
    BackendError,
    Conversation,
    VLMBackend,
    YesNo,
    check_conversation,
    yes_no_from_masses,
)
from etts.backends.hf_forward import (
    Encoded,
    GenericEncoder,
    QwenEncoder,
    _last_hidden_plain,
    last_hidden_generic,
    last_hidden_prefix,
    shared_prefix_length,
)

_DTYPES = {"float32": torch.float32, "bfloat16": torch.bfloat16, "float16": torch.float16}


def answer_token_ids(tokenizer: Any, words: Sequence[str]) -> list[int]:
    """Ids of the words that are single tokens; raises when none is."""
    ids = []
    for w in words:
        enc = tokenizer.encode(w, add_special_tokens=False)
        if len(enc) == 1:
            ids.append(int(enc[0]))
    if not ids:
        raise BackendError(f"none of {list(words)} is a single token of this tokenizer: cannot read P(yes)")
    return sorted(set(ids))


def to_hf_messages(conv: Conversation) -> tuple[list[dict[str, Any]], list[np.ndarray]]:
    """Chat-template messages with `{"type": "image"}` slots, and the images in order."""
    messages, images = [], []
    for msg in check_conversation(conv):
        content: list[dict[str, Any]] = []
        for part in msg.content:
            if isinstance(part, str):
                content.append({"type": "text", "text": part})
            else:
                content.append({"type": "image"})
                images.append(part)
        messages.append({"role": msg.role, "content": content})
    return messages, images


def load_model(spec: str, device: str = "cpu", dtype: str = "auto") -> tuple[Any, Any]:
    """Loads (model, processor) from a folder or hub name, or builds `tiny:<hidden>` offline.

    `device="auto"` is CUDA when available, else CPU.
    """
    if device == "auto":
        device = "cuda" if torch.cuda.is_available() else "cpu"
    model: Any
    if spec.startswith("tiny:"):
        from etts.models.tiny import build_tiny_vlm

        model, processor = build_tiny_vlm(hidden=int(spec.split(":", 1)[1]))
    else:
        from transformers import AutoModelForImageTextToText

        from etts.models.tiny import load_processor
        from etts.weights import resolve

        spec = resolve(spec)
        want = _DTYPES.get(dtype, torch.bfloat16 if device.startswith("cuda") else torch.float32)
        model = AutoModelForImageTextToText.from_pretrained(spec, dtype=want)
        processor = load_processor(spec)
    return model.to(device).eval(), processor


class TransformersBackend(VLMBackend):
    """In-process engine.

    Args:
        model: an image-text-to-text model (e.g. `Qwen2_5_VLForConditionalGeneration`).
        processor: its processor (chat template, tokenizer, image processor).
        prefix_cache: reuse the KV cache of a shared prefix within a batch.
        max_batch: sequences per forward pass.
        min_prefix: shortest shared prefix (tokens) worth the prefix path.
    """

    name = "transformers"

    def __init__(
        self, model: Any, processor: Any, prefix_cache: bool = True, max_batch: int = 32, min_prefix: int = 16
    ) -> None:
        self.model = model.eval()
        self.processor = processor
        self.tokenizer = getattr(processor, "tokenizer", processor)
        self.prefix_cache = prefix_cache
        self.max_batch = max_batch
        self.min_prefix = min_prefix
        pad = self.tokenizer.pad_token_id
        self.pad_id = int(pad if pad is not None else self.tokenizer.eos_token_id or 0)
        inner = getattr(model, "model", model)
        qwen = hasattr(inner, "get_rope_index") and hasattr(getattr(processor, "image_processor", None), "merge_size")
        self.qwen = qwen
        self.encoder: QwenEncoder | GenericEncoder = (
            QwenEncoder(processor, int(model.config.image_token_id)) if qwen else GenericEncoder(processor)
        )
        self.stats = {"prefix_batches": 0, "plain_batches": 0}

    @functools.cached_property
    def yes_ids(self) -> list[int]:
        """Token ids of "yes"/"Yes" (looked up when first needed: reward models never need them)."""
        return answer_token_ids(self.tokenizer, YES_TOKENS)

    @functools.cached_property
    def no_ids(self) -> list[int]:
        """Token ids of "no"/"No"."""
        return answer_token_ids(self.tokenizer, NO_TOKENS)

    @classmethod
    def from_pretrained(cls, spec: str, device: str = "cpu", dtype: str = "auto", **kwargs: Any) -> TransformersBackend:
        model, processor = load_model(spec, device, dtype)
        return cls(model, processor, **kwargs)

    # ------------------------------------------------------------------------------ encoding

    def render(self, conv: Conversation) -> tuple[str, list[np.ndarray]]:
        """The chat-template text (assistant prompt appended) and its images."""
        messages, images = to_hf_messages(conv)
        text = self.processor.apply_chat_template(messages, add_generation_prompt=True, tokenize=False)
        return text, images

    def encode(self, convs: Sequence[Conversation]) -> list[Encoded]:
        """Token ids and image inputs of each conversation (assistant prompt appended)."""
        return self.encoder.encode_batch([self.render(c) for c in convs])

    def _generic_inputs(self, convs: Sequence[Conversation]) -> Any:
        texts, images = zip(*(self.render(c) for c in convs), strict=True)
        flat = [im for ims in images for im in ims]
        inputs = self.processor(
            text=list(texts), images=flat or None, padding=True, padding_side="left", return_tensors="pt"
        )
        return inputs.to(self.model.device)

    # ------------------------------------------------------------------------------- scoring

    def last_hidden(
        self, encs: list[Encoded], use_prefix: bool | None = None, grad: bool = False, vision_cache: dict | None = None
    ) -> torch.Tensor:
        """Final hidden state at each sequence's last token, (B, H).

        Without `grad`: the shared-prefix path when possible (Qwen2-VL family), else plain batches
        of `max_batch`. With `grad`: one plain batch with autograd (training); `vision_cache`
        reuses a frozen vision tower's features.
        """
        if grad:
            if self.qwen:
                return _last_hidden_plain(self.model, encs, self.pad_id, vision_cache)
            return last_hidden_generic(self.model, encs, self.pad_id)
        with torch.no_grad():
            use_prefix = self.prefix_cache if use_prefix is None else use_prefix
            p = shared_prefix_length(encs) if self.qwen and use_prefix and len(encs) > 1 else 0
            if p >= self.min_prefix:
                self.stats["prefix_batches"] += 1
                return last_hidden_prefix(self.model, encs, p, self.pad_id, chunk=self.max_batch)
            self.stats["plain_batches"] += 1
            forward = _last_hidden_plain if self.qwen else last_hidden_generic
            step = self.max_batch
            return torch.cat([forward(self.model, encs[i : i + step], self.pad_id) for i in range(0, len(encs), step)])

    @torch.no_grad()
    def next_token_logits(self, convs: Sequence[Conversation], use_prefix: bool | None = None) -> torch.Tensor:
        """Next-token logits after the assistant prompt, (B, V), float32."""
        hidden = self.last_hidden(self.encode(convs), use_prefix)
        return self.model.get_output_embeddings()(hidden).float()

    def score_yes_no(self, convs: Sequence[Conversation], use_prefix: bool | None = None) -> list[YesNo]:
        if not convs:
            return []
        probs = torch.softmax(self.next_token_logits(convs, use_prefix), dim=-1)
        yes = probs[:, self.yes_ids].sum(-1).tolist()
        no = probs[:, self.no_ids].sum(-1).tolist()
        return [yes_no_from_masses(y, n) for y, n in zip(yes, no, strict=True)]

    # ---------------------------------------------------------------------------- generation

    def _gen_inputs(self, convs: Sequence[Conversation]) -> dict[str, Any]:
        if not self.qwen:
            return dict(self._generic_inputs(convs))
        encs = self.encode(convs)
        width = max(len(e.ids) for e in encs)
        ids = torch.full((len(encs), width), self.pad_id, dtype=torch.long)
        mask = torch.zeros_like(ids)
        for b, e in enumerate(encs):
            ids[b, width - len(e.ids) :] = torch.tensor(e.ids)
            mask[b, width - len(e.ids) :] = 1
        out: dict[str, Any] = {"input_ids": ids, "attention_mask": mask}
        out["mm_token_type_ids"] = (ids == self.model.config.image_token_id).int()
        images = [im for e in encs for im in e.images]
        if images:
            out["pixel_values"] = torch.cat([p for p, _ in images]).to(next(self.model.parameters()).dtype)
            out["image_grid_thw"] = torch.stack([g for _, g in images])
        return {k: v.to(self.model.device) for k, v in out.items()}

    @torch.no_grad()
    def generate_ids(
        self, convs: Sequence[Conversation], max_new_tokens: int = 64, temperature: float = 0.0, seed: int = 0
    ) -> tuple[torch.Tensor, Any]:
        """Raw `generate` output (new token ids (B, T), per-step raw logits)."""
        inputs = self._gen_inputs(convs)
        sample = temperature > 0
        kwargs: dict[str, Any] = {"do_sample": sample, "max_new_tokens": max_new_tokens}
        if sample:
            kwargs.update(temperature=temperature, top_k=0, top_p=1.0)
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            out = self.model.generate(
                **inputs, **kwargs, pad_token_id=self.pad_id, return_dict_in_generate=True, output_logits=True
            )
        return out.sequences[:, inputs["input_ids"].shape[1] :], out.logits

    def generate(
        self, convs: Sequence[Conversation], max_new_tokens: int = 64, temperature: float = 0.0, seed: int = 0
    ) -> list[str]:
        if not convs:
            return []
        new, _ = self.generate_ids(convs, max_new_tokens, temperature, seed)
        return [str(t) for t in self.tokenizer.batch_decode(new, skip_special_tokens=True)]
