"""`embedded_ecot`: the in-house reasoning VLA (`etts.models.reasoning_vla`) as a `ReasoningPolicy`.

It emits E-CoT-format text (parsed back by `etts.reasoning.ecot`, so verifiers and overlays treat it
like a real E-CoT model's output) and samples actions conditioned on any E-CoT trace: the trace's
plan, subtask, subtask reasoning, move and gripper points are mapped back onto the model's label
sets, so a trace edited or proposed by someone else steers the action too. Feedback in the `Prompt`
goes to the model's feedback encoder. Sees only the agentview and wrist images, proprio and text.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from etts.config import knob
from etts.policies.base import PolicyConfig
from etts.registry import POLICIES
from etts.types import Observation, Prompt, Reasoning


@POLICIES.register("embedded_ecot")
@dataclass
class EmbeddedECoTConfig(PolicyConfig):
    """The embedded reasoning VLA.

    Attributes:
        checkpoint: model folder written by `etts train policy` (`<out>/model`).
        reasoning_temperature: temperature of every reasoning head (0 = greedy).
        action_temperature: temperature of the 256-bin action heads (0 = argmax bins).
        threads: torch intra-op threads (1 is fastest for this size).
        feedback_steering: how supervisor feedback reaches the reasoning. `encode`: only through
            the model's bag-of-words feedback encoder, as it was trained. `constrain`: also fix the
            subtask and move that a critique in the advisor's phrasing asks for
            (`etts.models.critique.parse_critique`) and sample the rest of the trace conditioned on
            them, so that feedback steers the trace even where the encoder would not.
    """

    checkpoint: str = ""
    reasoning_temperature: float = knob(1.0, ge=0.0, doc="reasoning sampling temperature")
    action_temperature: float = knob(1.0, ge=0.0, doc="action-bin sampling temperature")
    threads: int = knob(1, ge=1, doc="torch threads")
    feedback_steering: Literal["encode", "constrain"] = knob(
        "encode", doc="feedback reaches the trace through the encoder only, or also fixes the subtask and move it names")

    def build(self, **context: Any) -> EmbeddedECoTPolicy:
        """Loads the checkpoint (imports torch)."""
        if not self.checkpoint:
            raise ValueError("policy.checkpoint must name a folder written by `etts train policy` (<out>/model)")
        from etts.models.checkpoint import load_model
        from etts.weights import resolve

        folder = resolve(self.checkpoint)
        return EmbeddedECoTPolicy(load_model(folder), self, folder)


class EmbeddedECoTPolicy:
    """Implements `etts.protocols.ReasoningPolicy` over a loaded `ReasoningVLA`."""

    reasoning_format = "ecot"
    required_cameras = ("agentview", "wrist")
    action_horizon = 1  # one action per observation; `sample_chunk` adds a chunk head's rows

    def __init__(self, model: Any, config: EmbeddedECoTConfig | None = None, folder: str | None = None) -> None:
        import torch

        self.config = config or EmbeddedECoTConfig()
        torch.set_num_threads(self.config.threads)
        self.model = model.eval()
        self.action_dim = int(model.config.action_dim)
        self.folder = folder
        self.chunk_head: Any = None
        self._cache: tuple[Any, Any] | None = None

    def reset(self) -> None:
        self._cache = None

    def sample_reasoning(self, obs: Observation, prompt: Prompt, n: int, rng: np.random.Generator) -> list[Reasoning]:
        from etts.models.vocab import render_fields
        from etts.reasoning.ecot import ECOT

        m, c = self.model, self.model.config
        h = self._features(obs, prompt).expand(n, -1)
        r = m.sample_reasoning(h, self.config.reasoning_temperature, _generator(rng), self._steered(prompt))
        out = []
        for k in range(n):
            row = {f: r[f][k].tolist() for f in r}
            fields = render_fields(row, obs.instruction, m.vocab, c.coord_size, c.coord_bins)
            out.append(ECOT.parse(ECOT.format(fields)))
        return out

    def sample_actions(
        self, obs: Observation, prompt: Prompt, reasoning: Reasoning, n: int, rng: np.random.Generator
    ) -> np.ndarray:
        import torch

        from etts.models.reasoning_vla import sample

        m = self.model
        h = self._features(obs, prompt).expand(n, -1)
        r = {k: v.expand(n, *v.shape[1:]) for k, v in self._trace_indices(reasoning).items()}
        with torch.no_grad():
            bins = sample(m.action_logits(h, r), self.config.action_temperature, _generator(rng))
        return m.bins_to_actions(bins).double().numpy()

    # ------------------------------------------------------------------ action chunks

    def load_chunk_head(self, horizon: int) -> int:
        """Loads the chunk head stored next to the checkpoint (`etts.models.chunk_head`) for chunks
        of `horizon` actions; returns the head's H. The per-step outputs do not change.

        Raises:
            ValueError: no checkpoint folder, no head there, other weights, or H < `horizon`.
        """
        from etts.models.chunk_head import load_chunk_head

        if self.folder is None:
            raise ValueError("this policy was built from a model object, not a checkpoint folder; it has no chunk head")
        try:
            head = load_chunk_head(self.folder)
        except FileNotFoundError as e:
            raise ValueError(str(e)) from None
        if head.config.horizon < horizon:
            raise ValueError(f"the chunk head in {self.folder} predicts {head.config.horizon} actions, {horizon} are needed")
        self.chunk_head = head
        return int(head.config.horizon)

    def sample_chunk(self, obs: Observation, prompt: Prompt, reasoning: Reasoning, first: np.ndarray,
                     horizon: int, rng: np.random.Generator) -> np.ndarray:
        """(horizon, D): `first` (the action decided for `obs`, unchanged), then the chunk head's
        rows 1..horizon-1 for the same observation, prompt and trace, sampled at the action
        temperature with a generator drawn from `rng`."""
        from etts.models.chunk_head import sample_rows

        if self.chunk_head is None:
            raise RuntimeError("no chunk head loaded; call load_chunk_head(horizon) first")
        first = np.asarray(first, dtype=np.float64).reshape(1, -1)
        if horizon <= 1:
            return first
        h = self._features(obs, prompt)
        rows = sample_rows(self.model, self.chunk_head, h, self._trace_indices(reasoning),
                           self.config.action_temperature, _generator(rng))
        return np.concatenate([first, rows[0, : horizon - 1].double().numpy()])

    # ------------------------------------------------------------------ internals

    def _steered(self, prompt: Prompt) -> dict[str, int]:
        """With `feedback_steering: constrain`: the label indices of the subtask and move the
        feedback asks for (those the model knows; an unknown one stays sampled)."""
        if self.config.feedback_steering != "constrain" or not prompt.feedback:
            return {}
        from etts.models.critique import parse_critique

        vocab, out = self.model.vocab, {}
        for f, value in parse_critique(prompt.feedback).items():
            if value is not None and (k := vocab.index(f, value)) > 0:
                out[f] = k
        return out

    def _features(self, obs: Observation, prompt: Prompt) -> Any:
        """Observation features (1, feature_dim), cached for the last (observation, prompt)."""
        from etts.models.consistency import observation_features

        key = (id(obs), obs.step, prompt.instruction, prompt.feedback)
        if self._cache is not None and self._cache[0] == key:
            return self._cache[1]
        h = observation_features(self.model, obs, prompt.instruction, prompt.feedback or "")
        self._cache = (key, h)
        return h

    def _trace_indices(self, reasoning: Reasoning) -> dict[str, Any]:
        """E-CoT fields of any trace -> the action head's conditioning indices (unknown -> 0)."""
        from etts.models.consistency import trace_indices
        from etts.models.vocab import REASONING_FIELDS

        r = trace_indices(self.model, [reasoning.fields])
        return {k: r[k] for k in (*REASONING_FIELDS, "points")}


def _generator(rng: np.random.Generator) -> Any:
    import torch

    return torch.Generator().manual_seed(int(rng.integers(2**63 - 1)))
