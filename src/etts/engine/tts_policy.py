"""`TTSPolicy`: a reasoning policy wrapped with verifiers, advisor and a strategy — itself a Policy."""

from __future__ import annotations

import time

import numpy as np

from etts.engine.history import HistoryBuffer
from etts.engine.meter import Components, Meter, MeteredCalls
from etts.engine.strategies import BaseStrategy, StepContext, Strategy, base_sample
from etts.protocols import ActionVerifier, FeedbackAdvisor, ReasoningPolicy, ReasoningVerifier
from etts.types import Decision, Observation, StepRecord


class MissingComponentError(ValueError):
    """A strategy needs a component (verifier, advisor) that was not configured."""


class TTSPolicy:
    """Wraps a reasoning policy so that every Δ-th step is a verified test-time-scaled decision.

    Usable anywhere a `Policy` is: `reset()`, then `act(obs)` per control step. `last_record`
    holds the `StepRecord` of the latest step.

    Args:
        policy: the reasoning VLA.
        strategy: the decision strategy (its config supplies Δ, K and the in-between behaviour).
        reasoning_verifier: V_c, or None to switch reasoning verification off (S_c = 1).
        action_verifier: V_a, or None to switch action verification off (Ŝ_a = 1).
        advisor: feedback advisor, or None to switch feedback off.
        seed: seed for the generator driving sampling and selection; `reset(seed)` overrides it.
    """

    def __init__(
        self,
        policy: ReasoningPolicy,
        strategy: Strategy,
        reasoning_verifier: ReasoningVerifier | None = None,
        action_verifier: ActionVerifier | None = None,
        advisor: FeedbackAdvisor | None = None,
        seed: int = 0,
    ) -> None:
        self.components = Components(policy, reasoning_verifier, action_verifier, advisor)
        for name in strategy.requires:
            if getattr(self.components, name) is None:
                raise MissingComponentError(
                    f"strategy '{strategy.name}' needs a {name.replace('_', ' ')}; configure `{name}:`"
                )
        if (getattr(strategy.config, "normalizer", None) == "calibrated" and action_verifier is not None
                and getattr(action_verifier, "calibration", None) is None):
            raise MissingComponentError(
                f"strategy '{strategy.name}' has normalizer: calibrated but its action verifier has no calibration; "
                "fit one with `etts train calibrate-action-verifier --model DIR --data PAIRS.npz` (it writes "
                "DIR/calibration.json) or choose another normalizer")
        self.strategy = strategy
        self.seed = seed
        self.history = HistoryBuffer(strategy.config.history)
        self.rng = np.random.default_rng(seed)
        self.t = 0
        self.last_record: StepRecord | None = None
        self._last_executed: Decision | None = None
        self._rows: int | None = None  # control steps the latest returned action covered

    @property
    def policy(self) -> ReasoningPolicy:
        return self.components.policy

    def reset(self, seed: int | None = None) -> None:
        """Starts a new episode: clears the history, restarts the step count, reseeds."""
        self.rng = np.random.default_rng(self.seed if seed is None else seed)
        self.history.clear()
        self.t = 0
        self.last_record = None
        self._last_executed = None
        self._rows = None
        self.policy.reset()

    def is_decision_step(self, t: int) -> bool:
        """Algorithm 1 verifies at t = Δ, 2Δ, ...; steps before and between use the base sample."""
        if isinstance(self.strategy, BaseStrategy):
            return False
        cfg = self.strategy.config
        return t % cfg.interval == 0 and (t > 0 or cfg.verify_first_step)

    def act(self, obs: Observation) -> np.ndarray:
        """Returns the action (or chunk) to execute for `obs`."""
        return self.step(obs).decision.action

    def expected_span(self) -> int:
        """Control steps the next returned action will cover: the policy's declared
        `action_horizon`, else the rows of the latest action it returned, else 1."""
        horizon = getattr(self.policy, "action_horizon", None)
        if isinstance(horizon, int) and horizon >= 1:
            return horizon
        return self._rows or 1

    def step(self, obs: Observation, span: int | None = None) -> StepRecord:
        """Decides one control step and returns its full record.

        Δ counts control steps, not policy calls: a call is a decision step when any of the
        control steps its action covers is one (t = Δ, 2Δ, ...), and the step count advances by
        the steps covered. So a policy returning chunks of H actions is verified at the call
        covering each multiple of Δ, as `etts serve` verifies the reply covering it.

        Args:
            obs: the observation.
            span: control steps the returned action covers (a served reply's chunk: the action
                held, or the policy's chunk). None: the action's own rows (an (H, D) chunk covers
                H steps, one action covers 1), anticipated by `expected_span` for the decision.
        """
        t0 = time.perf_counter()
        meter = Meter()
        ctx = StepContext(obs, obs.instruction, self.history.entries(), self.rng, MeteredCalls(self.components, meter))
        window = self.expected_span() if span is None else max(span, 1)
        decide = any(self.is_decision_step(self.t + k) for k in range(window))
        if decide:
            decision = self.strategy.decide(ctx)
            self.history.push(decision.pair, obs, self.t)
        else:
            hint = None
            if self.strategy.config.between == "reuse_reasoning" and self._last_executed is not None:
                hint = self._last_executed.pair
            decision = base_sample(ctx, hint)
        if decide or self._last_executed is None:
            self._last_executed = decision
        total = time.perf_counter() - t0
        timings = dict(meter.timings)
        timings["total"] = total
        timings["engine"] = max(total - meter.model_time(), 0.0)
        record = StepRecord(
            step=self.t,
            decision=decision,
            is_decision_step=decide,
            calls=dict(meter.calls),
            timings=timings,
            instruction=obs.instruction,
        )
        rows = _rows(decision.action)
        self._rows = rows
        self.t += rows if span is None else max(span, 1)
        self.last_record = record
        return record


def _rows(action: np.ndarray) -> int:
    """Control steps an action covers: the rows of an (H, D) chunk, else 1."""
    a = np.asarray(action)
    return int(a.shape[0]) if a.ndim > 1 and a.shape[0] > 0 else 1
