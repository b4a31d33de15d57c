"""LIBERO oracle verifiers and advisor: the expert's judgement at the current state (privileged)."""

from __future__ import annotations

import numpy as np
import pytest

from etts.envs.libero import LiberoConfig
from etts.protocols import ActionVerifier, FeedbackAdvisor, ReasoningVerifier
from etts.registry import ACTION_VERIFIERS, ADVISORS, REASONING_VERIFIERS
from etts.types import JointPair, Reasoning
from etts.verifiers.libero_oracle import move_agreement


def _trace(subtask: str, move: str) -> Reasoning:
    return Reasoning(text=f"SUBTASK: {subtask} MOVE: {move}", format="ecot", fields={"subtask": subtask, "move": move})


def test_move_agreement_grades_direction_overlap_and_never_mixes_gripper_moves():
    assert move_agreement("move left", "move left") == 1.0
    assert move_agreement("move forward left", "move left") == 0.5
    assert move_agreement("move forward left down", "move backward right") == 0.0
    assert move_agreement("close gripper", "move down") == 0.0
    assert move_agreement("open gripper", "close gripper") == 0.0
    assert move_agreement("", "move up") == 0.0


@pytest.fixture(scope="module")
def episode():
    """The expert's first 70 steps of libero_object/0 (init state 0), no images: (observations, infos)."""
    from etts.envs.libero.expert import LiberoExpert

    env = LiberoConfig(suite="libero_object", cameras=()).build()
    try:
        obs = env.reset("libero_object/0", 0, 0)
        expert, observations, infos = LiberoExpert(), [], []
        for _ in range(70):
            action = expert.act(obs)
            observations.append(obs)
            infos.append(expert.info)
            obs = env.step(action).observation
        yield observations, infos
    finally:
        env.close()


@pytest.mark.sim
def test_expert_now_agrees_with_the_running_expert(episode):
    """Taking over at any state of the expert's own episode, the oracle names the subtask the expert is on."""
    from etts.envs.libero.labels import expert_now

    observations, infos = episode
    now = [expert_now(o) for o in observations]
    pairs = list(zip(now, infos, strict=True))
    same = [n["subtask"] == i.subtask for n, i in pairs]
    assert np.mean(same) >= 0.9, [(k, n["subtask"], i.subtask) for k, (n, i) in enumerate(pairs) if not same[k]]
    assert now[0]["subtask"] == "move to the alphabet soup" and now[0]["move"].startswith("move")
    phases = {i.phase for i in infos}
    assert {"approach", "descend", "grasp"} <= phases  # the 70 steps reach the grasp


@pytest.mark.sim
def test_oracles_prefer_what_the_expert_would_do(episode):
    from etts.envs.libero.labels import expert_now

    observations, _ = episode
    obs = observations[0]
    want = expert_now(obs)
    v = REASONING_VERIFIERS.get("libero_oracle")().build()
    assert isinstance(v, ReasoningVerifier)
    traces = [
        _trace(want["subtask"], want["move"]),
        _trace(want["subtask"], "close gripper"),
        _trace("move to the ketchup", want["move"]),
        Reasoning(text="garbled", format="ecot", fields={}, complete=False),
    ]
    s = v.score(obs, obs.instruction, traces, ())
    np.testing.assert_allclose(s, [0.95, 0.05 + 0.9 * 0.3, 0.05, 0.05])

    av = ACTION_VERIFIERS.get("libero_oracle")().build()
    assert isinstance(av, ActionVerifier)
    acts = np.stack([want["action"], -want["action"], want["action"] + 0.3])
    raw = av.score(obs, obs.instruction, traces[0], acts)
    assert raw[0] == pytest.approx(0.0) and raw[0] > raw[2] > raw[1]
    noisy = ACTION_VERIFIERS.get("libero_oracle")(noise=0.5).build()
    np.testing.assert_array_equal(noisy.score(obs, "", None, acts), noisy.score(obs, "", None, acts))  # seeded by content

    adv = ADVISORS.get("libero_oracle")().build()
    assert isinstance(adv, FeedbackAdvisor)
    text = adv.feedback(obs, obs.instruction, JointPair(traces[2], acts[0], 1, 0), 0.05, None, ())
    assert text.startswith(f"The subtask is wrong: the robot should {want['subtask']}, not move to the ketchup.")


@pytest.mark.sim
def test_oracle_refuses_plans_it_cannot_take_over():
    from etts.envs.libero.labels import expert_now

    env = LiberoConfig(suite="libero_goal", cameras=()).build()
    try:
        obs = env.reset("libero_goal/0", 0, 0)  # "open the middle drawer of the cabinet"
        with pytest.raises(ValueError, match="one pick-and-place"):
            expert_now(obs)
    finally:
        env.close()
