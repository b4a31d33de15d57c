"""The learned action verifier V_a: a VLM backbone with a scalar reward head (RoboMonkey-style).

Input: the observation, the instruction (optionally the reasoning) and a candidate action
serialised RT-2/OpenVLA-style as one token per dimension: each dimension is clipped to its
configured bounds and cut into 256 uniform bins, bin b of a dimension is token id
`offset + b` (by default the last 256 ids of the embedding). The reward head reads the final
hidden state of the last action token. Trained with `etts train action-verifier`.

This module is light (no torch); the network lives in `reward_net.py`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from etts.calibration import Calibration
from etts.config import knob
from etts.registry import ACTION_VERIFIERS
from etts.types import Observation, Reasoning
from etts.verifiers.base import ActionVerifierConfig
from etts.weights import resolve

ACTION_PROMPT = "What action should the robot take to {instruction}?"
ACTION_PROMPT_WITH_REASONING = "What action should the robot take to {instruction}?\nReasoning: {reasoning}"


@dataclass(frozen=True)
class ActionBins:
    """Uniform binning of each action dimension over [low, high].

    Attributes:
        low: per-dimension lower bounds (D,).
        high: per-dimension upper bounds (D,).
        bins: bins per dimension.
    """

    low: tuple[float, ...]
    high: tuple[float, ...]
    bins: int = 256

    def __post_init__(self) -> None:
        if len(self.low) != len(self.high) or not self.low:
            raise ValueError(f"bounds must have the same non-zero length, got {len(self.low)} and {len(self.high)}")
        if any(h <= lo for lo, h in zip(self.low, self.high, strict=True)):
            raise ValueError(f"every high bound must exceed its low bound: low={self.low} high={self.high}")

    def to_bins(self, actions: np.ndarray) -> np.ndarray:
        """(N, D) or (N, H, D) actions -> integer bins of the same shape, in [0, bins - 1]."""
        a = np.asarray(actions, dtype=np.float64)
        if a.shape[-1] != len(self.low):
            raise ValueError(f"actions have {a.shape[-1]} dimensions, the bounds {len(self.low)}")
        lo, hi = np.asarray(self.low), np.asarray(self.high)
        frac = (np.clip(a, lo, hi) - lo) / (hi - lo)
        return np.minimum((frac * self.bins).astype(np.int64), self.bins - 1)

    def centers(self, bins: np.ndarray) -> np.ndarray:
        """Bin centres (the action a bin decodes to)."""
        lo, hi = np.asarray(self.low), np.asarray(self.high)
        return lo + (np.asarray(bins) + 0.5) / self.bins * (hi - lo)

    def token_ids(self, actions: np.ndarray, offset: int) -> np.ndarray:
        """Token ids `offset + bin`, flattened per action -> (N, H*D)."""
        b = self.to_bins(actions)
        return (offset + b).reshape(b.shape[0], -1)


class RewardModelVerifier:
    """ActionVerifier over a trained `RewardNet` checkpoint (raw, unbounded scores).

    `calibration` is the fitted Ŝ_a map saved next to the weights (`calibration.json`), or None.
    """

    def __init__(self, net: Any, use_reasoning: bool, calibration: Calibration | None = None) -> None:
        self.net = net
        self.use_reasoning = use_reasoning
        self.calibration = calibration

    def score(self, obs: Observation, instruction: str, reasoning: Reasoning | None, actions: np.ndarray) -> np.ndarray:
        """One raw score per action, in one batched (prefix-cached) call."""
        text = reasoning.text if (self.use_reasoning and reasoning is not None) else None
        return self.net.score(np.asarray(obs.image), instruction, np.asarray(actions), reasoning=text)


@ACTION_VERIFIERS.register("reward_model")
@dataclass
class RewardModelConfig(ActionVerifierConfig):
    """A trained reward-model checkpoint (`etts train action-verifier --out PATH`).

    Attributes:
        path: the checkpoint folder.
        device: `auto` (CUDA when available), `cpu`, `cuda`...
        dtype: weights dtype; `auto` is bfloat16 on CUDA, float32 on CPU.
        use_reasoning: also show the reasoning trace (the paper's V_a(o, I, a) does not).
        prefix_cache: encode the shared observation/instruction prefix once per call.
        max_batch: actions per forward pass.
        calibration: a `calibration.json` for `normalizer: calibrated`; empty: the one in `path`
            when present (`etts train calibrate-action-verifier` writes it).
    """

    path: str = "runs/action_verifier"
    device: str = "auto"
    dtype: Literal["auto", "float32", "bfloat16", "float16"] = "auto"
    use_reasoning: bool = False
    prefix_cache: bool = True
    max_batch: int = knob(64, ge=1)
    calibration: str = ""

    def build(self, **context: Any) -> RewardModelVerifier:
        try:
            from etts.verifiers.reward_net import RewardNet
        except ImportError as e:  # pragma: no cover - CI installs the extra
            raise ImportError(f"the reward-model action verifier needs `pip install 'etts[hf]'` ({e})") from e
        root = resolve(self.path)
        net = RewardNet.load(root, device=self.device, dtype=self.dtype)
        net.backend.prefix_cache = self.prefix_cache
        net.backend.max_batch = self.max_batch
        cal = Calibration.load(resolve(self.calibration)) if self.calibration else Calibration.find(root)
        return RewardModelVerifier(net, self.use_reasoning, cal)
