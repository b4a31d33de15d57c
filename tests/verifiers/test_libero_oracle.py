"""LIBERO oracle verifiers and advisor: the expert's judgement at the current state (privileged)."""

from __future__ import annotations

import numpy as np
import pytest

from etts.envs.libero import LiberoConfig
from etts.protocols import ActionVerifier, FeedbackAdvisor, ReasoningVerifier
from etts.registry import ACTION_VERIFIERS, ADVISORS, REASONING_VERIFIERS
from etts.types import JointPair, Reasoning, Rejected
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
    """The expert's whole episode of libero_object/0 (init state 0), no images: (observations, infos)."""
    from etts.envs.libero.expert import LiberoExpert

    env = LiberoConfig(suite="libero_object", cameras=()).build()
    try:
        obs = env.reset("libero_object/0", 0, 0)
        expert, observations, infos = LiberoExpert(), [], []
        while True:
            action = expert.act(obs)
            observations.append(obs)
            infos.append(expert.info)
            result = env.step(action)
            obs = result.observation
            if result.done:
                break
        assert result.success
        yield observations, infos
    finally:
        env.close()


@pytest.mark.sim
def test_expert_now_agrees_with_the_running_expert(episode):
    """Taking over at any state of the expert's own episode, the oracle is in the expert's phase.

    A fresh expert cannot know how long a phase has run, so the fixed-length parts (the 8 release
    steps, the last retreat steps, the grasp's settling) may end a few steps apart."""
    from etts.envs.libero.labels import expert_now

    observations, infos = episode
    now = [expert_now(o) for o in observations]
    pairs = list(zip(now, infos, strict=True))
    assert {i.phase for i in infos} >= {"approach", "descend", "grasp", "lift", "transport", "lower", "release"}
    least = {"approach": 0.9, "descend": 0.9, "lift": 0.85, "transport": 0.9, "grasp": 0.6, "lower": 0.6, "release": 0.6}
    for phase, share in least.items():  # the last three run 4-8 steps and end on time or on settling
        mine = [n["phase"] == i.phase for n, i in pairs if i.phase == phase]
        assert np.mean(mine) >= share, (phase, [(k, n["phase"]) for k, (n, i) in enumerate(pairs) if i.phase == phase])
    same = [n["subtask"] == i.subtask for n, i in pairs]
    assert np.mean(same) >= 0.9
    grasp = [n["move"] for n, i in pairs if i.phase == "grasp"]
    assert np.mean([m == "close gripper" for m in grasp]) >= 0.6  # not "move up" while the fingers close
    release = [n["move"] for n, i in pairs if i.phase == "release"]
    assert np.mean([m == "open gripper" for m in release]) >= 0.6  # nor "move up" while they open
    assert now[0]["subtask"] == "move to the alphabet soup" and now[0]["move"].startswith("move")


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

    # the plan: a right first subtask under another task's plan is wrong (unless plan: false)
    def planned(plan: str) -> Reasoning:
        fields = {"plan": plan, "subtask": want["subtask"], "move": want["move"]}
        return Reasoning(text=f"PLAN: {plan}", format="ecot", fields=fields)

    other = want["plan"].replace("basket", "plate")
    assert other != want["plan"] and want["plan"].startswith(want["subtask"])
    np.testing.assert_allclose(v.score(obs, obs.instruction, [planned(want["plan"]), planned(other)], ()), [0.95, 0.05])
    lax = REASONING_VERIFIERS.get("libero_oracle")(plan=False).build()
    np.testing.assert_allclose(lax.score(obs, obs.instruction, [planned(other)], ()), [0.95])

    adv = ADVISORS.get("libero_oracle")().build()
    assert isinstance(adv, FeedbackAdvisor)
    text = adv.feedback(Rejected(obs, obs.instruction, JointPair(traces[2], acts[0], 1, 0), 0.05, None, ()))
    assert text.startswith(f"The subtask is wrong: the robot should {want['subtask']}, not move to the ketchup.")
    # a trace with the right subtask under another task's plan is told the expert's plan first
    told = adv.feedback(Rejected(obs, obs.instruction, JointPair(planned(other), acts[0], 1, 0), 0.05, None, ()))
    assert told.startswith(f"The plan should be: {want['plan']}; not: {other}. The robot should {want['subtask']}.")
    assert ADVISORS.get("libero_oracle")(plan=False).build().feedback(Rejected(
        obs, obs.instruction, JointPair(planned(other), acts[0], 1, 0), 0.05, None, ())).startswith("The robot should")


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


@pytest.mark.sim
def test_a_takeover_at_every_step_completes_the_task():
    """The oracle judges with a fresh expert at each state, so that expert alone, asked at every
    step, must finish the task: a takeover that flips between phases (approach and descend on the
    alignment edge, a descent stalled on the object, a thin rim between nearly closed fingers) makes
    every oracle score wrong. Five LIBERO-Object tasks, and LIBERO-Goal's bowl on the stove and
    cream cheese in the bowl (a carried bowl flipped lift and transport, and lower and lift; a jolt
    in transit read as letting go), the bowl on the cabinet top (the wrist chased the carried
    bowl's axis) and the bottle on the rack (a descent pushed off by the bottle's neck went back up)."""
    from etts.envs.libero.labels import takeover_succeeds

    env = LiberoConfig(suite="libero_object", cameras=()).build()
    try:
        done = [takeover_succeeds(env, f"libero_object/{t}", 40, 280) for t in (0, 1, 2, 7, 9)]
    finally:
        env.close()
    assert all(done), done
    env = LiberoConfig(suite="libero_goal", cameras=()).build()
    try:
        done = [takeover_succeeds(env, f"libero_goal/{t}", 40, 300) for t in (1, 4, 6, 9)]
        assert all(done), done
    finally:
        env.close()
