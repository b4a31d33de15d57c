"""The VLM reasoning verifier and feedback advisor on a tiny Qwen2.5-VL (transformers engine)."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from etts.backends.base import BackendError, VLMBackend, YesNo
from etts.backends.config import OpenAIBackendConfig
from etts.config import ConfigError, parse_component
from etts.protocols import FeedbackAdvisor, ReasoningVerifier
from etts.reasoning.feedback import clean_feedback
from etts.types import HistoryEntry, JointPair, Observation, Reasoning, Rejected
from etts.verifiers.base import AdvisorConfig, ReasoningVerifierConfig
from etts.verifiers.vlm import (
    VLMAdvisorConfig,
    VLMFeedbackAdvisor,
    VLMReasoningVerifier,
    VLMReasoningVerifierConfig,
)
from tests.backends.helpers import backend, image

INSTR = "put the bowl on the plate"


def _obs(seed: int, step: int = 20) -> Observation:
    return Observation(images={"agentview": image(seed, 96)}, state=np.zeros(8, np.float32), instruction=INSTR, step=step)


def _ecot(k: int) -> Reasoning:
    return Reasoning(
        f"TASK: {INSTR}. PLAN: grasp the bowl. MOVE: move {'left ' * (k + 1)}",
        format="ecot",
        fields={"boxes": {"bowl": [20, 30, 90, 100]}, "points": [[50, 60], [80 + 10 * k, 90]]},
    )


def _history(n: int) -> list[HistoryEntry]:
    return [HistoryEntry(JointPair(_ecot(i), np.full(7, 0.1 * i), 1, 0), _obs(100 + i, 10 * i), 10 * i) for i in range(n)]


def _images(msg) -> int:
    return sum(not isinstance(p, str) for p in msg.content)


def _text(msg) -> str:
    return "".join(p for p in msg.content if isinstance(p, str))


@pytest.fixture
def verifier() -> VLMReasoningVerifier:
    return VLMReasoningVerifier(VLMReasoningVerifierConfig(history=2), backend())


def test_registered_config_parses_nested_backend():
    cfg = parse_component(
        ReasoningVerifierConfig,
        {"type": "vlm", "history": 3, "backend": {"type": "openai", "base_url": "http://h:1/v1", "retries": 0}},
        "verifier",
    )
    assert isinstance(cfg, VLMReasoningVerifierConfig) and isinstance(cfg.backend, OpenAIBackendConfig)
    assert cfg.backend.base_url == "http://h:1/v1" and cfg.history == 3
    with pytest.raises(ConfigError, match="verifier.backend.type"):
        parse_component(ReasoningVerifierConfig, {"type": "vlm", "backend": {"type": "gpt"}}, "verifier")
    with pytest.raises(ConfigError, match="verifier.prompt must be one of"):
        parse_component(ReasoningVerifierConfig, {"type": "vlm", "prompt": "visual"}, "verifier")
    adv = parse_component(AdvisorConfig, {"type": "vlm", "backend": "vllm", "max_new_tokens": 40}, "advisor")
    assert isinstance(adv, VLMAdvisorConfig) and adv.backend.type == "vllm"


def test_scores_are_probabilities_from_the_prefix_path(verifier):
    assert isinstance(verifier, ReasoningVerifier)
    before = verifier.backend.stats["prefix_batches"]
    s = verifier.score(_obs(0), INSTR, [_ecot(k) for k in range(4)], _history(3)).values
    assert s.shape == (4,) and np.all((s > 0) & (s < 1))
    assert verifier.backend.stats["prefix_batches"] == before + 1
    assert len(verifier.records) >= 4 and verifier.failures == 0
    assert verifier.score(_obs(0), INSTR, [], ()).shape == (0,)


def test_scores_equal_plain_batch(verifier):
    rs, hist, obs = [_ecot(k) for k in range(3)], _history(2), _obs(1)
    convs = [[verifier.prompt(obs, INSTR, r, hist)] for r in rs]
    plain = np.array([a.p_yes for a in verifier.backend.score_yes_no(convs, use_prefix=False)])
    np.testing.assert_allclose(verifier.score(obs, INSTR, rs, hist), plain, atol=1e-5, rtol=0)


def test_textual_prompt_has_history_images_and_visual_prompt(verifier):
    msg = verifier.prompt(_obs(0), INSTR, _ecot(0), _history(5)[-2:])  # the strategy passes its last K=2
    text = _text(msg)
    assert text.startswith("You are an expert robot task supervisor.")
    assert f'**Overall Objective:**\n"{INSTR}"' in text
    assert "**Recent Action History:**" in text and text.count("Historical observation (step") == 2
    assert "Step 30: Reasoning:" in text and "Step 40: Reasoning:" in text and "Step 20: Reasoning" not in text
    assert _images(msg) == 2 + 1 + 1  # history, current, visual prompt
    plain = Reasoning("TASK: just text", format="text")
    msg0 = verifier.prompt(_obs(0), INSTR, plain, ())
    assert _images(msg0) == 1 and "**Current Observation:**" in _text(msg0) and "**Recent Action History:**" not in _text(msg0)


def test_history_changes_the_score(verifier):
    r = [_ecot(0)]
    a = verifier.score(_obs(0), INSTR, r, ()).values
    b = verifier.score(_obs(0), INSTR, r, _history(2)).values
    assert a[0] != b[0]


def test_spatial_prompt_for_traces_with_examples(tmp_path):
    ex = tmp_path / "ex.png"
    Image.fromarray(image(5, 32)).save(ex)
    cfg = parse_component(ReasoningVerifierConfig, {"type": "vlm", "history": 1, "examples": [
        {"instruction": "open the drawer", "image": str(ex), "answer": "no"}]}, "verifier")
    v = VLMReasoningVerifier(cfg, backend())
    trace = Reasoning("<depth_3> [[10, 20], [200, 100]]", format="molmoact", fields={"points": [[10, 20], [200, 100]]})
    msg = v.prompt(_obs(0), INSTR, trace, _history(1))
    text = _text(msg)
    assert "We draw the robot's reasoning on the image with points and lines." in text
    assert "**Example 1:**\nInstruction: open the drawer\nObservation: " in text and "Answer: no" in text
    assert "**Recent History (optional):**" in text and text.count("Reasoning Trace:") == 1
    assert _images(msg) == 1 + 1 + 1  # example, current (trace drawn), one history
    drawn = [p for p in msg.content if not isinstance(p, str)][1]
    assert not np.array_equal(drawn, _obs(0).image)  # the trace is drawn on the observation
    s = v.score(_obs(0), INSTR, [trace, _ecot(1)], _history(1)).values
    assert s.shape == (2,) and np.all((s > 0) & (s < 1))


class _Scripted(VLMBackend):
    """Answers from a script — only to test how the verifier treats failed answers."""

    def __init__(self, answers=None, error=None):
        self.answers, self.error, self.texts = answers, error, ["   "]

    def score_yes_no(self, convs):
        if self.error:
            raise self.error
        return self.answers[: len(convs)]

    def generate(self, convs, max_new_tokens=64, temperature=0.0, seed=0):
        if self.error:
            raise self.error
        return self.texts * len(convs)


def test_unusable_answers_score_zero_and_are_recorded():
    v = VLMReasoningVerifier(
        VLMReasoningVerifierConfig(), _Scripted([YesNo(0.8, 0.4, 0.1), YesNo(0.0, 0.0, 0.0, ok=False, note="neither")])
    )
    s = v.score(_obs(0), INSTR, [_ecot(0), _ecot(1)], ())
    np.testing.assert_allclose(s.values, [0.8, 0.0])
    assert s.ok.tolist() == [True, False] and s.notes == ("", "neither")
    assert v.failures == 1 and v.records[-1]["note"] == "neither"


def test_engine_errors_raise_or_fail_per_config():
    down = _Scripted(error=BackendError("cannot reach the server"))
    with pytest.raises(BackendError):
        VLMReasoningVerifier(VLMReasoningVerifierConfig(), down).score(_obs(0), INSTR, [_ecot(0)], ())
    v = VLMReasoningVerifier(VLMReasoningVerifierConfig(on_error="fail"), down)
    failed = v.score(_obs(0), INSTR, [_ecot(0), _ecot(1)], ())
    np.testing.assert_array_equal(failed.values, [0.0, 0.0])
    assert not failed.ok.any() and all("cannot reach" in n for n in failed.notes)
    assert v.failures == 1 and "cannot reach" in v.records[-1]["note"]
    a = VLMFeedbackAdvisor(VLMAdvisorConfig(on_error="fail"), down)
    assert a.feedback(Rejected(_obs(0), INSTR, JointPair(_ecot(0), np.zeros(7), 1, 0), 0.2, None, ())) == ""
    assert a.failures == 1


def test_feedback_prompt_reward_section():
    adv = VLMFeedbackAdvisor(VLMAdvisorConfig(max_new_tokens=8), backend())
    pair = JointPair(_ecot(0), np.array([0.1, -0.2, 0, 0, 0, 0, 1.0]), 1, 0)
    with_reward = _text(adv.prompt(Rejected(_obs(0), INSTR, pair, 0.42, 1.5)))
    assert "**Evaluation Score:** 0.42" in with_reward
    assert "4. How can the action quality (reward) be improved?" in with_reward
    assert "**Action Quality (Reward):** 1.50" in with_reward and "[0.100, -0.200," in with_reward
    without = _text(adv.prompt(Rejected(_obs(0), INSTR, pair, 0.42, None)))
    assert "4. How can" not in without and "Reward" not in without
    assert without.rstrip().endswith("(Low score indicates potential issues with the current plan)")
    assert _images(adv.prompt(Rejected(_obs(0), INSTR, pair, 0.4, None))) == 1


def test_feedback_prompt_holds_the_history_block():
    """Algorithm 1's f(H_t, J*, O_t, I): the verifier's history block, and H_t's images, go in."""
    pair = JointPair(_ecot(0), np.zeros(7), 1, 0)
    adv = VLMFeedbackAdvisor(VLMAdvisorConfig(), backend())
    hist = _history(2)
    msg = adv.prompt(Rejected(_obs(0), INSTR, pair, 0.3, None, hist))
    text = _text(msg)
    block = "**Recent Action History:**\nStep 0: Reasoning: " + _ecot(0).text
    assert block in text and "Step 10: Reasoning: " + _ecot(1).text in text
    assert text.index(f"**Overall Objective:**\n{INSTR}\n") < text.index(block) < text.index("**Robot's Current Reasoning:**")
    assert _images(msg) == 2 + 1 and adv.uses_history and adv.sends_history_images()
    no_images = VLMFeedbackAdvisor(VLMAdvisorConfig(history_images=False), backend())
    assert _images(no_images.prompt(Rejected(_obs(0), INSTR, pair, 0.3, None, hist))) == 1
    off = VLMFeedbackAdvisor(VLMAdvisorConfig(history=False), backend())
    msg_off = off.prompt(Rejected(_obs(0), INSTR, pair, 0.3, None, hist))
    assert "Recent Action History" not in _text(msg_off) and _images(msg_off) == 1
    assert _text(msg_off) == _text(adv.prompt(Rejected(_obs(0), INSTR, pair, 0.3, None, ())))


def test_history_images_are_counted_in_the_step_calls():
    """The step record says how many past pairs and images went to the verifier and the advisor."""
    from etts.engine.meter import Components, Meter, MeteredCalls

    meter = Meter()
    v = VLMReasoningVerifier(VLMReasoningVerifierConfig(history_images=False), backend())
    calls = MeteredCalls(Components(policy=None, reasoning_verifier=v,  # type: ignore[arg-type]
                                    advisor=VLMFeedbackAdvisor(VLMAdvisorConfig(max_new_tokens=4), backend())), meter)
    calls.score_reasoning(_obs(0), INSTR, [_ecot(0), _ecot(1)], _history(2))
    assert meter.calls["history_pairs"] == 4 and meter.calls["history_images"] == 0
    spatial = Reasoning("<depth_3> [[10, 20], [200, 100]]", format="molmoact", fields={"points": [[10, 20], [200, 100]]})
    calls.score_reasoning(_obs(0), INSTR, [spatial], _history(2))  # the spatial prompt shows H_t as images
    assert meter.calls["history_pairs"] == 6 and meter.calls["history_images"] == 2
    calls.feedback(Rejected(_obs(0), INSTR, JointPair(_ecot(0), np.zeros(7), 1, 0), 0.2, None, _history(3)))
    assert meter.calls["history_pairs"] == 9 and meter.calls["history_images"] == 5


def test_feedback_generation_and_garbage_handling():
    adv = VLMFeedbackAdvisor(VLMAdvisorConfig(max_new_tokens=8), backend())
    assert isinstance(adv, FeedbackAdvisor)
    pair = JointPair(_ecot(0), np.zeros(7), 1, 0)
    raw = adv.feedback(Rejected(_obs(0), INSTR, pair, 0.3, 0.5, _history(1)))
    assert isinstance(raw, str) and adv.records[-1]["raw"] == raw
    assert adv.records[-1]["ok"] == (clean_feedback(raw) is not None)  # recorded either way
    junk = VLMFeedbackAdvisor(VLMAdvisorConfig(), _Scripted([]))
    junk.backend.texts = ["}}}} ]]]] 0x00 ::::"]
    out = junk.feedback(Rejected(_obs(0), INSTR, pair, 0.3, None, ()))
    assert clean_feedback(out) is None and junk.failures == 1 and junk.records[-1]["note"]


def test_build_from_config_shares_the_engine():
    from etts.backends.config import release_shared

    try:
        v = parse_component(ReasoningVerifierConfig, {"type": "vlm", "backend": {"type": "transformers", "model": "tiny:32"}}, "v").build()
        a = parse_component(AdvisorConfig, {"type": "vlm", "backend": {"type": "transformers", "model": "tiny:32"}}, "a").build()
        assert v.backend is a.backend
    finally:
        release_shared()


def test_spatial_prompt_has_the_shipped_examples_by_default():
    """The paper's spatial prompt is complete by default: three examples, two "yes" and one "no"."""
    cfg = VLMReasoningVerifierConfig()
    assert [e.answer for e in cfg.examples] == ["yes", "yes", "no"]
    v = VLMReasoningVerifier(cfg, backend())
    trace = Reasoning("<depth_3> [[10, 20], [200, 100]]", format="molmoact", fields={"points": [[10, 20], [200, 100]]})
    msg = v.prompt(_obs(0), INSTR, trace, ())
    text = _text(msg)
    assert "**Below are several examples for reference:**" in text
    for k, answer in ((1, "yes"), (2, "yes"), (3, "no")):
        assert f"**Example {k}:**\nInstruction: pick up the " in text and f"Answer: {answer}" in text
    images = [p for p in msg.content if not isinstance(p, str)]
    assert len(images) == 3 + 1 and all(im.shape == (224, 224, 3) for im in images[:3])
    # the textual prompt (E-CoT traces) does not carry them
    assert "Example 1" not in _text(v.prompt(_obs(0), INSTR, _ecot(0), ()))
    assert VLMReasoningVerifierConfig(examples=[]).examples == []
