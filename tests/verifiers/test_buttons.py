"""The history-aware button judges: they read the sequence's progress off H_t, and the history
window K changes what E-TTS achieves on the button-sequence family."""

from __future__ import annotations

import numpy as np

from etts.config import parse_component
from etts.engine.strategies import StrategyConfig
from etts.engine.tts_policy import TTSPolicy
from etts.envs.buttons import TabletopButtonsEnv, sequence_of
from etts.eval.runner import run_episode
from etts.eval.store.results import EpisodeKey
from etts.policies.buttons import TabletopButtonsScriptedPolicy
from etts.types import JointPair, Reasoning, Rejected
from etts.verifiers.buttons import UNSURE, ButtonsAdvisorOracle, ButtonsReasoningOracle
from tests.envs.test_buttons import rollout


def _trace(button: str, obs) -> Reasoning:  # type: ignore[no-untyped-def]
    point = np.asarray(obs.privileged["buttons"][button])
    return Reasoning(text=f"press the {button} button", format="buttons", fields={"target": button, "target_point": point})


def test_the_verifier_reads_the_next_button_off_the_history():
    env = TabletopButtonsEnv()
    spec = env.tasks()[0]
    seq = sequence_of(spec.instruction)
    entries, progress, _ = rollout(env, spec.name, seq)
    t = progress.index(2) + 3  # two buttons pressed, a few steps on
    obs, history = entries[t].observation, entries[t - 3:t]
    v = ButtonsReasoningOracle(noise=0.0, seed=0)
    traces = [_trace(b, obs) for b in seq]
    s = v.score(obs, spec.instruction, traces, history)
    assert s[2] > 0.8 and s[0] == s[1] == 0.1
    blind = v.score(obs, spec.instruction, traces, ())  # K = 0: which step is next cannot be told
    np.testing.assert_allclose(blind, UNSURE)
    assert v.uses_history


def test_the_advisor_names_the_next_button_first():
    env = TabletopButtonsEnv()
    spec = env.tasks()[0]
    seq = sequence_of(spec.instruction)
    entries, progress, _ = rollout(env, spec.name, seq)
    t = progress.index(1) + 2
    obs, history = entries[t].observation, entries[t - 3:t]
    adv = ButtonsAdvisorOracle()
    wrong = JointPair(_trace(seq[0], obs), np.zeros(3), 1, 0)
    text = adv.feedback(Rejected(obs, spec.instruction, wrong, 0.1, None, history))
    assert text.startswith(f"Press the {seq[1]} button next") and f"the {seq[0]} button already pressed" in text
    blind = adv.feedback(Rejected(obs, spec.instruction, wrong, 0.1, None, ()))
    assert f"starting with the {seq[0]} button" in blind


def _successes(history: int, episodes: int = 5) -> int:
    env = TabletopButtonsEnv()
    cfg = parse_component(StrategyConfig, {"type": "etts", "interval": 1, "verify_first_step": True,
                                           "reasoning_samples": 4, "action_samples": 1, "history": history}, "strategy")
    wins = 0
    for i, spec in enumerate(env.tasks()):
        for ep in range(episodes):
            tts = TTSPolicy(TabletopButtonsScriptedPolicy(), cfg.build(), ButtonsReasoningOracle(0.05, 0), None,
                            ButtonsAdvisorOracle(), seed=0)
            wins += run_episode(env, tts, EpisodeKey("etts", spec.name, ep, 42), spec, i, None).success
    return wins


def test_without_history_etts_does_measurably_worse_on_the_button_sequences():
    """K = 0 leaves the judges blind to progress: on 20 episodes it wins at least 8 fewer than K = 3."""
    k0, k3 = _successes(0), _successes(3)
    assert k3 - k0 >= 8, (k0, k3)
