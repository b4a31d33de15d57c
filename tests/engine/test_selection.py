"""Algorithm 1's selection logic, pinned down with scripted components (example and property tests)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from etts.engine.scoring import sigmoid
from etts.engine.strategies import EttsConfig
from etts.engine.tts_policy import TTSPolicy
from etts.verifiers.scripted import FixedActionVerifier, FixedAdvisor, FixedReasoningVerifier
from tests.conftest import RecordingPolicy, make_obs

unit = st.floats(min_value=0.01, max_value=0.99)
logit = st.floats(min_value=-5.0, max_value=5.0)


def make_tts(s_c, s_a, advisor=True, seed=0, **knobs):
    cfg = EttsConfig(interval=1, verify_first_step=True, **knobs)
    policy = RecordingPolicy()
    rv = FixedReasoningVerifier(s_c)
    av = FixedActionVerifier(s_a)
    adv = FixedAdvisor("feedback {n}: aim at the red block.") if advisor else None
    tts = TTSPolicy(policy, cfg.build(), rv, av, adv, seed=seed)
    tts.reset(seed)
    return tts, policy, rv, av, adv


@settings(max_examples=60, deadline=None)
@given(s_c=st.lists(unit, min_size=1, max_size=5), s_a=st.lists(logit, min_size=1, max_size=7),
       n=st.integers(1, 6), m=st.integers(1, 5), seed=st.integers(0, 2**16))
def test_eps0_eta0_executes_argmax_of_first_batch(s_c, s_a, n, m, seed):
    tts, policy, rv, av, _ = make_tts(s_c, s_a, epsilon=0.0, threshold=0.0, action_samples=n, reasoning_samples=m, seed=seed)
    rec = tts.step(make_obs())
    d = rec.decision
    assert d.batches == 1 and rec.calls["reasoning_samples"] == 1
    assert d.mode == "greedy"
    expected_scores = s_c[0] * sigmoid(np.array([s_a[k % len(s_a)] for k in range(n)]))
    assert d.executed == int(np.argmax(expected_scores))
    assert np.isclose(d.candidates[d.executed].score, expected_scores.max())
    assert len(d.feedback) == 0 and rec.calls.get("feedback", 0) == 0


@settings(max_examples=60, deadline=None)
@given(s_c=st.lists(unit, min_size=1, max_size=5), s_a=st.lists(logit, min_size=1, max_size=7),
       n=st.integers(1, 5), m=st.integers(1, 6), feedback=st.booleans(), eta=st.floats(1.0, 3.0))
def test_eta_ge_1_samples_all_batches_and_falls_back(s_c, s_a, n, m, feedback, eta):
    tts, policy, rv, av, adv = make_tts(
        s_c, s_a, epsilon=0.0, threshold=eta, action_samples=n, reasoning_samples=m, feedback=feedback
    )
    rec = tts.step(make_obs())
    d = rec.decision
    assert d.batches == m and d.mode == "fallback"
    assert rec.calls["reasoning_samples"] == m and rec.calls["action_samples"] == m * n
    assert rec.calls.get("feedback", 0) == (m if feedback else 0)
    assert len(adv.log) == (m if feedback else 0)
    # fallback = argmax over the per-batch bests = argmax over all candidates (first on ties)
    scores = np.array([c.score for c in d.candidates])
    bests = [max(range(b * n, (b + 1) * n), key=lambda k: (scores[k], -k)) for b in range(m)]
    want = max(bests, key=lambda k: (scores[k], -k))
    assert d.executed == want


def test_eps1_explores_uniformly_within_first_batch():
    n, trials = 5, 4000
    counts = np.zeros(n)
    tts, *_ = make_tts([0.5], [0.0, 1.0, 2.0, 3.0, 4.0], epsilon=1.0, threshold=0.0, action_samples=n,
                       reasoning_samples=3)
    for _ in range(trials):
        rec = tts.step(make_obs())
        assert rec.decision.mode == "explore" and rec.decision.batches == 1
        assert rec.decision.pair.batch == 1
        counts[rec.decision.executed] += 1
    expected = trials / n
    chi2 = float(((counts - expected) ** 2 / expected).sum())
    assert chi2 < 18.47  # chi-square 99.9% quantile, 4 degrees of freedom


def test_feedback_is_latest_only_not_accumulated():
    tts, policy, *_ = make_tts([0.5], [0.0], epsilon=0.0, threshold=1.0, action_samples=2, reasoning_samples=4)
    tts.step(make_obs())
    instr = "put the red block in the blue bowl"
    assert [p.instruction for p in policy.prompts] == [instr] * 4
    assert policy.prompts[0].feedback is None
    for i in range(1, 4):
        p = policy.prompts[i]
        assert p.feedback == f"feedback {i}: aim at the red block."
        assert p.previous_reasoning == f"r{i - 1}"
        assert "feedback 1" not in p.text() or i == 1
    # the actions of batch i are conditioned on the same prompt as its reasoning
    assert policy.action_prompts == policy.prompts


def test_garbage_feedback_is_recorded_and_ignored():
    tts, policy, *_ = make_tts([0.5], [0.0], epsilon=0.0, threshold=1.0, action_samples=1, reasoning_samples=2)
    tts.components.advisor = FixedAdvisor("!!!! ### 12 ;;")
    rec = tts.step(make_obs())
    assert rec.decision.feedback[0].raw == "!!!! ### 12 ;;" and rec.decision.feedback[0].text is None
    assert policy.prompts[1].feedback is None


def test_an_advisor_with_nothing_to_add_records_no_feedback_and_resets_the_prompt():
    class Alternating:
        def __init__(self) -> None:
            self.n = 0

        def feedback(self, *args):
            self.n += 1
            return "aim at the red block instead." if self.n == 1 else None

    tts, policy, *_ = make_tts([0.5], [0.0], epsilon=0.0, threshold=1.0, action_samples=1, reasoning_samples=3)
    tts.components.advisor = Alternating()
    rec = tts.step(make_obs())
    assert [f.text for f in rec.decision.feedback] == ["aim at the red block instead."]  # no unusable record for None
    assert [p.feedback for p in policy.prompts] == [None, "aim at the red block instead.", None]
    assert rec.calls["feedback"] == 3


def test_reasoning_verifier_called_once_per_trace():
    tts, policy, rv, av, _ = make_tts([0.2], [0.0], epsilon=0.0, threshold=0.5, action_samples=7, reasoning_samples=5)
    rec = tts.step(make_obs())
    assert rec.calls["reasoning_verifier"] == policy.n_traces == 5
    assert all(n == 1 for _, n, _ in rv.log)
    assert av.calls == 5 and rec.calls["action_verifier"] == 5 and rec.calls["action_verifier_items"] == 35


def test_accepts_first_batch_above_threshold():
    # batch 1 best = 0.3·σ(0) = 0.15 ≤ η; batch 2 best = 0.9·σ(0) = 0.45 > η = 0.4
    tts, *_ = make_tts([0.3, 0.9, 0.1], [0.0], epsilon=0.0, threshold=0.4, action_samples=3, reasoning_samples=3)
    rec = tts.step(make_obs())
    assert rec.decision.mode == "greedy" and rec.decision.batches == 2 and rec.decision.pair.batch == 2
    assert rec.calls["feedback"] == 1


def test_history_window_holds_last_k_executed_pairs_in_order():
    k = 3
    tts, policy, rv, *_ = make_tts([0.9], [1.0], epsilon=0.0, threshold=0.0, action_samples=2, reasoning_samples=2,
                                   history=k)
    executed = []
    for t in range(8):
        rec = tts.step(make_obs(step=t))
        seen = rv.log[-1][2]
        assert len(seen) <= k
        assert [h.pair.reasoning.text for h in seen] == [p.reasoning.text for p in executed[-k:]]
        executed.append(rec.decision.pair)
        assert len(tts.history) == min(t + 1, k)
    assert [h.step for h in tts.history.entries()] == [5, 6, 7]


def test_history_zero_passes_empty_history():
    tts, policy, rv, *_ = make_tts([0.9], [1.0], epsilon=0.0, threshold=0.0, history=0)
    for t in range(3):
        tts.step(make_obs(step=t))
    assert all(len(h) == 0 for _, _, h in rv.log)


def test_joint_scoring_off_accepts_on_reasoning_score_and_picks_best_action():
    # S_c = 0.5 > η = 0.45 accepts batch 1 although its best joint score 0.5·σ(2) ≈ 0.44 ≤ η
    s_a = [0.0, 2.0, -1.0]
    tts, *_ = make_tts([0.5, 0.99], s_a, epsilon=0.0, threshold=0.45, action_samples=3, reasoning_samples=2,
                       joint_scoring=False)
    rec = tts.step(make_obs())
    assert rec.decision.mode == "greedy" and rec.decision.batches == 1 and rec.decision.executed == 1
    tts, *_ = make_tts([0.5, 0.99], s_a, epsilon=0.0, threshold=0.45, action_samples=3, reasoning_samples=2,
                       joint_scoring=True)
    rec = tts.step(make_obs())
    assert rec.decision.batches == 2


def test_joint_scoring_off_fallback_prefers_reasoning_score_first():
    # batch 1: S_c = 0.3, best σ(5); batch 2: S_c = 0.35, best σ(-3). Joint would pick batch 1
    # (0.3·0.993 > 0.35·0.047); hierarchical picks the better reasoning (batch 2), then its best action.
    tts, *_ = make_tts([0.3, 0.35], [5.0, 4.0, -3.0, -4.0], epsilon=0.0, threshold=0.9, action_samples=2,
                       reasoning_samples=2, joint_scoring=False)
    d = tts.step(make_obs()).decision
    assert d.mode == "fallback" and d.pair.batch == 2 and d.pair.index == 0
    tts, *_ = make_tts([0.3, 0.35], [5.0, 4.0, -3.0, -4.0], epsilon=0.0, threshold=0.9, action_samples=2,
                       reasoning_samples=2, joint_scoring=True)
    d = tts.step(make_obs()).decision
    assert d.mode == "fallback" and d.pair.batch == 1 and d.pair.index == 0


def test_skip_last_feedback_saves_the_unused_call():
    tts, *_ = make_tts([0.1], [0.0], epsilon=0.0, threshold=1.0, reasoning_samples=3, action_samples=1,
                       skip_last_feedback=True)
    assert tts.step(make_obs()).calls["feedback"] == 2


def test_fixed_seed_reproduces_run_exactly():
    def run(seed):
        tts, *_ = make_tts([0.2, 0.6, 0.4], [0.5, -1.0, 2.0], seed=seed, epsilon=0.3, threshold=0.35,
                           action_samples=3, reasoning_samples=4)
        out = []
        for t in range(20):
            d = tts.step(make_obs(step=t)).decision
            out.append((d.mode, d.executed, d.batches, d.action.tobytes()))
        return out

    assert run(7) == run(7)
    assert run(7) != run(8)


def test_interval_and_base_steps_between_decisions():
    cfg = EttsConfig(interval=3, reasoning_samples=2, action_samples=2)
    policy = RecordingPolicy()
    tts = TTSPolicy(policy, cfg.build(), FixedReasoningVerifier([0.9]), FixedActionVerifier([1.0]), None)
    tts.reset(0)
    flags = [tts.step(make_obs(step=t)).is_decision_step for t in range(10)]
    assert flags == [False, False, False, True, False, False, True, False, False, True]
    assert tts.last_record is not None and tts.last_record.mode == "greedy"
    assert policy.resets == 1


# χ² critical values at p = 0.001 (df -> value), so a correct rule fails one seed in a thousand
CHI2_999 = {1: 10.828, 2: 13.816, 3: 16.266, 4: 18.467, 5: 20.515}


def _chi2(observed: list[int], probs: list[float]) -> float:
    n = sum(observed)
    return sum((o - n * p) ** 2 / (n * p) for o, p in zip(observed, probs, strict=True))


def _explore_batches(scope: str, eps: float, m: int, decisions: int) -> list[int]:
    """Per decision: the batch that explored, or 0 for a fallback (every batch below η)."""
    tts, *_ = make_tts([0.05], [0.0], advisor=False, seed=7, epsilon=eps, threshold=0.99, action_samples=2,
                       reasoning_samples=m, epsilon_scope=scope)
    out = []
    for t in range(decisions):
        d = tts.step(make_obs(step=t)).decision
        assert d.mode in ("explore", "fallback")
        out.append(d.batches if d.mode == "explore" else 0)
    return out


def test_epsilon_per_batch_frequencies_match_algorithm_1():
    """`epsilon_scope: batch`: batch k explores with probability (1-ε)^(k-1)·ε; all M rejected: (1-ε)^M."""
    eps, m, n = 0.2, 4, 3000
    got = _explore_batches("batch", eps, m, n)
    probs = [(1 - eps) ** m] + [(1 - eps) ** (k - 1) * eps for k in range(1, m + 1)]
    observed = [got.count(k) for k in range(m + 1)]
    assert _chi2(observed, probs) < CHI2_999[m]
    assert abs(1 - observed[0] / n - (1 - (1 - eps) ** m)) < 0.04  # ≈ 59% of the decisions are random pairs


def test_epsilon_per_decision_frequencies():
    """`epsilon_scope: decision`: one draw per decision, so it explores with probability ε, at batch 1 only."""
    eps, m, n = 0.2, 4, 3000
    got = _explore_batches("decision", eps, m, n)
    assert set(got) <= {0, 1}
    assert _chi2([got.count(0), got.count(1)], [1 - eps, eps]) < CHI2_999[1]


def test_epsilon_scope_decision_keeps_batch_one_identical():
    """Both scopes draw u at the first batch the same way: an accepting first batch decides alike."""
    a, *_ = make_tts([0.9], [3.0], advisor=False, seed=3, epsilon=0.3, threshold=0.1, epsilon_scope="batch")
    b, *_ = make_tts([0.9], [3.0], advisor=False, seed=3, epsilon=0.3, threshold=0.1, epsilon_scope="decision")
    for t in range(50):
        da, db = a.step(make_obs(step=t)).decision, b.step(make_obs(step=t)).decision
        assert (da.mode, da.executed) == (db.mode, db.executed)


def test_a_step_spanning_a_chunk_decides_when_any_of_its_steps_is_a_decision_step():
    cfg = EttsConfig(interval=10, reasoning_samples=2, action_samples=2)
    tts = TTSPolicy(RecordingPolicy(), cfg.build(), FixedReasoningVerifier([0.9]), FixedActionVerifier([1.0]), None)
    tts.reset(0)
    flags = [tts.step(make_obs(step=5 * k), span=5).is_decision_step for k in range(6)]
    assert flags == [False, False, True, False, True, False]  # chunks [10, 15) and [20, 25)
    assert tts.t == 30 and [r for r in (tts.last_record.step,)] == [25]


def test_minmax_batch_with_one_failed_action_score_still_accepts_its_best():
    """A non-finite action score is a failure of that candidate alone: the batch's other
    candidates keep finite scores under `minmax` and its best is accepted."""
    tts, *_ = make_tts([0.9], [float("nan"), 1.0, 3.0], epsilon=0.0, threshold=0.5, action_samples=3,
                       reasoning_samples=2, normalizer="minmax")
    rec = tts.step(make_obs())
    cands = rec.decision.candidates
    assert rec.decision.mode == "greedy" and rec.decision.batches == 1
    assert rec.decision.executed == 2 and cands[2].score == 0.9
    assert [c.s_a_hat for c in cands] == [0.0, 0.0, 1.0]
    assert "action_verifier" in cands[0].failures and not cands[2].failures
