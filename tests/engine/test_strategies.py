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
