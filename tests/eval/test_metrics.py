"""Metrics: Wilson intervals against published values, AUROC, reliability, per-arm summaries."""

from __future__ import annotations

import numpy as np
import pytest

from etts.eval.report.diagnostics import auroc, reliability
from etts.eval.report.metrics import add_relative, relative_change, summarize, wilson_interval
from etts.eval.store.rows import EpisodeRow, StepRow, StepStat


@pytest.mark.parametrize(
    ("k", "n", "lo", "hi"),
    [
        # Newcombe (1998), Table I, method 3 (Wilson score without continuity correction)
        (81, 263, 0.2553, 0.3662),
        (15, 148, 0.0624, 0.1605),
        (0, 20, 0.0, 0.1611),
        (1, 29, 0.0061, 0.1718),
        # and the textbook symmetric case
        (5, 10, 0.2366, 0.7634),
    ],
)
def test_wilson_interval_matches_known_values(k, n, lo, hi):
    a, b = wilson_interval(k, n)
    assert a == pytest.approx(lo, abs=6e-5) and b == pytest.approx(hi, abs=6e-5)


def test_wilson_interval_edges():
    assert wilson_interval(0, 0) == (0.0, 1.0)
    lo, hi = wilson_interval(10, 10)
    assert hi == 1.0 and 0.69 < lo < 0.73


def test_auroc_known_cases():
    y = np.array([0, 0, 1, 1], dtype=bool)
    assert auroc(np.array([0.1, 0.2, 0.8, 0.9]), y) == 1.0
    assert auroc(np.array([0.9, 0.8, 0.2, 0.1]), y) == 0.0
    assert auroc(np.array([0.5, 0.5, 0.5, 0.5]), y) == 0.5
    # one positive ranked below one negative: 3 of 4 pairs ordered
    assert auroc(np.array([0.1, 0.6, 0.5, 0.9]), y) == pytest.approx(0.75)
    assert auroc(np.array([0.3, 0.4]), np.array([True, True])) is None


def test_auroc_matches_pairwise_definition():
    rng = np.random.default_rng(0)
    s = rng.integers(0, 5, size=60).astype(float)  # many ties
    y = rng.random(60) < 0.4
    pos, neg = s[y], s[~y]
    pairs = (pos[:, None] > neg[None, :]).mean() + 0.5 * (pos[:, None] == neg[None, :]).mean()
    assert auroc(s, y) == pytest.approx(pairs)


def test_reliability_bins_and_ece():
    s = np.array([0.05, 0.05, 0.95, 0.95])
    y = np.array([0, 0, 1, 1], dtype=bool)
    r = reliability(s, y, bins=10)
    assert r.counts[0] == 2 and r.counts[9] == 2 and r.counts.sum() == 4
    assert r.positive_rate[0] == 0 and r.positive_rate[9] == 1
    assert r.ece == pytest.approx(0.05)


def _ep(task, success, steps=10, status="ok", episode=0):
    return EpisodeRow("etts", task, episode, 0, bool(success), steps, status, 1.0)


def _st(is_decision, total_s, calls=None, timings=None):
    return StepStat(bool(is_decision), total_s, calls or {}, timings or {})


def test_summarize_uses_decision_steps_or_all_steps_when_none():
    eps = [_ep("a", 1), _ep("a", 0), _ep("b", 1), _ep("b", 0, status="error")]
    steps = [_st(1, 0.2, {"action_samples": 20, "reasoning_samples": 2, "policy_calls": 4}, {"policy": 0.1, "engine": 0.01}),
             _st(0, 0.01, {"action_samples": 1}), _st(1, 0.4, {"action_samples": 40, "reasoning_samples": 2})]
    s = summarize("etts", eps, steps)
    assert (s.episodes, s.successes, s.errors) == (3, 2, 1)
    assert s.per_task == {"a": [1, 2], "b": [1, 1]}
    assert s.latency_scope == "decision" and s.decisions == 2
    assert s.decision_latency_mean == pytest.approx(0.3)
    assert s.samples_per_decision == 30 and s.reasoning_samples_per_decision == 2
    assert s.step_latency_mean == pytest.approx(0.61 / 3)
    assert s.component_ms["policy"] == pytest.approx(50.0)
    base = summarize("base", eps[:2], [_st(0, 0.01, {"action_samples": 1}), _st(0, 0.03, {"action_samples": 1})])
    assert base.latency_scope == "all steps" and base.decision_latency_mean == pytest.approx(0.02)
    assert base.decision_latency_p95 == pytest.approx(0.029)


def test_relative_gain_and_latency_against_baseline():
    base = summarize("base", [_ep("a", 1), _ep("a", 0), _ep("a", 0), _ep("a", 0)], [_st(0, 0.1)])
    etts = summarize("etts", [_ep("a", 1), _ep("a", 0)], [_st(1, 0.15)])
    add_relative([base, etts], "base")
    assert etts.rel_sr_gain == pytest.approx(1.0)  # 25% -> 50%
    assert etts.rel_latency_increase == pytest.approx(0.5)
    assert base.rel_sr_gain is None and etts.baseline == "base"
    assert relative_change(1.0, 0.0) is None


def test_critique_stats_count_critiques_that_restate_or_change_the_trace():
    from etts.eval.report.diagnostics import critique_stats

    def trace(sub, move):
        return {"text": f"TASK: t PLAN: p SUBTASK: {sub} MOVE: {move}", "format": "ecot"}

    def step(arm, traces, batches, feedback):
        return StepRow.from_record({"is_decision_step": True, "mode": "fallback", "reasonings": traces,
                                    "candidates": [{"batch": b, "index": 0, "reasoning_id": k} for k, b in enumerate(batches)],
                                    "feedback": [{"batch": b, "text": t} for b, t in feedback]}, arm=arm)

    rows = [
        step("etts", [trace("pick up the milk", "move down"), trace("move to the basket", "move left")], [1, 2],
             [(1, "The robot should pick up the milk. The gripper should move down."),  # restates
              (2, "The subtask is wrong: the robot should place the milk in the basket, "
                  "not move to the basket. The gripper should move down, not move left.")]),
        step("etts", [trace("a", "b")], [1], [(1, "Free text from some other advisor.")]),
        step("etts", [trace("a", "b")], [1], []),
        step("etts", [trace("pick up the milk.", "move down.")], [1],  # a VLA's full stops
             [(1, "The robot should pick up the milk. The gripper should move down.")]),
        step("base", [], [], []),
    ]
    (st,) = critique_stats(rows)
    assert (st.arm, st.decisions, st.critiques, st.templated, st.restate_both, st.new_subtask) == ("etts", 3, 4, 3, 2, 1)
    assert st.row()[-2:] == ["67%", "33%"]
