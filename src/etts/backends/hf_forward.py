"""Encoding and forward passes for transformers VLMs: plain left-padded batches and the
shared-prefix KV cache.

The prefix path: when a batch of sequences shares a token prefix (system prompt, images,
instruction, history), the prefix is encoded once (vision tower included), its KV cache is
repeated across the batch, and only the differing suffixes are run. Positions come from the
model's own `get_rope_index` on each full sequence (M-RoPE for Qwen2-VL-family models), so
the result equals the plain batch up to float rounding. Suffixes may hold images of their own
(a visual prompt drawn per candidate).

Supported for models exposing `get_rope_index` with a Qwen2-VL-style processor (`merge_size`,
`image_grid_thw`); other models use the plain path only.
"""

from __future__ import annotations

import copy
import hashlib
import inspect
from collections import OrderedDict
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch


@dataclass
class Encoded:
    """One tokenised sequence with its images.

    Attributes:
        ids: token ids, image placeholders expanded.
        images: (pixel_values, grid_thw) per image, in order.
        keys: a content hash per image.
        spans: (start, end) token span of each image's placeholder run.
    """

    ids: list[int]
    images: list[tuple[torch.Tensor, torch.Tensor]]
    keys: list[bytes]
    spans: list[tuple[int, int]]


def image_key(image: np.ndarray) -> bytes:
    """A content hash of an image (shape included)."""
    h = hashlib.blake2b(digest_size=16)
    h.update(str(image.shape).encode())
    h.update(np.ascontiguousarray(image).tobytes())
    return h.digest()


class QwenEncoder:
    """Tokenises rendered chat text with images for a Qwen2-VL-family processor.

    Expands each `<|image_pad|>` to grid_t*grid_h*grid_w / merge^2 tokens, like the stock
    processor, but caches each distinct image's pixel values so a batch sharing one
    observation preprocesses it once.
    """

    def __init__(self, processor: Any, image_token_id: int, cache_size: int = 64) -> None:
        self.processor = processor
        self.tokenizer = processor.tokenizer
        self.image_processor = processor.image_processor
        self.merge = int(self.image_processor.merge_size)
        self.image_token = getattr(processor, "image_token", "<|image_pad|>")
        self.image_token_id = image_token_id
        self._cache: OrderedDict[bytes, tuple[torch.Tensor, torch.Tensor]] = OrderedDict()
        self._text_cache: OrderedDict[str, list[int]] = OrderedDict()
        self._cache_size = cache_size

    def _pixels(self, image: np.ndarray, key: bytes) -> tuple[torch.Tensor, torch.Tensor]:
        if key in self._cache:
            self._cache.move_to_end(key)
            return self._cache[key]
        out = self.image_processor(images=[image], return_tensors="pt")
        item = (out["pixel_values"], out["image_grid_thw"][0])
        self._cache[key] = item
        if len(self._cache) > self._cache_size:
            self._cache.popitem(last=False)
        return item

    def _tokens(self, piece: str) -> list[int]:
        # Pieces are delimited by the image special token, so tokenising them one by one gives
        # the same ids as the whole text; shared pieces (system prompt, history) hit the cache.
        ids = self._text_cache.get(piece)
        if ids is None:
            ids = list(self.tokenizer(piece, add_special_tokens=False)["input_ids"])
            self._text_cache[piece] = ids
            if len(self._text_cache) > 4 * self._cache_size:
                self._text_cache.popitem(last=False)
        return ids

    def encode(self, text: str, images: list[np.ndarray], keys: list[bytes] | None = None) -> Encoded:
        """Token ids (image placeholders expanded) and per-image pixels of one rendered prompt."""
        pieces = text.split(self.image_token)
        if len(pieces) - 1 != len(images):
            raise ValueError(f"prompt has {len(pieces) - 1} image slots but {len(images)} images")
        keys = keys if keys is not None else [image_key(im) for im in images]
        pix = [self._pixels(im, k) for im, k in zip(images, keys, strict=True)]
        ids = list(self._tokens(pieces[0]))
        spans = []
        for (_, grid), piece in zip(pix, pieces[1:], strict=True):
            n = int(grid.prod()) // self.merge**2
            spans.append((len(ids), len(ids) + n))
            ids += [self.image_token_id] * n
            ids += self._tokens(piece)
        return Encoded(ids, pix, keys, spans)

    def encode_batch(self, items: list[tuple[str, list[np.ndarray]]]) -> list[Encoded]:
        """`encode` for several prompts; an image object shared between them is hashed once."""
        memo: dict[int, bytes] = {}
        out = []
        for text, images in items:
            for im in images:
                if id(im) not in memo:
                    memo[id(im)] = image_key(im)
            out.append(self.encode(text, images, [memo[id(im)] for im in images]))
        return out


def _inner(model: Any) -> Any:
    """The model without its LM head (hidden states out)."""
    return getattr(model, "model", model)


def _cache_kw(module: Any) -> str:
    return "cache" if "cache" in inspect.signature(module.forward).parameters else "past_key_values"


def _positions(model: Any, enc: Encoded, device: torch.device) -> torch.Tensor:
    """(3, 1, L) M-RoPE positions of one full sequence."""
    ids = torch.tensor([enc.ids], device=device)
    if not enc.images:
        return torch.arange(len(enc.ids), device=device).view(1, 1, -1).expand(3, 1, -1)
    inner = _inner(model)
    kwargs: dict[str, Any] = {
        "input_ids": ids,
        "image_grid_thw": torch.stack([g for _, g in enc.images]).to(device),
        "attention_mask": torch.ones_like(ids),
        "mm_token_type_ids": (ids == inner.config.image_token_id).int(),
    }
    params = inspect.signature(inner.get_rope_index).parameters
    pos, _ = inner.get_rope_index(**{k: v for k, v in kwargs.items() if k in params})
    return pos


def _vision_kwargs(images: list[tuple[torch.Tensor, torch.Tensor]], device: torch.device, dtype: torch.dtype) -> dict:
    if not images:
        return {}
    return {
        "pixel_values": torch.cat([p for p, _ in images]).to(device, dtype),
        "image_grid_thw": torch.stack([g for _, g in images]).to(device),
    }


def _model_dtype(model: Any) -> torch.dtype:
    return next(model.parameters()).dtype


def image_features(model: Any, pixels: torch.Tensor, grid: torch.Tensor) -> torch.Tensor:
    """Vision-tower output of one image, (tokens, hidden)."""
    out = _inner(model).get_image_features(pixels.to(model.device, _model_dtype(model)), grid[None].to(model.device))
    feats = out if isinstance(out, torch.Tensor) else getattr(out, "pooler_output", out)
    return feats if isinstance(feats, torch.Tensor) else torch.cat(list(feats))


def _embed_with_cached_vision(model: Any, ids: torch.Tensor, encs: list[Encoded], cache: dict) -> torch.Tensor:
    inner = _inner(model)
    embeds = inner.get_input_embeddings()(ids)
    feats = []
    for e in encs:
        for (pix, grid), key in zip(e.images, e.keys, strict=True):
            if key not in cache:
                with torch.no_grad():
                    cache[key] = image_features(model, pix, grid)
            feats.append(cache[key])
    if feats:
        mask = (ids == inner.config.image_token_id).unsqueeze(-1).expand_as(embeds)
        embeds = embeds.masked_scatter(mask, torch.cat(feats).to(embeds.dtype))
    return embeds


def _last_hidden_plain(model: Any, encs: list[Encoded], pad_id: int, vision_cache: dict | None = None) -> torch.Tensor:
    """Plain left-padded forward; `vision_cache` (key -> features) reuses a frozen vision tower's
    outputs across calls (training with a frozen tower)."""
    return hidden_states_plain(model, encs, pad_id, vision_cache)[0][:, -1]


def hidden_states_plain(
    model: Any, encs: list[Encoded], pad_id: int, vision_cache: dict | None = None
) -> tuple[torch.Tensor, torch.Tensor]:
    """Final hidden states at every position of one left-padded batch -> ((B, T, H), ids (B, T)).

    Padding sits on the left, so every sequence ends at position T-1; `ids` holds `pad_id` on
    the padding (training losses over the whole sequence mask it out)."""
    device, dtype = model.device, _model_dtype(model)
    width = max(len(e.ids) for e in encs)
    ids = torch.full((len(encs), width), pad_id, dtype=torch.long)
    mask = torch.zeros((len(encs), width), dtype=torch.long)
    pos = torch.zeros((3, len(encs), width), dtype=torch.long)
    for b, e in enumerate(encs):
        n = len(e.ids)
        ids[b, width - n :] = torch.tensor(e.ids)
        mask[b, width - n :] = 1
        pos[:, b, width - n :] = _positions(model, e, torch.device("cpu"))[:, 0]
    images = [im for e in encs for im in e.images]
    inner = _inner(model)
    if vision_cache is not None:
        out = inner(
            inputs_embeds=_embed_with_cached_vision(model, ids.to(device), encs, vision_cache),
            attention_mask=mask.to(device),
            position_ids=pos.to(device),
            use_cache=False,
        )
        return out.last_hidden_state, ids
    out = inner(
        input_ids=ids.to(device),
        attention_mask=mask.to(device),
        position_ids=pos.to(device),
        mm_token_type_ids=(ids == inner.config.image_token_id).int().to(device),
        use_cache=False,
        **_vision_kwargs(images, device, dtype),
    )
    return out.last_hidden_state, ids


def shared_prefix_length(encs: list[Encoded]) -> int:
    """Longest common token prefix that holds only identical, whole images, and leaves every
    sequence at least one suffix token."""
    first = encs[0].ids
    p = min(len(e.ids) for e in encs) - 1
    for e in encs[1:]:
        q = 0
        while q < p and e.ids[q] == first[q]:
            q += 1
        p = q
    for k, (start, end) in enumerate(encs[0].spans):
        if start >= p:
            break
        same = all(len(e.keys) > k and e.keys[k] == encs[0].keys[k] for e in encs)
        if end > p or not same:
            return max(0, start - 1)  # cut before this image's vision_start
    return max(0, p)


@torch.no_grad()
def last_hidden_prefix(model: Any, encs: list[Encoded], prefix_len: int, pad_id: int, chunk: int = 64) -> torch.Tensor:
    """Like `_last_hidden_plain`, encoding the first `prefix_len` shared tokens once."""
    device, dtype = model.device, _model_dtype(model)
    inner = _inner(model)
    kw = _cache_kw(inner)
    p = prefix_len
    n_pre = sum(1 for s, _ in encs[0].spans if s < p)
    pre_pos = _positions(model, Encoded(encs[0].ids[:p], encs[0].images[:n_pre], [], []), torch.device("cpu"))
    start = int(pre_pos.max()) + 1 if p else 0
    # Text after the prefix continues at max(prefix positions) + 1 on all three M-RoPE axes;
    # only suffixes with images of their own need the model's rope index.
    full_pos = [
        _positions(model, e, torch.device("cpu"))
        if len(e.images) > n_pre
        else torch.cat([pre_pos, (start + torch.arange(len(e.ids) - p)).view(1, 1, -1).expand(3, 1, -1)], dim=2)
        for e in encs
    ]
    pre_ids = torch.tensor([encs[0].ids[:p]])
    out = inner(
        input_ids=pre_ids.to(device),
        attention_mask=torch.ones_like(pre_ids).to(device),
        position_ids=pre_pos.to(device),
        mm_token_type_ids=(pre_ids == inner.config.image_token_id).int().to(device),
        use_cache=True,
        **_vision_kwargs(encs[0].images[:n_pre], device, dtype),
    )
    prefix_cache = getattr(out, "cache", None) or out.past_key_values
    rows = []
    for lo in range(0, len(encs), chunk):
        part = list(range(lo, min(lo + chunk, len(encs))))
        width = max(len(encs[i].ids) - p for i in part)
        ids = torch.full((len(part), width), pad_id, dtype=torch.long)
        mask = torch.zeros((len(part), p + width), dtype=torch.long)
        mask[:, :p] = 1
        pos = torch.zeros((3, len(part), width), dtype=torch.long)
        for b, i in enumerate(part):
            n = len(encs[i].ids) - p
            ids[b, :n] = torch.tensor(encs[i].ids[p:])
            mask[b, p : p + n] = 1
            pos[:, b, :n] = full_pos[i][:, 0, p:]
            pos[:, b, n:] = pos[:, b, n - 1 : n]  # right padding: never attended by real tokens
        cache = copy.deepcopy(prefix_cache)
        cache.batch_repeat_interleave(len(part))
        images = [im for i in part for im in encs[i].images[n_pre:]]
        res = inner(
            input_ids=ids.to(device),
            attention_mask=mask.to(device),
            position_ids=pos.to(device),
            mm_token_type_ids=(ids == inner.config.image_token_id).int().to(device),
            use_cache=True,
            **{kw: cache},
            **_vision_kwargs(images, device, dtype),
        )
        last = torch.tensor([len(encs[i].ids) - p - 1 for i in part], device=device)
        rows.append(res.last_hidden_state[torch.arange(len(part), device=device), last])
    return torch.cat(rows)


class GenericEncoder:
    """Tokenises with the model's own processor (any VLM family; plain batches only)."""

    def __init__(self, processor: Any) -> None:
        self.processor = processor

    def encode_batch(self, items: list[tuple[str, list[np.ndarray]]]) -> list[Encoded]:
        from PIL import Image

        out = []
        for text, images in items:
            pil = [Image.fromarray(im) for im in images]
            enc = self.processor(text=[text], images=pil or None, return_tensors="pt")
            pixels = enc.get("pixel_values")
            per_image = [(pixels[i : i + 1], torch.zeros(0)) for i in range(len(images))] if pixels is not None else []
            out.append(Encoded(enc["input_ids"][0].tolist(), per_image, [image_key(im) for im in images], []))
        return out


def last_hidden_generic(model: Any, encs: list[Encoded], pad_id: int) -> torch.Tensor:
    """Left-padded forward of a non-M-RoPE VLM; positions follow the attention mask."""
    device, dtype = model.device, _model_dtype(model)
    width = max(len(e.ids) for e in encs)
    ids = torch.full((len(encs), width), pad_id, dtype=torch.long)
    mask = torch.zeros((len(encs), width), dtype=torch.long)
    for b, e in enumerate(encs):
        ids[b, width - len(e.ids) :] = torch.tensor(e.ids)
        mask[b, width - len(e.ids) :] = 1
    kwargs: dict[str, Any] = {}
    pixels = [p for e in encs for p, _ in e.images]
    if pixels:
        kwargs["pixel_values"] = torch.cat(pixels).to(device, dtype)
    out = _inner(model)(
        input_ids=ids.to(device),
        attention_mask=mask.to(device),
        position_ids=(mask.cumsum(-1) - 1).clamp(min=0).to(device),
        use_cache=False,
        **kwargs,
    )
    return out.last_hidden_state[:, -1]
