"""`ecot`: E-CoT / OpenVLA-architecture checkpoints through transformers (remote code).

Sampling follows the paper: a reasoning trace is sampled with temperature from the E-CoT prompt
(or the paper's E-CoT feedback prompt when the `Prompt` carries feedback); then N action-token
sequences are sampled conditioned on that trace — the prompt, the trace's own generated tokens up
to ``ACTION:``, then `action_dim` tokens restricted to the action-token range — and decoded with
the checkpoint's action statistics as OpenVLA's `predict_action` does (256 bins, q01/q99, mask).

The E-CoT checkpoints declare `OpenVLAForActionPrediction` in `auto_map` and refuse generation
batches larger than one, hence `batch_generation: false` (N calls of batch 1; the image and prompt
are re-encoded each time). Any other image-text-to-text checkpoint with OpenVLA-style action
tokens works too (`image_placeholder` for processors that need an image token in the text).
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from etts.config import knob
from etts.policies import _hf
from etts.policies.base import PolicyConfig
from etts.reasoning.ecot import ACTION_TAG, ECOT
from etts.registry import POLICIES
from etts.types import Observation, Prompt, Reasoning

DType = Literal["bfloat16", "float16", "float32"]


@POLICIES.register("ecot")
@dataclass
class ECoTConfig(PolicyConfig):
    """An E-CoT (OpenVLA-architecture) checkpoint.

    Attributes:
        checkpoint: hub id or local folder.
        unnorm_key: which dataset's action statistics de-normalise actions (`bridge_orig` for the
            Bridge E-CoT checkpoints); null when the checkpoint has one.
        norm_stats_path: a dataset_statistics.json overriding the checkpoint's statistics.
        camera: observation image fed to the model (null: the first).
        device: `auto` (cuda if available), `cpu`, `cuda:0`...
        dtype: weights dtype.
        reasoning_temperature: temperature for sampling reasoning (0: greedy).
        action_temperature: temperature for sampling action tokens.
        max_reasoning_tokens: generation limit for one trace (traces cut there are flagged).
        n_action_bins: action discretisation bins.
        action_vocab_size: V for de-tokenisation (null: the tokenizer's base vocabulary size).
        restrict_action_tokens: sample action tokens only among the n_action_bins action ids.
        batch_generation: sample N continuations in one batch (not supported by OpenVLA's code).
        image_placeholder: text prepended to the prompt for processors that need an image token.
        trust_remote_code: allow the checkpoint's own model code (required for E-CoT).
    """

    checkpoint: str = "Embodied-CoT/ecot-openvla-7b-bridge"
    unnorm_key: str | None = "bridge_orig"
    norm_stats_path: str | None = None
    camera: str | None = None
    device: str = "auto"
    dtype: DType = "bfloat16"
    reasoning_temperature: float = knob(1.0, ge=0.0, doc="temperature for reasoning samples")
    action_temperature: float = knob(1.0, ge=0.0, doc="temperature for action-token samples")
    max_reasoning_tokens: int = knob(1024, ge=1)
    n_action_bins: int = knob(256, ge=2)
    action_vocab_size: int | None = None
    restrict_action_tokens: bool = True
    batch_generation: bool = False
    image_placeholder: str = ""
    trust_remote_code: bool = True

    def build(self, **context: Any) -> ECoTPolicy:
        model, processor = _hf.load_model(
            self.checkpoint, dtype=self.dtype, device=self.device, trust_remote_code=self.trust_remote_code
        )
        return ECoTPolicy(self, model, processor)


class ECoTPolicy:
    """Implements `etts.protocols.ReasoningPolicy` for E-CoT checkpoints."""

    reasoning_format = "ecot"

    def __init__(self, config: ECoTConfig, model: Any, processor: Any) -> None:
        self.config, self.model, self.processor = config, model, processor
        self.tokenizer = _hf.tokenizer_of(processor)
        self.vocab_size = int(config.action_vocab_size or self.tokenizer.vocab_size)
        norm = _hf.load_norm_stats(model, config.norm_stats_path)
        key = config.unnorm_key
        if norm and key not in norm and len(norm) == 1:  # a single-dataset checkpoint: use its stats
            key = None
        self.stats = _hf.select_stats(norm, key)
        if self.stats is None:
            raise ValueError(f"{config.checkpoint}: no action statistics (norm_stats); set norm_stats_path")
        self.action_dim = len(self.stats["q01"])
        self.gripper_range = _hf.gripper_range(self.stats)  # the action space's two gripper values
        # reasoning text -> the generated token ids of that trace up to and including "ACTION:"
        self._prefixes: OrderedDict[tuple[str, str], list[int]] = OrderedDict()

    def reset(self) -> None:
        self._prefixes.clear()

    def _inputs(self, obs: Observation, prompt_text: str) -> dict[str, Any]:
        from PIL import Image

        image = obs.images[self.config.camera] if self.config.camera else obs.image
        enc = self.processor(
            text=self.config.image_placeholder + prompt_text, images=Image.fromarray(image), return_tensors="pt"
        )
        return _hf.to_device(dict(enc), self.model)

    def sample_reasoning(self, obs: Observation, prompt: Prompt, n: int, rng: np.random.Generator) -> list[Reasoning]:
        text = ECOT.render(prompt)
        inputs = self._inputs(obs, text)
        _hf.seed_from(rng)
        outs = _hf.sample(
            self.model, inputs, n, temperature=self.config.reasoning_temperature,
            max_new_tokens=self.config.max_reasoning_tokens, batched=self.config.batch_generation,
        )
        traces = []
        for ids in outs:
            cut = self._action_start(ids)
            body = self.tokenizer.decode(ids[:cut] if cut else ids, skip_special_tokens=True)
            trace = ("TASK: " + body.lstrip()).split(ACTION_TAG)[0].rstrip()
            if cut:
                self._remember((text, trace), ids[:cut])
            traces.append(ECOT.parse(trace))
        return traces

    def _action_start(self, ids: list[int]) -> int | None:
        """Index of the first action token: after ``ACTION:`` and any whitespace tokens."""
        cut = _hf.cut_after(self.tokenizer, ids, ACTION_TAG)
        if cut is None:
            return None
        lo, hi = _hf.action_token_range(self.vocab_size, self.config.n_action_bins)
        while cut < len(ids) and not lo <= ids[cut] < hi:
            if self.tokenizer.decode(ids[cut : cut + 1], skip_special_tokens=True).strip():
                break
            cut += 1
        return cut

    def _remember(self, key: tuple[str, str], ids: list[int]) -> None:
        self._prefixes[key] = ids
        while len(self._prefixes) > 256:
            self._prefixes.popitem(last=False)

    def action_prefix(self, prompt_text: str, reasoning: Reasoning) -> list[int]:
        """Token ids after the prompt that precede the action tokens: the trace, then ``ACTION: ``.

        For a trace this policy sampled, these are its own generated tokens; otherwise the text is
        tokenized (as in training, where the action tokens follow ``"ACTION: "``).
        """
        cached = self._prefixes.get((prompt_text, reasoning.text))
        if cached is not None:
            return cached
        body = reasoning.text.split(ACTION_TAG)[0].strip()
        body = body[len("TASK:") :] if body.startswith("TASK:") else " " + body
        return list(self.tokenizer(f"{body} {ACTION_TAG} ", add_special_tokens=False).input_ids)

    def sample_actions(
        self, obs: Observation, prompt: Prompt, reasoning: Reasoning, n: int, rng: np.random.Generator
    ) -> np.ndarray:
        text = ECOT.render(prompt)
        inputs = _hf.append_ids(self._inputs(obs, text), self.action_prefix(text, reasoning))
        lo, hi = _hf.action_token_range(self.vocab_size, self.config.n_action_bins)
        _hf.seed_from(rng)
        outs = _hf.sample(
            self.model, inputs, n, temperature=self.config.action_temperature, max_new_tokens=self.action_dim,
            min_new_tokens=self.action_dim, batched=self.config.batch_generation,
            allowed=(lo, hi) if self.config.restrict_action_tokens else None,
        )
        # Unrestricted sampling may stop early; pad with the middle bin (normalised 0).
        mid = self.vocab_size - self.config.n_action_bins // 2
        ids = np.array([(o + [mid] * self.action_dim)[: self.action_dim] for o in outs], dtype=np.int64)
        return _hf.decode_action_tokens(ids, self.vocab_size, self.stats, self.config.n_action_bins)

