"""The baselines: best_of_n, robomonkey (Gaussian resampling, majority-vote gripper), base."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from etts.engine.strategies import (
    BaseConfig,
    BestOfNConfig,
    RoboMonkeyConfig,
    gaussian_resample,
    majority_vote,
)
from etts.engine.tts_policy import MissingComponentError, TTSPolicy
from etts.verifiers.scripted import FixedActionVerifier, FixedReasoningVerifier
from tests.conftest import RecordingPolicy, make_obs


def test_best_of_n_scores_n_independent_pairs_by_reasoning_verifier():
    policy = RecordingPolicy()
    rv = FixedReasoningVerifier([0.2, 0.9, 0.5, 0.1])
    tts = TTSPolicy(policy, BestOfNConfig(samples=4, interval=1, verify_first_step=True).build(), rv,
                    FixedActionVerifier([100.0]), None)
    tts.reset(0)
    rec = tts.step(make_obs())
    assert rec.decision.executed == 1 and rec.decision.mode == "greedy"
    assert rec.calls["reasoning_samples"] == 4 and rec.calls["action_samples"] == 4
    assert rec.calls.get("action_verifier", 0) == 0  # score: reasoning (the paper's naive TTS)
    assert rv.log[0][1] == 4 and rv.log[0][2] == ()  # one batched call, no history
    assert [p.feedback for p in policy.prompts] == [None]


def test_best_of_n_requires_reasoning_verifier():
    with pytest.raises(MissingComponentError, match="reasoning verifier"):
        TTSPolicy(RecordingPolicy(), BestOfNConfig().build(), None, None, None)


def test_robomonkey_requires_action_verifier():
    with pytest.raises(MissingComponentError, match="action verifier"):
        TTSPolicy(RecordingPolicy(), RoboMonkeyConfig().build(), None, None, None)


@settings(max_examples=80, deadline=None)
@given(grips=st.lists(st.sampled_from([-1.0, 1.0]), min_size=1, max_size=9), seed=st.integers(0, 1000))
def test_robomonkey_gripper_by_majority_vote(grips, seed):
    rng = np.random.default_rng(seed)
    acts = np.concatenate([rng.normal(size=(len(grips), 6)), np.array(grips)[:, None]], axis=1)
    out = gaussian_resample(acts, 10, (-1,), 1e-6, rng)
    n_close = sum(g > 0 for g in grips)
    if 2 * n_close == len(grips):
        want = grips[0]
    else:
        want = 1.0 if 2 * n_close > len(grips) else -1.0
    assert np.all(out[:, -1] == want)


def test_majority_vote_tie_keeps_first_sample():
    assert majority_vote(np.array([1.0, -1.0])) == 1.0
    assert majority_vote(np.array([-1.0, 1.0])) == -1.0


def test_majority_vote_on_plus_minus_one_grippers():
    """LIBERO's gripper: -1 / +1, threshold 0; the vote returns one of the two values."""
    assert majority_vote(np.array([0.9, 0.2, -0.7]), (-1.0, 1.0)) == 1.0
    assert majority_vote(np.array([-0.9, -0.2, 0.7]), (-1.0, 1.0)) == -1.0


def test_majority_vote_on_unit_interval_grippers():
    """Bridge / E-CoT grippers in [0, 1]: threshold 0.5 (a sign vote would call both samples closed)."""
    assert majority_vote(np.array([0.0078, 0.996, 0.02]), (0.0, 1.0)) == 0.0
    assert majority_vote(np.array([0.996, 0.97, 0.0078]), (0.0, 1.0)) == 1.0
    assert majority_vote(np.array([0.0078, 0.996]), (0.0, 1.0)) == 0.0  # a tie keeps the first sample's side
    rng = np.random.default_rng(0)
    acts = np.concatenate([rng.normal(size=(3, 6)), np.array([[0.1], [0.2], [0.9]])], axis=1)
    out = gaussian_resample(acts, 5, (-1,), 1e-6, rng, (0.0, 1.0))
    assert np.all(out[:, -1] == 0.0)


class UnitGripperPolicy(RecordingPolicy):
    """A policy whose action space puts the gripper in [0, 1] (as Bridge E-CoT decodes it)."""

    gripper_range = (0.0, 1.0)

    def sample_actions(self, obs, prompt, reasoning, n, rng):
        a = super().sample_actions(obs, prompt, reasoning, n, rng)
        a[:, -1] = np.where(np.arange(n) == 0, 0.0078, 0.996)  # first sample open, the rest closed
        return a


def test_robomonkey_takes_the_gripper_range_from_the_policy():
    av = FixedActionVerifier([0.0, 1.0, 2.0])
    cfg = RoboMonkeyConfig(initial_samples=3, resamples=4, interval=1, verify_first_step=True)
    tts = TTSPolicy(UnitGripperPolicy(), cfg.build(), None, av, None)
    tts.reset(0)
    grips = {float(c.pair.action[-1]) for c in tts.step(make_obs()).decision.candidates}
    assert grips == {1.0}  # 2 of 3 samples above 0.5
    from etts.engine.strategies import gripper_range_of

    assert gripper_range_of(RecordingPolicy()) == (-1.0, 1.0)  # no range: LIBERO's
    assert gripper_range_of(UnitGripperPolicy(), (-2.0, 2.0)) == (-2.0, 2.0)  # the config's wins


def test_robomonkey_scales_only_actions_one_trace_per_decision():
    """The published RoboMonkey: one reasoning trace, N̂ actions conditioned on it."""
    policy = RecordingPolicy()
    av = FixedActionVerifier([0.0, 3.0, 1.0])
    cfg = RoboMonkeyConfig(initial_samples=4, resamples=6, interval=1, verify_first_step=True)
    tts = TTSPolicy(policy, cfg.build(), None, av, None)
    tts.reset(1)
    rec = tts.step(make_obs())
    texts = {c.pair.reasoning.text for c in rec.decision.candidates}
    assert texts == {"r0"} and len(rec.decision.candidates) == 6
    assert rec.calls["reasoning_samples"] == 1 and rec.calls["action_samples"] == 4 and rec.calls["policy_calls"] == 2
    from etts.eval.store.records import record_dict

    assert len(record_dict(rec)["reasonings"]) == 1  # the store holds the one trace once


def test_robomonkey_independent_traces_as_an_option():
    policy = RecordingPolicy()
    cfg = RoboMonkeyConfig(initial_samples=3, resamples=20, interval=1, verify_first_step=True, reasoning="independent")
    tts = TTSPolicy(policy, cfg.build(), None, FixedActionVerifier([0.0]), None)
    tts.reset(1)
    rec = tts.step(make_obs())
    assert rec.calls["reasoning_samples"] == 3 and rec.calls["action_samples"] == 3
    assert {c.pair.reasoning.text for c in rec.decision.candidates} <= {"r0", "r1", "r2"}


def test_robomonkey_gripper_range_config_is_validated():
    from etts.config import ConfigError, parse_component
    from etts.engine.strategies import StrategyConfig

    with pytest.raises(ConfigError, match="gripper_range"):
        parse_component(StrategyConfig, {"type": "robomonkey", "gripper_range": [1.0, 1.0]}, "strategy")
    with pytest.raises(ConfigError, match="strategy.reasoning must be one of"):
        parse_component(StrategyConfig, {"type": "robomonkey", "reasoning": "joint"}, "strategy")


def test_gaussian_resample_matches_moments():
    rng = np.random.default_rng(0)
    base = rng.normal(size=(50, 7)) * np.array([1, 2, 3, 0.5, 0.1, 1, 0]) + np.arange(7)
    base[:, -1] = 1.0
    out = gaussian_resample(base, 20000, (-1,), 0.0, np.random.default_rng(1))
    np.testing.assert_allclose(out[:, :6].mean(0), base[:, :6].mean(0), atol=0.05)
    np.testing.assert_allclose(np.cov(out[:, :6], rowvar=False), np.cov(base[:, :6], rowvar=False), rtol=0.06, atol=0.03)


def test_robomonkey_executes_action_verifier_argmax():
    av = FixedActionVerifier([0.0, 3.0, 1.0, -2.0, 0.5])
    tts = TTSPolicy(RecordingPolicy(), RoboMonkeyConfig(initial_samples=2, resamples=5, interval=1,
                                                         verify_first_step=True).build(), None, av, None)
    tts.reset(3)
    rec = tts.step(make_obs())
    assert rec.decision.executed == 1 and len(rec.decision.candidates) == 5
    assert rec.calls["action_samples"] == 2 and rec.calls["action_verifier"] == 1


def test_base_strategy_never_verifies():
    rv = FixedReasoningVerifier([0.5])
    tts = TTSPolicy(RecordingPolicy(), BaseConfig().build(), rv, FixedActionVerifier([0.0]), None)
    tts.reset(0)
    for t in range(12):
        rec = tts.step(make_obs(step=t))
        assert rec.mode == "base" and not rec.is_decision_step and len(rec.decision.candidates) == 1
    assert rv.log == []
