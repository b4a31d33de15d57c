"""An adapter inside the engine: `TTSPolicy` + `etts` strategy driving the tiny E-CoT policy."""

from __future__ import annotations

import numpy as np

from etts.engine.strategies import EttsConfig
from etts.engine.tts_policy import TTSPolicy
from etts.policies.ecot import ECoTConfig
from etts.verifiers.scripted import FixedAdvisorConfig, FixedReasoningVerifierConfig
from tests.policies.common import ECOT_ANSWER_TRACE


def test_rejected_batch_feedback_reaches_the_ecot_prompt(checkpoint, scene_obs):
    policy = ECoTConfig(checkpoint=str(checkpoint), dtype="float32", device="cpu", image_placeholder="<image>",
                        trust_remote_code=False, reasoning_temperature=0.0, action_temperature=1.0,
                        max_reasoning_tokens=120).build()
    seen = []
    render = policy.sample_reasoning

    def recording(obs, prompt, n, rng):
        seen.append(prompt)
        return render(obs, prompt, n, rng)

    policy.sample_reasoning = recording  # observe the prompts the engine sends (the model still runs)
    strategy = EttsConfig(interval=1, verify_first_step=True, reasoning_samples=2, action_samples=3,
                          epsilon=0.0, threshold=0.5, history=0).build()
    tts = TTSPolicy(policy, strategy, FixedReasoningVerifierConfig(scores=[0.2]).build(), None,
                    FixedAdvisorConfig(template="Align the gripper with the spoon.").build(), seed=0)
    tts.reset()
    record = tts.step(scene_obs)
    d = record.decision
    assert d.batches == 2 and len(d.candidates) == 6 and d.mode == "fallback"
    assert d.candidates[0].pair.reasoning.text == ECOT_ANSWER_TRACE and d.candidates[0].pair.reasoning.complete
    assert seen[1].feedback == "Align the gripper with the spoon." and seen[1].previous_reasoning == ECOT_ANSWER_TRACE
    assert d.action.shape == (7,) and np.all(np.isfinite(d.action))
    assert record.calls["action_samples"] == 6
