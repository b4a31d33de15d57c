"""The shipped default: every model in `etts/weights` loads through its real code path and decides."""

from dataclasses import replace

import numpy as np
import pytest

from etts.spec.build import build_policy
from etts.spec.plan import load_plan
from etts.types import Observation

pytestmark = pytest.mark.usefixtures("torch_one_thread")


def _obs(step: int, rng: np.random.Generator) -> Observation:
    return Observation(
        images={c: rng.integers(0, 255, (128, 128, 3), dtype=np.uint8) for c in ("agentview", "wrist")},
        state=np.r_[rng.normal(0, 0.1, 6), 0.04, -0.04].astype(np.float32),
        instruction="pick up the alphabet soup and place it in the basket",
        step=step,
    )


def test_default_etts_arm_builds_from_shipped_weights_and_makes_verified_decisions():
    arm = load_plan("libero_object_default").arms["etts"]
    arm = replace(arm, strategy=replace(arm.strategy, interval=1, reasoning_samples=2, action_samples=2, threshold=1.01))
    tts = build_policy(arm)
    tts.reset(seed=0)
    rng = np.random.default_rng(0)
    records = [tts.step(_obs(t, rng)) for t in range(2)]
    decision = records[-1].decision
    pair = decision.pair
    assert records[-1].is_decision_step and pair.action.shape == (7,)
    assert np.all(np.abs(pair.action) <= 1.0)
    assert pair.reasoning.format == "ecot" and pair.reasoning.fields.get("subtask")
    scores = [c.s_c for c in decision.candidates]
    assert all(0.0 <= s <= 1.0 for s in scores)  # P(yes) from the shipped reasoning verifier
    assert decision.batches == 2  # η > 1: every batch rejected, so the advisor wrote feedback
    assert decision.feedback and all(f.raw for f in decision.feedback)  # the advisor wrote something


def test_the_shipped_chunk_head_matches_the_shipped_policy_and_leaves_its_actions_unchanged():
    from etts.models.chunk_head import load_chunk_head
    from etts.policies.embedded import EmbeddedECoTConfig
    from etts.types import Prompt
    from etts.weights import resolve

    folder = resolve("etts:weights/policy")
    head = load_chunk_head(folder)  # refuses weights other than the ones it was trained on
    assert head.config.horizon == 5 and sum(p.numel() for p in head.parameters()) < 250_000
    policy = EmbeddedECoTConfig(checkpoint="etts:weights/policy").build()
    obs, prompt = _obs(0, np.random.default_rng(1)), Prompt("pick up the alphabet soup and place it in the basket")

    def draw():
        rng = np.random.default_rng(4)
        trace = policy.sample_reasoning(obs, prompt, 1, rng)[0]
        return trace, policy.sample_actions(obs, prompt, trace, 3, rng)

    trace, before = draw()
    policy.load_chunk_head(5)
    trace2, after = draw()
    assert trace2.text == trace.text and np.array_equal(before, after)
    chunk = policy.sample_chunk(obs, prompt, trace, after[0], 5, np.random.default_rng(0))
    assert chunk.shape == (5, 7) and np.array_equal(chunk[0], after[0]) and np.abs(chunk).max() <= 1


def test_default_libero_goal_arm_builds_from_shipped_weights_and_steers_a_rejected_plan():
    arm = load_plan("default").arms["etts_grounded_zero_shot"]
    arm = replace(arm, strategy=replace(arm.strategy, threshold=1.01, epsilon=0.0))  # every batch rejected
    tts = build_policy(arm)
    tts.reset(seed=0)
    rng = np.random.default_rng(0)
    paraphrase = "grab the cream cheese and drop it into the bowl"
    decision = [tts.step(replace(_obs(t, rng), instruction=paraphrase)) for t in range(2)][-1].decision  # step 0 is the base's
    assert decision.batches == 4 and decision.pair.action.shape == (7,)
    assert all(0.0 <= c.s_c <= 1.0 for c in decision.candidates)  # P(plan | instruction) / max P
    # the plan-grounding advisor names the plan of the instruction it grounds to
    assert any("cream cheese" in f.text and "black bowl" in f.text for f in decision.feedback)
