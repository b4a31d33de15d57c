import numpy as np
import pytest

from etts.data import verifier_data as D
from tests.models import synthetic

VOCAB = {"move": list(synthetic.MOVES), "subtask": list(synthetic.SUBTASKS)}


@pytest.fixture(scope="module")
def steps():
    return synthetic.steps(n=24, size=16, episodes=2)


def _lab(t=1):
    lab = synthetic.label(t)
    lab["boxes"] = {o: [10 + 60 * i, 40, 40 + 60 * i, 70] for i, o in enumerate(synthetic.OBJECTS)}
    return lab


def _changed(a, b):
    return {k for k in a if a[k] != b[k]}


def test_label_reasoning_round_trips_through_ecot_text():
    lab = _lab()
    r = D.to_reasoning(lab)
    assert r.format == "ecot" and r.complete
    assert dict(r.fields) == lab


@pytest.mark.parametrize("seed", range(5))
def test_each_corruption_changes_the_field_it_claims(seed):
    lab = _lab()
    rng = np.random.default_rng(seed)
    obj = D.wrong_object(lab, rng, VOCAB)
    assert "subtask" in _changed(lab, obj) and obj["boxes"] == lab["boxes"]
    assert obj["subtask"].replace("the ", "") != lab["subtask"].replace("the ", "")
    shifted = D.shift_boxes(lab, rng, VOCAB)
    assert _changed(lab, shifted) == {"boxes"} and shifted["boxes"].keys() == lab["boxes"].keys()
    moved = [n for n in lab["boxes"] if shifted["boxes"][n] != lab["boxes"][n]]
    for n in moved:  # a rigid shift: the size is kept
        w = np.subtract(shifted["boxes"][n][2:], shifted["boxes"][n][:2])
        np.testing.assert_array_equal(w, np.subtract(lab["boxes"][n][2:], lab["boxes"][n][:2]))
    swapped = D.swap_boxes(lab, rng, VOCAB)
    assert _changed(lab, swapped) == {"boxes"}
    assert sorted(map(tuple, swapped["boxes"].values())) == sorted(map(tuple, lab["boxes"].values()))
    sub = D.wrong_subtask(lab, rng, VOCAB)
    assert sub["subtask"] != lab["subtask"] and sub["move"] == lab["move"]
    assert sub["subtask"] in sub["move_reasoning"]  # restated consistently, like the policy's text
    mv = D.wrong_move(lab, rng, VOCAB)
    assert _changed(lab, mv) <= {"move", "move_reasoning"} and mv["move"] != lab["move"]
    pts = D.move_points(lab, rng, VOCAB)
    assert _changed(lab, pts) == {"points"}
    assert np.abs(np.subtract(pts["points"], lab["points"])).max() >= 12


def test_wrong_task_is_a_consistent_trace_for_another_object_of_the_scene():
    from etts.eval.labels import reasoning_label
    from etts.types import Observation

    lab = _lab()  # pick up the alphabet soup; butter is the only object the task does not name
    bad = D.wrong_task(lab, np.random.default_rng(0), VOCAB)
    assert _changed(lab, bad) == {"plan", "subtask", "move_reasoning", "points"}
    assert bad["plan"].startswith("move to the butter, pick up the butter") and bad["subtask"] == "pick up the butter"
    assert bad["task"] == lab["task"] and bad["boxes"] == lab["boxes"]
    # the path moves from the soup's box to the butter's (centres 120 px apart)
    np.testing.assert_array_equal(np.subtract(bad["points"], lab["points"]), [[120, 0]] * len(lab["points"]))
    obs = Observation(images={}, state=np.zeros(1), instruction=lab["task"])
    assert reasoning_label(obs, D.to_reasoning(bad)) is False and reasoning_label(obs, D.to_reasoning(lab)) is True
    later = D.wrong_task(_lab(5), np.random.default_rng(0), VOCAB)  # heading for the basket: the path stays
    assert later["points"] == _lab(5)["points"] and "butter" in later["plan"]
    assert D.wrong_task({**lab, "boxes": {"alphabet soup": [0, 0, 1, 1]}}, np.random.default_rng(0), VOCAB) is None


def test_history_is_the_previous_steps_of_the_same_episode(steps):
    first_of_ep1 = int(np.flatnonzero(steps.episode == 1)[0])
    assert D.history(steps, first_of_ep1, 2) == []
    h = D.history(steps, first_of_ep1 + 3, 2)
    assert [e.step for e in h] == [1, 2]
    assert dict(h[-1].pair.reasoning.fields) == steps.labels[first_of_ep1 + 2]
    np.testing.assert_array_equal(h[-1].pair.action, steps.actions[first_of_ep1 + 2])
    obs = D.observation(steps, first_of_ep1 + 3)
    assert obs.step == 3 and list(obs.images) == ["agentview", "wrist"] and not obs.privileged


def test_examples_are_labelled_and_survive_a_save_load(tmp_path, steps):
    ex = D.build_examples(steps, [3, 10, 15], np.random.default_rng(0), n_corrupt=2)
    kinds = [e.kind for e in ex]
    assert kinds.count("label") == 3 and sum(k in D.CORRUPTIONS for k in kinds) == 6
    assert all((e.label == 1) == (e.kind == "label") for e in ex)
    D.save_examples(ex, tmp_path / "ex.jsonl")
    back = D.load_examples(tmp_path / "ex.jsonl")
    assert [(e.index, e.label, e.kind, dict(e.reasoning.fields)) for e in back] == [
        (e.index, e.label, e.kind, dict(e.reasoning.fields)) for e in ex
    ]


def test_policy_samples_split_into_agreeing_and_disagreeing(steps):
    from etts.models.checkpoint import random_model
    from etts.models.vocab import Vocab
    from etts.policies.embedded import EmbeddedECoTPolicy

    policy = EmbeddedECoTPolicy(random_model(Vocab.from_labels(steps.labels), seed=0, **synthetic.SMALL))
    ex = D.step_examples(steps, 5, np.random.default_rng(0), VOCAB, policy, n_policy=16, n_corrupt=0)
    lab = steps.labels[5]
    for e in ex:
        if e.kind == "policy":
            assert e.label == 0 and not D.agrees(e.reasoning.fields, lab)
        if e.kind == "policy_pos":
            assert e.label == 1 and D.agrees(e.reasoning.fields, lab)
    assert any(e.kind == "policy" for e in ex)  # a random policy mostly disagrees


def test_steps_cache_round_trips(tmp_path, steps):
    import json

    path = tmp_path / "c.npz"
    np.savez(path, agentview=steps.agentview, wrist=steps.wrist, state=steps.state, actions=steps.actions,
             episode=steps.episode, instructions=np.array(steps.instructions),
             labels=np.array([json.dumps(x) for x in steps.labels]))
    back = D.load_steps_cached("unused", path)
    assert back.labels == steps.labels and back.instructions == steps.instructions
    np.testing.assert_array_equal(back.agentview, steps.agentview)
    assert len(D.sample_indices(back, 4, np.random.default_rng(0))) == 6


def test_wrong_plan_is_another_goal_that_shares_the_current_subtask():
    lab = _lab(0)  # moving to the alphabet soup
    stove = "move to the alphabet soup, pick up the alphabet soup, move to the stove"
    vocab = {**VOCAB, "plan": [lab["plan"], stove, "move to the butter, pick up the butter"]}
    bad = D.wrong_plan(lab, np.random.default_rng(0), vocab)
    assert _changed(lab, bad) == {"plan"} and bad["plan"] == stove  # the butter's plan lacks the subtask
    assert D.wrong_plan(lab, np.random.default_rng(0), {**VOCAB, "plan": [lab["plan"]]}) is None
    assert D.agrees(bad, lab) and not D.agrees(bad, lab, plan=True)
    assert D.agrees({**lab, "plan": lab["plan"].upper()}, lab, plan=True)  # case aside


def test_plan_checked_examples_draw_wrong_plans(steps):
    other = "move to the alphabet soup, pick up the alphabet soup, move to the butter"
    from dataclasses import replace

    mixed = replace(steps, labels=[dict(lab, plan=other) if i >= 12 else lab for i, lab in enumerate(steps.labels)])
    kinds = {e.kind for i in range(12) for e in D.step_examples(mixed, i, np.random.default_rng(i), D.field_vocab(mixed),
                                                                 n_corrupt=8, plan=True)}
    assert "wrong_plan" in kinds
    plain = {e.kind for i in range(12) for e in D.step_examples(mixed, i, np.random.default_rng(i), D.field_vocab(mixed),
                                                                 n_corrupt=8)}
    assert "wrong_plan" not in plain


def test_several_demo_folders_load_together(tmp_path, monkeypatch, steps):
    import etts.data.steps as S

    seen = []
    monkeypatch.setattr(S, "load_steps", lambda paths, image_size: seen.append(list(paths)) or steps)
    assert D.load_steps_cached("a,b/c", None) is steps and seen == [["a", "b/c"]]
    D.load_steps_cached("a", None)
    assert seen[-1] == ["a"]
