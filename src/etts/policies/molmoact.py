"""`molmoact`: MolmoAct checkpoints through transformers (remote code), with the model's own parsing.

A reasoning trace — depth perception tokens, then the end-effector trace — is sampled with
temperature from MolmoAct's step-by-step prompt (or the paper's MolmoAct feedback prompt). Then N
continuations of that trace are sampled from "...the action that the robot should take is", and
each is parsed into a continuous action by the checkpoint's `parse_action(text, unnorm_key)` (Qwen2
token strings -> ids -> 256 bins -> q01/q99), as molmoact's `run_libero_eval.py` does. Note that
upstream `parse_action` loads the `Qwen/Qwen2-7B` tokenizer from the hub on first use;
`action_parser: builtin` decodes with the checkpoint's own tokenizer instead (same arithmetic).
"""

from __future__ import annotations

import logging
import re
from collections import OrderedDict
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from etts.config import knob
from etts.policies import _hf
from etts.policies.base import PolicyConfig
from etts.reasoning.molmoact import ACTION_PHRASE, MOLMOACT
from etts.registry import POLICIES
from etts.types import Observation, Prompt, Reasoning

log = logging.getLogger(__name__)
ACTION_SENTENCE = f"Based on this information, {ACTION_PHRASE}"
_NUM = re.compile(r"[+-]?(?:\d+(?:\.\d+)?|\.\d+)(?:[eE][+-]?\d+)?$")


@POLICIES.register("molmoact")
@dataclass
class MolmoActConfig(PolicyConfig):
    """A MolmoAct checkpoint.

    Attributes:
        checkpoint: hub id or local folder (e.g. `allenai/MolmoAct-7B-D-LIBERO-Spatial-0812`).
        unnorm_key: dataset key of the action statistics (null when the checkpoint has one).
        cameras: observation images fed to the model, first = the reasoning image (null: the first).
        device: `auto`, `cpu`, `cuda:0`...
        dtype: weights dtype.
        reasoning_temperature: temperature for depth + trace samples.
        action_temperature: temperature for the action continuation samples.
        max_reasoning_tokens: generation limit for one trace.
        max_action_tokens: generation limit for one action continuation.
        chunk: actions per sample (MolmoAct-LIBERO emits chunks; 1 returns (N, D)).
        action_parser: `auto` (the model's `parse_action` when it has one), `model`, `builtin`.
        image_in_chat: put image entries in the chat turn (false for MolmoAct's processor).
        nest_images: pass the prompt's images as a nested list (MolmoAct's processor).
        batch_generation: sample N continuations in one generate call.
        trust_remote_code: allow the checkpoint's model code (required for MolmoAct).
    """

    checkpoint: str = "allenai/MolmoAct-7B-D-0812"
    unnorm_key: str | None = None
    cameras: list[str] | None = None
    device: str = "auto"
    dtype: Literal["bfloat16", "float16", "float32"] = "bfloat16"
    reasoning_temperature: float = knob(1.0, ge=0.0)
    action_temperature: float = knob(1.0, ge=0.0)
    max_reasoning_tokens: int = knob(512, ge=1)
    max_action_tokens: int = knob(256, ge=1)
    chunk: int = knob(1, ge=1)
    action_parser: Literal["auto", "model", "builtin"] = "auto"
    image_in_chat: bool = False
    nest_images: bool = True
    batch_generation: bool = True
    trust_remote_code: bool = True

    def build(self, **context: Any) -> MolmoActPolicy:
        model, processor = _hf.load_model(
            self.checkpoint, dtype=self.dtype, device=self.device, trust_remote_code=self.trust_remote_code
        )
        return MolmoActPolicy(self, model, processor)


def action_token_lists(text: str, dim: int) -> list[list[str]]:
    """Bracketed lists of `dim` non-numeric, non-ASCII token strings (MolmoAct's action lists)."""
    out = []
    for inner in re.findall(r"\[([^\[\]]+)\]", text):
        parts = [p.strip().strip("\"'") for p in inner.split(",")]
        if len(parts) != dim or all(_NUM.match(p) for p in parts):
            continue
        if any(ord(c) > 127 for p in parts for c in p):
            out.append(parts)
    return out


class MolmoActPolicy:
    """Implements `etts.protocols.ReasoningPolicy` for MolmoAct checkpoints."""

    reasoning_format = "molmoact"

    def __init__(self, config: MolmoActConfig, model: Any, processor: Any) -> None:
        self.config, self.model, self.processor = config, model, processor
        self.tokenizer = _hf.tokenizer_of(processor)
        norm = _hf.load_norm_stats(model, None)
        key = config.unnorm_key
        if norm and key not in norm and len(norm) == 1:
            key = None
        self.stats = _hf.select_stats(norm, key)
        if self.stats is None:
            raise ValueError(f"{config.checkpoint}: no action statistics (config.norm_stats)")
        self.unnorm_key = key or next(iter(norm or {}), None)
        self.action_dim = len(self.stats["q01"])
        self.unparsed = 0  # action samples that did not parse (replaced by the neutral action)
        self._prefixes: OrderedDict[tuple[str, str], list[int]] = OrderedDict()

    def reset(self) -> None:
        self._prefixes.clear()

    def _inputs(self, obs: Observation, prompt: Prompt) -> tuple[dict[str, Any], str]:
        names = self.config.cameras or [next(iter(obs.images))]
        text = MOLMOACT.render(prompt)
        inputs, _ = _hf.chat_inputs(
            self.processor, self.model, [obs.images[c] for c in names], text,
            self.config.image_in_chat, self.config.nest_images,
        )
        return inputs, text

    def sample_reasoning(self, obs: Observation, prompt: Prompt, n: int, rng: np.random.Generator) -> list[Reasoning]:
        inputs, text = self._inputs(obs, prompt)
        _hf.seed_from(rng)
        outs = _hf.sample(
            self.model, inputs, n, temperature=self.config.reasoning_temperature,
            max_new_tokens=self.config.max_reasoning_tokens, batched=self.config.batch_generation,
        )
        traces = []
        for ids in outs:
            cut = _hf.cut_after(self.tokenizer, ids, ACTION_PHRASE)
            body = self.tokenizer.decode(ids[:cut] if cut else ids, skip_special_tokens=True)
            trace = body.split(ACTION_PHRASE)[0].strip()
            trace = re.sub(r"\s*Based on this information,?$", "", trace)
            if cut:
                self._prefixes[(text, trace)] = ids[:cut]
                while len(self._prefixes) > 256:
                    self._prefixes.popitem(last=False)
            traces.append(MOLMOACT.parse(trace))
        return traces

    def sample_actions(
        self, obs: Observation, prompt: Prompt, reasoning: Reasoning, n: int, rng: np.random.Generator
    ) -> np.ndarray:
        inputs, text = self._inputs(obs, prompt)
        prefix = self._prefixes.get((text, reasoning.text))
        if prefix is None:
            tail = f"{reasoning.text.split(ACTION_PHRASE)[0].strip()} {ACTION_SENTENCE}"
            prefix = list(self.tokenizer(tail, add_special_tokens=False).input_ids)
        head = self.tokenizer.decode(prefix, skip_special_tokens=True)
        inputs = _hf.append_ids(inputs, prefix)
        _hf.seed_from(rng)
        outs = _hf.sample(
            self.model, inputs, n, temperature=self.config.action_temperature,
            max_new_tokens=self.config.max_action_tokens, batched=self.config.batch_generation,
        )
        acts = [self.parse_action(head + self.tokenizer.decode(o, skip_special_tokens=True)) for o in outs]
        return np.stack([self._shape(a) for a in acts])

    def parse_action(self, text: str) -> np.ndarray | None:
        """All action lists in `text` as (k, D), or None when there is none."""
        use_model = self.config.action_parser == "model" or (
            self.config.action_parser == "auto" and hasattr(self.model, "parse_action")
        )
        if use_model:
            lists = self.model.parse_action(text, unnorm_key=self.unnorm_key)
            return np.asarray(lists, dtype=np.float64) if len(lists) else None
        tail = text.split(ACTION_PHRASE)[-1]
        token_lists = action_token_lists(tail, self.action_dim)
        if not token_lists:
            return None
        vocab = int(self.tokenizer.vocab_size)
        ids = [[vocab if i is None else int(i) for i in self.tokenizer.convert_tokens_to_ids(t)] for t in token_lists]
        stats = dict(self.stats or {})
        mask = np.asarray(stats.get("mask", np.ones(self.action_dim, dtype=bool)), dtype=bool).copy()
        mask[-1] = False  # MolmoAct leaves the gripper dimension normalised
        stats["mask"] = mask
        return _hf.decode_action_tokens(np.asarray(ids), vocab, stats)

    def _shape(self, acts: np.ndarray | None) -> np.ndarray:
        if acts is None or len(acts) == 0:
            self.unparsed += 1
            log.warning("molmoact: an action sample did not parse; using the neutral action")
            acts = _hf.decode_action_tokens(
                np.full((1, self.action_dim), int(self.tokenizer.vocab_size) - 128), int(self.tokenizer.vocab_size),
                self.stats,
            )
        k = self.config.chunk
        acts = np.concatenate([acts[:k], np.repeat(acts[-1:], max(0, k - len(acts)), axis=0)])
        return acts[0] if k == 1 else acts
