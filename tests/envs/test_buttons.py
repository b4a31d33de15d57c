"""`tabletop_buttons`: presses in order, restarts on a wrong press, a scene that never shows the
progress, and the progress read back from executed steps alone."""

from __future__ import annotations

import numpy as np
import pytest

from etts.config import ConfigError, parse_component
from etts.envs.base import EnvConfig
from etts.envs.buttons import (
    PRESS_RADIUS,
    TabletopButtonsConfig,
    TabletopButtonsEnv,
    advance,
    instruction_for,
    progress_from_history,
    sequence_of,
)
from etts.types import HistoryEntry, JointPair, Reasoning


def expert(obs, button):  # type: ignore[no-untyped-def]
    """Move to `button`, press it (close once), open again."""
    priv = obs.privileged
    delta = np.asarray(priv["buttons"][button]) - np.asarray(priv["gripper"])
    closed = float(obs.state[2]) > 0
    if np.linalg.norm(delta) <= 0.3 * PRESS_RADIUS and not closed:
        return np.array([0.0, 0.0, 1.0])
    d = priv["max_delta"]
    return np.array([*np.clip(delta, -d, d), -1.0]) if not closed else np.array([0.0, 0.0, -1.0])


def rollout(env, task, order, max_steps=200):  # type: ignore[no-untyped-def]
    """Presses the buttons of `order` in turn; returns (history entries, progress per step, success)."""
    obs = env.reset(task, 0, 0)
    entries, progress, k, success = [], [], 0, False
    for t in range(max_steps):
        button = order[min(k, len(order) - 1)]
        a = expert(obs, button)
        r = Reasoning(text=f"press the {button} button", format="buttons", fields={"target": button})
        entries.append(HistoryEntry(pair=JointPair(r, a, 1, 0), observation=obs, step=t))
        res = env.step(a)
        if a[2] > 0:
            k += 1
        obs, success = res.observation, res.success
        progress.append(env.progress)
        if res.done:
            break
    return entries, progress, success


def test_instructions_name_the_sequence_in_order():
    env = TabletopButtonsEnv()
    for spec in env.tasks():
        seq = sequence_of(spec.instruction)
        assert len(seq) == 3 and instruction_for(seq) == spec.instruction
    assert instruction_for(["red", "blue"]) == "press the red button, then the blue button"


def test_advance_restarts_on_a_wrong_press():
    seq = ["red", "blue", "green"]
    assert advance(0, "red", seq) == 1 and advance(1, "blue", seq) == 2 and advance(2, "green", seq) == 3
    assert advance(2, "blue", seq) == 0 and advance(2, "red", seq) == 1 and advance(1, "yellow", seq) == 0


def test_pressing_in_order_succeeds_and_a_wrong_press_restarts():
    env = TabletopButtonsEnv()
    task = env.tasks()[0].name
    seq = sequence_of(env.tasks()[0].instruction)
    _, progress, success = rollout(env, task, seq)
    assert success and progress[-1] == 3 and sorted(set(progress)) == [0, 1, 2, 3]
    wrong = [seq[0], seq[2], seq[1], seq[2]]  # the second press is out of order: back to 0
    _, progress, success = rollout(env, task, wrong, max_steps=120)
    assert not success and max(progress) == 1 and progress[-1] == 0


def test_the_scene_never_shows_the_progress():
    """What a judge sees (image, state, button and block positions) is the same before a press
    and after it once the gripper reopens: only the executed steps tell that it was pressed."""
    env = TabletopButtonsEnv()
    spec = env.tasks()[0]
    obs = env.reset(spec.name, 0, 0)
    first = sequence_of(spec.instruction)[0]
    env.gripper = np.asarray(obs.privileged["buttons"][first]).copy()
    before = env.step(np.array([0.0, 0.0, -1.0])).observation
    env.step(np.array([0.0, 0.0, 1.0]))
    after = env.step(np.array([0.0, 0.0, -1.0])).observation
    assert env.progress == 1
    np.testing.assert_array_equal(before.image, after.image)
    np.testing.assert_array_equal(before.state, after.state)
    for key in ("buttons", "blocks", "gripper"):
        assert str(before.privileged[key]) == str(after.privileged[key])


@pytest.mark.parametrize("k", [1, 3, 10])
def test_progress_from_history_matches_the_env_on_an_expert_rollout(k):
    env = TabletopButtonsEnv()
    spec = env.tasks()[1]
    seq = sequence_of(spec.instruction)
    entries, progress, success = rollout(env, spec.name, seq)
    assert success
    for t in range(1, len(entries)):
        window = entries[max(0, t - k):t]
        assert progress_from_history(window, seq, 0.05) == progress[t - 1], t
    assert progress_from_history((), seq, 0.05) is None


def test_sequence_longer_than_the_buttons_is_a_config_error():
    with pytest.raises(ConfigError, match="sequence_length"):
        parse_component(EnvConfig, {"type": "tabletop_buttons", "sequence_length": 5, "num_bowls": 4}, "env")
    assert isinstance(TabletopButtonsConfig(sequence_length=2).build(), TabletopButtonsEnv)
