"""Verifier failures: flagged or non-finite scores reach the candidates, the step record and its counts."""

from __future__ import annotations

import numpy as np

from etts.backends.base import BackendError, VLMBackend, YesNo
from etts.engine.strategies import BestOfNConfig, EttsConfig, RoboMonkeyConfig
from etts.engine.tts_policy import TTSPolicy
from etts.eval.store.records import record_dict
from etts.eval.store.rows import StepRow
from etts.types import Scores
from etts.verifiers.scripted import FixedActionVerifier, FixedReasoningVerifier
from etts.verifiers.vlm import VLMReasoningVerifier, VLMReasoningVerifierConfig
from tests.conftest import RecordingPolicy, make_obs


class _Answers(VLMBackend):
    """Yes/no answers from a script (to test our side of the backend protocol), or an engine error."""

    def __init__(self, answers: list[YesNo] | None = None, error: Exception | None = None) -> None:
        self.answers, self.error, self.i = answers or [], error, 0

    def score_yes_no(self, convs):
        if self.error:
            raise self.error
        out = [self.answers[(self.i + k) % len(self.answers)] for k in range(len(convs))]
        self.i += len(convs)
        return out

    def generate(self, convs, max_new_tokens=64, temperature=0.0, seed=0):
        return [""] * len(convs)


def _step(tts: TTSPolicy):
    tts.reset(3)
    return tts.step(make_obs())


def test_an_answer_without_yes_or_no_is_a_recorded_failure_not_a_crash():
    answers = [YesNo(0.3, 0.3, 0.7), YesNo(0.0, 0.0, 0.0, ok=False, note="no yes/no answer token")]
    verifier = VLMReasoningVerifier(VLMReasoningVerifierConfig(examples=[]), _Answers(answers))
    cfg = EttsConfig(reasoning_samples=4, action_samples=2, threshold=0.99, epsilon=0.0, feedback=False,
                     interval=1, verify_first_step=True)
    rec = _step(TTSPolicy(RecordingPolicy(), cfg.build(), verifier, None, None))
    assert rec.decision.mode == "fallback" and len(rec.decision.candidates) == 8
    bad = [c for c in rec.decision.candidates if not c.s_c_ok]
    assert [c.pair.batch for c in bad] == [2, 2, 4, 4]  # every other trace, both its actions
    assert all(c.s_c == 0.0 and c.score == 0.0 and c.failures == {"reasoning_verifier": "no yes/no answer token"}
               for c in bad)
    assert all(c.s_a_ok for c in rec.decision.candidates)
    assert rec.calls["reasoning_verifier_failures"] == 2
    row = StepRow.from_record(record_dict(rec))
    assert [c.s_c_ok for c in row.candidates] == [c.s_c_ok for c in rec.decision.candidates]
    assert {c.s_c_note for c in row.candidates if not c.s_c_ok} == {"no yes/no answer token"}
    assert row.failures() == {"reasoning_verifier": 2, "action_verifier": 0, "feedback": 0}


def test_a_backend_error_with_on_error_fail_fails_the_batch_and_says_why():
    verifier = VLMReasoningVerifier(VLMReasoningVerifierConfig(examples=[], on_error="fail"),
                                    _Answers(error=BackendError("server at 127.0.0.1:9 refused")))
    rec = _step(TTSPolicy(RecordingPolicy(), BestOfNConfig(samples=3, interval=1, verify_first_step=True).build(),
                          verifier, None, None))
    assert all(not c.s_c_ok and "refused" in c.failures["reasoning_verifier"] for c in rec.decision.candidates)
    assert record_dict(rec)["candidates"][0]["s_c_note"].startswith("BackendError: server")


def test_non_finite_action_scores_are_failures_ranked_last():
    av = FixedActionVerifier([float("nan"), 2.0, float("inf")])
    cfg = RoboMonkeyConfig(initial_samples=2, resamples=6, interval=1, verify_first_step=True)
    rec = _step(TTSPolicy(RecordingPolicy(), cfg.build(), None, av, None))
    cands = rec.decision.candidates
    assert [c.s_a_ok for c in cands] == [False, True, False] * 2
    assert cands[0].s_a == -np.inf and cands[0].failures["action_verifier"].startswith("non-finite score nan")
    assert cands[rec.decision.executed].s_a == 2.0 and rec.calls["action_verifier_failures"] == 4
    d = record_dict(rec)["candidates"][2]
    assert d["s_a_ok"] is False and d["s_a"] == -1e308 and "inf" in d["s_a_note"]


def test_a_verifier_may_flag_its_own_failures_with_scores():
    class Flagging(FixedReasoningVerifier):
        def score(self, obs, instruction, reasonings, history):
            v = super().score(obs, instruction, reasonings, history)
            return Scores(v, np.array([k != 1 for k in range(len(v))]), tuple("" if k != 1 else "judge said maybe"
                                                                                for k in range(len(v))))

    rec = _step(TTSPolicy(RecordingPolicy(), BestOfNConfig(samples=3, interval=1, verify_first_step=True).build(),
                          Flagging([0.5, 0.95, 0.6]), None, None))
    cands = rec.decision.candidates
    assert [c.s_c for c in cands] == [0.5, 0.0, 0.6] and rec.decision.executed == 2  # the flagged 0.95 is not picked
    assert cands[1].failures == {"reasoning_verifier": "judge said maybe"}


def test_history_pairs_count_only_what_a_component_read():
    """`history_pairs` counts the pairs of H_t that the verifier and advisor read: a component
    whose `uses_history` is false reads none, however long the window."""
    from etts.verifiers.scripted import FixedAdvisor, TabletopAdvisorOracle, TabletopReasoningOracle

    class Blind(FixedReasoningVerifier):
        uses_history = False

    cfg = EttsConfig(reasoning_samples=2, action_samples=1, threshold=1.0, epsilon=0.0, history=3,
                     interval=1, verify_first_step=True)

    def pairs(verifier, advisor):  # type: ignore[no-untyped-def]
        tts = TTSPolicy(RecordingPolicy(), cfg.build(), verifier, FixedActionVerifier([0.0]), advisor)
        tts.reset(0)
        return [tts.step(make_obs(t)).calls.get("history_pairs", 0) for t in range(4)]

    assert pairs(FixedReasoningVerifier([0.5]), None) == [0, 2, 4, 6]  # 2 traces × the window
    assert pairs(Blind([0.5]), FixedAdvisor("x")) == [0, 0, 0, 0]
    assert not TabletopReasoningOracle.uses_history and not TabletopAdvisorOracle.uses_history
