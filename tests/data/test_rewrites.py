import numpy as np
import pytest

from etts.data.rewrites import parse_spec, rewrite_instructions, rewrite_steps
from tests.models import synthetic


def test_a_bad_spec_names_the_allowed_suites_and_splits():
    assert parse_spec("libero_goal:tune,train") == ("libero_goal", ("tune", "train"))
    for bad in ("libero_goal", "libero_90:train", "libero_goal:test", "libero_goal:"):
        with pytest.raises(ValueError, match=r"SUITE:SPLIT.*suites: libero_spatial.*splits: tune, train, eval"):
            parse_spec(bad)


def test_each_episode_gets_one_rewrite_drawn_by_seed_and_episode():
    steps = synthetic.steps(n=40, episodes=8)
    table = {synthetic.INSTRUCTION: ["grab the soup and drop it in the basket", "soup to basket"]}
    out = rewrite_steps(steps, table, share=1.0, seed=3)
    for e in np.unique(steps.episode):
        idx = np.flatnonzero(steps.episode == e)
        texts = {out.instructions[i] for i in idx}
        assert len(texts) == 1 and texts <= set(table[synthetic.INSTRUCTION])
        assert all(out.labels[i]["task"] == out.instructions[i] for i in idx)  # the trace's TASK line with it
        assert all(out.labels[i]["plan"] == steps.labels[i]["plan"] for i in idx)  # the plan is the task's own
    assert len(set(out.instructions)) == 2
    assert out.instructions == rewrite_steps(steps, table, share=1.0, seed=3).instructions  # seeded
    assert rewrite_steps(steps, table, share=0.0, seed=3).instructions == steps.instructions
    half = rewrite_steps(steps, table, share=0.5, seed=3).instructions
    assert synthetic.INSTRUCTION in half and set(half) - {synthetic.INSTRUCTION}
    assert rewrite_steps(steps, {"another task": ["x"]}, share=1.0, seed=3).instructions == steps.instructions
    with pytest.raises(ValueError, match="rewrite_share"):
        rewrite_steps(steps, table, share=1.5, seed=0)


def test_instructions_of_any_items_are_rewritten_as_the_steps_of_their_episode_are():
    """The action verifier's pairs (one instruction per sample, an episode id each) draw the same
    rewrite as the demo steps of the same episode and seed."""
    steps = synthetic.steps(n=40, episodes=8)
    table = {synthetic.INSTRUCTION: ["grab the soup and drop it in the basket", "soup to basket"]}
    assert rewrite_instructions(steps.instructions, steps.episode, table, 1.0, 5) == \
        rewrite_steps(steps, table, share=1.0, seed=5).instructions
    assert rewrite_instructions(np.array(["a", "a", "b"]), [0, 0, 1], {"a": ["x"]}, 1.0, 0) == ["x", "x", "b"]
