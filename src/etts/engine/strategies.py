"""Decision strategies: `etts` (Algorithm 1, every ablation is one of its configs), `base`,
`best_of_n` (naive TTS) and `robomonkey`.

A strategy decides one verified step; `TTSPolicy` calls it every Δ steps and handles the steps in
between. Strategies never hold episode state: history and the generator are passed in.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import ClassVar, Literal

import numpy as np

from etts.config import ComponentConfig, knob
from etts.engine.meter import MeteredCalls
from etts.engine.scoring import joint_scores, normalize
from etts.engine.selection import argmax_lexicographic, judge_batch
from etts.reasoning.feedback import clean_feedback
from etts.registry import STRATEGIES
from etts.types import (
    Candidate,
    Decision,
    FeedbackRecord,
    HistoryEntry,
    JointPair,
    Observation,
    Prompt,
    Rejected,
)

NormalizerName = Literal["sigmoid", "softmax", "minmax", "rank", "calibrated"]


@dataclass
class StepContext:
    """What a strategy sees at one decision step."""

    obs: Observation
    instruction: str
    history: Sequence[HistoryEntry]
    rng: np.random.Generator
    calls: MeteredCalls


@dataclass
class StrategyConfig(ComponentConfig):
    """Knobs shared by all strategies.

    Attributes:
        interval: Δ, control steps between verified decisions (decisions at t = Δ, 2Δ, ...).
        between: what acts on other steps: `base` (one base-policy sample) or `reuse_reasoning`
            (one action conditioned on the last executed reasoning).
        history: K, the history window given to the reasoning verifier and advisor.
        verify_first_step: also verify step 0 (Algorithm 1 starts at t = Δ; the first Δ steps
            are base-policy samples).
    """

    registry = STRATEGIES
    #: The config sections of the modules this strategy may call (`verifier`, `action_verifier`,
    #: `advisor`); a store compares only these when an arm is resumed (`etts.eval.store.binding`).
    calls: ClassVar[tuple[str, ...]] = ("verifier", "action_verifier", "advisor")
    interval: int = knob(10, ge=1, doc="Δ: control steps between verified decisions")
    between: Literal["base", "reuse_reasoning"] = "base"
    history: int = knob(0, ge=0, doc="K: history window (executed pairs) for the verifier")
    verify_first_step: bool = False

    def build(self, **context: object) -> Strategy:
        raise NotImplementedError


class Strategy:
    """Base class: holds a config, decides one step."""

    requires: tuple[str, ...] = ()

    def __init__(self, config: StrategyConfig) -> None:
        self.config = config

    @property
    def name(self) -> str:
        return self.config.type

    def decide(self, ctx: StepContext) -> Decision:  # pragma: no cover - abstract
        raise NotImplementedError


def base_sample(ctx: StepContext, reasoning_hint: JointPair | None = None) -> Decision:
    """One unverified sample: a reasoning trace (or `reasoning_hint`'s) and one action."""
    prompt = Prompt(ctx.instruction)
    if reasoning_hint is not None:
        reasoning = reasoning_hint.reasoning
    else:
        reasoning = ctx.calls.sample_reasoning(ctx.obs, prompt, 1, ctx.rng)[0]
    action = ctx.calls.sample_actions(ctx.obs, prompt, reasoning, 1, ctx.rng)[0]
    cand = Candidate(JointPair(reasoning, action, 1, 0), None, None, None, float("nan"))
    return Decision(executed=0, candidates=(cand,), mode="base", batches=1)


# ----------------------------------------------------------------------------------- base


@STRATEGIES.register("base")
@dataclass
class BaseConfig(StrategyConfig):
    """The base policy alone: one reasoning and one action per step, nothing verified."""

    calls = ()

    def build(self, **context: object) -> Strategy:
        return BaseStrategy(self)


class BaseStrategy(Strategy):
    def decide(self, ctx: StepContext) -> Decision:
        return base_sample(ctx)


# ----------------------------------------------------------------------------------- etts


@STRATEGIES.register("etts")
@dataclass
class EttsConfig(StrategyConfig):
    """Algorithm 1 of the paper; the ablations are settings of these knobs.

    Attributes:
        reasoning_samples: M, the maximum number of reasoning batches per decision.
        action_samples: N, actions sampled per reasoning trace.
        threshold: η; the best pair of a batch is accepted iff its score > η.
        epsilon: ε; probability of executing a uniformly random pair of the batch.
        epsilon_scope: `batch` draws u ~ U(0, 1) at every batch (Algorithm 1), so a decision whose
            batches keep being rejected explores with probability 1 - (1 - ε)^M; `decision` draws
            it once, at the first batch (Section 3.3.3's "at each timestep t"), so a decision
            explores with probability ε.
        normalizer: maps raw action scores S_a to Ŝ_a (the paper does not say how; see
            `etts.engine.scoring`): `sigmoid`, `softmax`, `minmax`, `rank`, or `calibrated` (the
            action verifier's fitted calibration).
        feedback: generate feedback for rejected batches and condition the next batch on it.
        joint_scoring: select on S = S_c·Ŝ_a; if false, accept on S_c alone, pick the action by Ŝ_a
            and fall back to the best reasoning by S_c first, then Ŝ_a.
        skip_last_feedback: do not generate feedback after batch M (it is never used; the
            paper's algorithm generates it, so this is off by default).
    """

    sample_terms = (("reasoning_samples", "action_samples"),)
    history: int = knob(3, ge=0, doc="K: history window (executed pairs) for the verifier")
    reasoning_samples: int = knob(20, ge=1, doc="M: maximum reasoning batches per decision")
    action_samples: int = knob(20, ge=1, doc="N: actions sampled per reasoning trace")
    threshold: float = knob(0.4, ge=0.0, le=1.0, doc="η: accept the best pair of a batch iff its score > η "
                            "(scores are S_c·Ŝ_a, both in [0, 1])")
    epsilon: float = knob(0.1, ge=0.0, le=1.0, doc="ε: exploration probability")
    epsilon_scope: Literal["batch", "decision"] = "batch"
    normalizer: NormalizerName = "sigmoid"
    feedback: bool = True
    joint_scoring: bool = True
    skip_last_feedback: bool = False

    def build(self, **context: object) -> Strategy:
        return EttsStrategy(self)


class EttsStrategy(Strategy):
    config: EttsConfig

    def decide(self, ctx: StepContext) -> Decision:
        cfg = self.config
        calls, obs, instr, rng = ctx.calls, ctx.obs, ctx.instruction, ctx.rng
        candidates: list[Candidate] = []
        feedback: list[FeedbackRecord] = []
        bests: list[tuple[tuple[float, ...], int]] = []  # (fallback key, candidate index)
        prompt = Prompt(instr)
        for i in range(1, cfg.reasoning_samples + 1):
            reasoning = calls.sample_reasoning(obs, prompt, 1, rng)[0]
            actions = calls.sample_actions(obs, prompt, reasoning, cfg.action_samples, rng)
            s_c = float(calls.score_reasoning(obs, instr, [reasoning], ctx.history)[0])
            s_a = calls.score_actions(obs, instr, reasoning, actions)
            s_hat = normalize(cfg.normalizer, s_a, calls.calibration()) if s_a is not None else np.ones(len(actions))
            s = joint_scores(s_c, s_hat)
            offset = len(candidates)
            for j in range(len(actions)):
                candidates.append(
                    Candidate(
                        JointPair(reasoning, actions[j], i, j),
                        s_c,
                        None if s_a is None else float(s_a[j]),
                        None if s_a is None else float(s_hat[j]),
                        float(s[j]),
                        calls.failures(reasoning, actions, j),
                    )
                )
            draw = cfg.epsilon_scope == "batch" or i == 1
            if cfg.joint_scoring:
                verdict = judge_batch(s, float(s.max()), cfg.epsilon, cfg.threshold, rng, draw)
                key: tuple[float, ...] = (float(s[verdict.best]),)
            else:
                verdict = judge_batch(s_hat, s_c, cfg.epsilon, cfg.threshold, rng, draw)
                key = (s_c, float(s_hat[verdict.best]))
            if verdict.kind == "explore":
                return Decision(offset + verdict.index, tuple(candidates), "explore", i, tuple(feedback))
            if verdict.kind == "accept":
                return Decision(offset + verdict.index, tuple(candidates), "greedy", i, tuple(feedback))
            bests.append((key, offset + verdict.best))
            last = i == cfg.reasoning_samples
            if cfg.feedback and not (last and cfg.skip_last_feedback):
                best = candidates[offset + verdict.best]
                raw = calls.feedback(Rejected(obs, instr, best.pair, best.score, best.s_a, ctx.history))
                if raw is None:  # no advisor, or nothing to add: the next batch reads the instruction alone
                    prompt = Prompt(instr)
                else:
                    text = clean_feedback(raw)
                    feedback.append(FeedbackRecord(batch=i, text=text, raw=raw))
                    # I_{i+1} = Concat(I, F_i): the original instruction and the latest feedback.
                    prompt = Prompt(instr, feedback=text, previous_reasoning=reasoning.text) if text else Prompt(instr)
        winner = bests[argmax_lexicographic([k for k, _ in bests])][1]
        return Decision(winner, tuple(candidates), "fallback", cfg.reasoning_samples, tuple(feedback))


# ------------------------------------------------------------------------------ best_of_n


@STRATEGIES.register("best_of_n")
@dataclass
class BestOfNConfig(StrategyConfig):
    """Naive TTS: N independent reasoning-action pairs, scored by the reasoning verifier, argmax.

    Attributes:
        samples: N (the paper uses 15 for E-CoT: E-TTS's average number of sampling iterations).
        score: `reasoning` (S_c alone, as in the paper) or `joint` (S_c · Ŝ_a).
    """

    calls = ("verifier", "action_verifier")
    sample_terms = (("samples",),)
    samples: int = knob(15, ge=1, doc="N independent reasoning-action pairs")
    score: Literal["reasoning", "joint"] = "reasoning"
    normalizer: NormalizerName = "sigmoid"

    def build(self, **context: object) -> Strategy:
        return BestOfNStrategy(self)


class BestOfNStrategy(Strategy):
    config: BestOfNConfig
    requires = ("reasoning_verifier",)

    def decide(self, ctx: StepContext) -> Decision:
        cfg = self.config
        prompt = Prompt(ctx.instruction)
        reasonings = ctx.calls.sample_reasoning(ctx.obs, prompt, cfg.samples, ctx.rng)
        actions = np.stack([ctx.calls.sample_actions(ctx.obs, prompt, r, 1, ctx.rng)[0] for r in reasonings])
        s_c = ctx.calls.score_reasoning(ctx.obs, ctx.instruction, reasonings, ())
        s_a = ctx.calls.score_actions(ctx.obs, ctx.instruction, None, actions) if cfg.score == "joint" else None
        s_hat = normalize(cfg.normalizer, s_a, ctx.calls.calibration()) if s_a is not None else None
        scores = s_c * s_hat if s_hat is not None else s_c
        cands = tuple(
            Candidate(
                JointPair(r, actions[k], 1, k),
                float(s_c[k]),
                None if s_a is None else float(s_a[k]),
                None if s_hat is None else float(s_hat[k]),
                float(scores[k]),
                ctx.calls.failures(r, actions, k),
            )
            for k, r in enumerate(reasonings)
        )
        return Decision(int(np.argmax(scores)), cands, "greedy", 1)


# ----------------------------------------------------------------------------- robomonkey


@STRATEGIES.register("robomonkey")
@dataclass
class RoboMonkeyConfig(StrategyConfig):
    """RoboMonkey: N̂ action samples → Gaussian on the continuous dims, gripper by majority vote →
    K̂ resampled actions → action-verifier argmax. It scales actions only: one reasoning trace per
    decision, the N̂ actions all conditioned on it (the paper: "RoboMonkey scales only actions").

    Attributes:
        initial_samples: N̂ (2 for E-CoT in the paper).
        resamples: K̂ (10 for E-CoT in the paper).
        reasoning: `shared` (one trace per decision, as published) or `independent` (N̂
            independent (trace, action) pairs: the Gaussian then also spans reasoning diversity).
        gripper_dims: action dimensions decided by majority vote (default: the last one).
        gripper_range: (a, b), the two gripper values; the vote's threshold is their midpoint and
            it outputs one of them. Null: the policy's `gripper_range` (LIBERO's (-1, 1) when the
            policy has none).
        jitter: added to the covariance diagonal (N̂ = 2 gives a rank-1 covariance).
    """

    calls = ("action_verifier",)
    sample_terms = (("initial_samples",), ("resamples",))
    initial_samples: int = knob(2, ge=1, doc="N̂ initial policy samples")
    resamples: int = knob(10, ge=1, doc="K̂ actions resampled from the fitted Gaussian")
    reasoning: Literal["shared", "independent"] = "shared"
    gripper_dims: tuple[int, ...] = (-1,)
    gripper_range: tuple[float, float] | None = None
    jitter: float = knob(1e-6, ge=0.0, doc="covariance ridge")

    def __post_init__(self) -> None:
        if self.gripper_range is not None and (len(self.gripper_range) != 2 or self.gripper_range[0] == self.gripper_range[1]):
            raise ValueError(f"gripper_range: two distinct values (open, closed), got {self.gripper_range}")

    def build(self, **context: object) -> Strategy:
        return RoboMonkeyStrategy(self)


DEFAULT_GRIPPER_RANGE = (-1.0, 1.0)
"""LIBERO's gripper command values (open -1, closed +1): the range a policy without one gets."""


def gripper_range_of(policy: object, override: tuple[float, float] | None = None) -> tuple[float, float]:
    """The two gripper values of a policy's action space: `override`, else the policy's
    `gripper_range` attribute, else LIBERO's (-1, 1)."""
    rng = override if override is not None else getattr(policy, "gripper_range", None)
    lo, hi = rng if rng is not None else DEFAULT_GRIPPER_RANGE
    return float(lo), float(hi)


def majority_vote(values: np.ndarray, gripper_range: tuple[float, float] = DEFAULT_GRIPPER_RANGE) -> float:
    """Majority over gripper values split at the midpoint of `gripper_range`; returns the winning
    side's end of the range. A tie keeps the first sample's side."""
    lo, hi = sorted(gripper_range)
    high = np.asarray(values, dtype=np.float64) > (lo + hi) / 2
    n_high = int(high.sum())
    side = bool(high[0]) if 2 * n_high == len(high) else 2 * n_high > len(high)
    return hi if side else lo


def gaussian_resample(
    actions: np.ndarray, k: int, gripper_dims: Sequence[int], jitter: float, rng: np.random.Generator,
    gripper_range: tuple[float, float] = DEFAULT_GRIPPER_RANGE,
) -> np.ndarray:
    """K̂ actions from a Gaussian fitted to the continuous dims; gripper dims by majority vote."""
    if actions.ndim != 2:
        raise ValueError(f"robomonkey needs single actions of shape (n, D), got {actions.shape}")
    d = actions.shape[1]
    grip = sorted({g % d for g in gripper_dims})
    cont = [i for i in range(d) if i not in grip]
    out = np.empty((k, d), dtype=np.float64)
    if cont:
        x = actions[:, cont].astype(np.float64)
        mu = x.mean(axis=0)
        cov = np.cov(x, rowvar=False) if len(x) > 1 else np.zeros((len(cont), len(cont)))
        cov = np.atleast_2d(cov) + jitter * np.eye(len(cont))
        out[:, cont] = rng.multivariate_normal(mu, cov, size=k, method="eigh")
    for g in grip:
        out[:, g] = majority_vote(actions[:, g], gripper_range)
    return out.astype(actions.dtype, copy=False)


class RoboMonkeyStrategy(Strategy):
    config: RoboMonkeyConfig
    requires = ("action_verifier",)

    def decide(self, ctx: StepContext) -> Decision:
        cfg = self.config
        prompt = Prompt(ctx.instruction)
        if cfg.reasoning == "shared":
            trace = ctx.calls.sample_reasoning(ctx.obs, prompt, 1, ctx.rng)[0]
            reasonings = [trace] * cfg.initial_samples
            initial = ctx.calls.sample_actions(ctx.obs, prompt, trace, cfg.initial_samples, ctx.rng)
        else:
            reasonings = ctx.calls.sample_reasoning(ctx.obs, prompt, cfg.initial_samples, ctx.rng)
            initial = np.stack([ctx.calls.sample_actions(ctx.obs, prompt, r, 1, ctx.rng)[0] for r in reasonings])
        grip = gripper_range_of(ctx.calls.c.policy, cfg.gripper_range)
        resampled = gaussian_resample(initial, cfg.resamples, cfg.gripper_dims, cfg.jitter, ctx.rng, grip)
        s_a = ctx.calls.score_actions(ctx.obs, ctx.instruction, None, resampled)
        assert s_a is not None  # `requires` guarantees an action verifier
        # Each resampled action is attributed to the reasoning of its nearest initial sample.
        nearest = np.argmin(((resampled[:, None, :] - initial[None, :, :]) ** 2).sum(-1), axis=1)
        cands = tuple(
            Candidate(JointPair(reasonings[int(nearest[k])], resampled[k], 1, k), None, float(s_a[k]), None, float(s_a[k]),
                      ctx.calls.failures(None, resampled, k))
            for k in range(len(resampled))
        )
        return Decision(int(np.argmax(s_a)), cands, "greedy", 1)
