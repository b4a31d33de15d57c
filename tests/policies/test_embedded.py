import numpy as np
import pytest

from etts.config import ConfigError, parse
from etts.models.checkpoint import random_model, save_model
from etts.models.images import resize
from etts.models.vocab import Vocab
from etts.policies.embedded import EmbeddedECoTConfig
from etts.protocols import ReasoningPolicy
from etts.registry import POLICIES
from etts.types import Observation, Prompt, Reasoning
from tests.models import synthetic


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    s = synthetic.steps()
    path = tmp_path_factory.mktemp("embedded") / "model"
    save_model(random_model(Vocab.from_labels(s.labels), seed=1, **synthetic.SMALL), path)
    return str(path)


def _obs(seed=0, size=32):
    rng = np.random.default_rng(seed)
    return Observation(
        images={c: rng.integers(0, 255, (size, size, 3), dtype=np.uint8) for c in ("agentview", "wrist")},
        state=rng.normal(size=8).astype(np.float32),
        instruction=synthetic.INSTRUCTION,
        privileged={"objects": "must never be read"},
    )


def test_registered_and_builds(checkpoint):
    assert POLICIES.get("embedded_ecot") is EmbeddedECoTConfig
    policy = EmbeddedECoTConfig(checkpoint=checkpoint).build()
    assert isinstance(policy, ReasoningPolicy) and policy.reasoning_format == "ecot" and policy.action_dim == 7
    with pytest.raises(ValueError, match="checkpoint"):
        EmbeddedECoTConfig().build()


def test_bad_temperature_is_a_config_error():
    with pytest.raises(ConfigError, match="reasoning_temperature"):
        parse(EmbeddedECoTConfig, {"checkpoint": "x", "reasoning_temperature": -1})


def test_unknown_feedback_steering_names_the_key_and_the_allowed_values():
    with pytest.raises(ConfigError, match=r"feedback_steering must be one of 'encode', 'constrain', got 'bogus'"):
        parse(EmbeddedECoTConfig, {"checkpoint": "x", "feedback_steering": "bogus"})


def test_reasoning_is_parsed_ecot_and_diverse(checkpoint):
    policy = EmbeddedECoTConfig(checkpoint=checkpoint, reasoning_temperature=2.0).build()
    traces = policy.sample_reasoning(_obs(), Prompt(synthetic.INSTRUCTION), 6, np.random.default_rng(0))
    assert len(traces) == 6 and all(t.format == "ecot" for t in traces)
    assert all(t.text.startswith("TASK: " + synthetic.INSTRUCTION) for t in traces)
    assert all({"subtask", "move", "points"} <= set(t.fields) for t in traces)
    assert len({t.text for t in traces}) > 1
    again = policy.sample_reasoning(_obs(), Prompt(synthetic.INSTRUCTION), 6, np.random.default_rng(0))
    assert [t.text for t in again] == [t.text for t in traces]  # seeded


def test_actions_are_conditioned_on_the_trace(checkpoint):
    policy = EmbeddedECoTConfig(checkpoint=checkpoint, action_temperature=0.0).build()
    obs, prompt = _obs(), Prompt(synthetic.INSTRUCTION)
    trace = policy.sample_reasoning(obs, prompt, 1, np.random.default_rng(0))[0]
    acts = policy.sample_actions(obs, prompt, trace, 3, np.random.default_rng(0))
    assert acts.shape == (3, 7) and np.all(np.abs(acts) <= 1) and np.allclose(acts, acts[0])
    other = dict(trace.fields, move="close gripper", points=[[10, 10]] * 5)
    edited = Reasoning(text="edited", format="ecot", fields=other)
    assert not np.allclose(policy.sample_actions(obs, prompt, edited, 1, np.random.default_rng(0)), acts[0])
    hot = EmbeddedECoTConfig(checkpoint=checkpoint, action_temperature=1.0).build()
    assert len({tuple(a) for a in hot.sample_actions(obs, prompt, trace, 4, np.random.default_rng(0))}) > 1


def test_feedback_reaches_the_model(checkpoint):
    policy = EmbeddedECoTConfig(checkpoint=checkpoint, reasoning_temperature=0.0).build()
    obs = _obs()
    plain = policy._features(obs, Prompt(synthetic.INSTRUCTION))
    fed = policy._features(obs, Prompt(synthetic.INSTRUCTION, "The gripper should move left.", "prev"))
    assert not np.allclose(plain.numpy(), fed.numpy())


def test_constrained_feedback_fixes_the_subtask_and_move_it_asks_for(checkpoint):
    critique = ("The subtask is wrong: the robot should pick up the alphabet soup, not move to the basket. "
                "The gripper should close gripper, not move up.")
    obs, fed = _obs(), Prompt(synthetic.INSTRUCTION, critique, "prev")
    hot = {"checkpoint": checkpoint, "reasoning_temperature": 3.0}
    free = EmbeddedECoTConfig(**hot).build().sample_reasoning(obs, fed, 16, np.random.default_rng(0))
    assert len({(t.fields["subtask"], t.fields["move"]) for t in free}) > 1  # encoded only: still sampled
    policy = EmbeddedECoTConfig(**hot, feedback_steering="constrain").build()
    steered = policy.sample_reasoning(obs, fed, 16, np.random.default_rng(0))
    assert {(t.fields["subtask"], t.fields["move"]) for t in steered} == {("pick up the alphabet soup", "close gripper")}
    assert all("pick up the alphabet soup" in t.fields["plan"] for t in steered)  # a plan that has the subtask
    assert len({t.text for t in steered}) > 1  # the other fields are still sampled
    # without feedback, or with a subtask the model does not know, nothing is fixed
    plain = policy.sample_reasoning(obs, Prompt(synthetic.INSTRUCTION), 16, np.random.default_rng(0))
    assert len({t.fields["subtask"] for t in plain}) > 1
    unknown = Prompt(synthetic.INSTRUCTION, "The robot should open the drawer. The gripper should move down.", "prev")
    traces = policy.sample_reasoning(obs, unknown, 16, np.random.default_rng(0))
    assert len({t.fields["subtask"] for t in traces}) > 1 and {t.fields["move"] for t in traces} == {"move down"}


def test_constrained_feedback_fixes_the_plan_it_states(tmp_path):
    """A critique that states the plan (`critique(..., plan=True)`) fixes the plan field, so the
    subtasks are drawn from that plan's steps: a policy two plans share a first subtask with is
    steered to the other goal."""
    from etts.models.critique import critique

    s = synthetic.steps()
    other = "move to the alphabet soup, pick up the alphabet soup, move to the butter"
    labels = [dict(lab, plan=other) if i % 2 else lab for i, lab in enumerate(s.labels)]
    vocab = Vocab.from_labels(labels)
    save_model(random_model(vocab, seed=1, **synthetic.SMALL), tmp_path / "model")
    policy = EmbeddedECoTConfig(checkpoint=str(tmp_path / "model"), reasoning_temperature=3.0,
                                feedback_steering="constrain").build()
    obs = _obs()
    free = policy.sample_reasoning(obs, Prompt(synthetic.INSTRUCTION), 32, np.random.default_rng(0))
    assert {t.fields["plan"] for t in free} >= {other, ", ".join(synthetic.SUBTASKS)}  # both sampled unsteered
    text = critique({"plan": other, "subtask": "move to the alphabet soup", "move": "move down"},
                    {"plan": ", ".join(synthetic.SUBTASKS), "subtask": "move to the alphabet soup", "move": "move down"},
                    plan=True)
    assert text.startswith(f"The plan should be: {other}; not: ")
    steered = policy.sample_reasoning(obs, Prompt(synthetic.INSTRUCTION, text, "prev"), 32, np.random.default_rng(0))
    assert {t.fields["plan"] for t in steered} == {other}
    assert {t.fields["subtask"] for t in steered} == {"move to the alphabet soup"}


def test_resize_matches_training_downsample():
    img = np.random.default_rng(0).integers(0, 255, (32, 32, 3), dtype=np.uint8)
    assert resize(img, 16).shape == (16, 16, 3) and resize(img[:30, :30], 16).shape == (16, 16, 3)


def test_outputs_do_not_depend_on_privileged_state(checkpoint):
    from dataclasses import replace

    policy = EmbeddedECoTConfig(checkpoint=checkpoint).build()
    obs = _obs(seed=4)
    bare = replace(obs, privileged={})
    secret = replace(obs, privileged={"eef_pos": np.ones(3), "objects": {"alphabet soup": np.zeros(3)}})
    out = []
    for o in (bare, secret):
        rng = np.random.default_rng(7)
        traces = policy.sample_reasoning(o, Prompt(o.instruction), 3, rng)
        out.append(([t.text for t in traces], policy.sample_actions(o, Prompt(o.instruction), traces[0], 4, rng)))
    assert out[0][0] == out[1][0] and np.array_equal(out[0][1], out[1][1])


@pytest.fixture(scope="module")
def chunk_checkpoint(tmp_path_factory):
    from etts.models.chunk_head import for_policy, save_chunk_head, weights_digest

    s = synthetic.steps()
    model = random_model(Vocab.from_labels(s.labels), seed=1, **synthetic.SMALL)
    path = save_model(model, tmp_path_factory.mktemp("embedded_chunk") / "model")
    head = for_policy(model, horizon=5, hidden=16, seed=3)
    head.config.policy_digest = weights_digest(path)
    save_chunk_head(head, path)
    return str(path)


def _per_step(policy, seed=0):
    obs, prompt = _obs(seed), Prompt(synthetic.INSTRUCTION)
    rng = np.random.default_rng(seed)
    traces = policy.sample_reasoning(obs, prompt, 3, rng)
    return [t.text for t in traces], [policy.sample_actions(obs, prompt, t, 4, rng) for t in traces]


def test_per_step_outputs_are_unchanged_with_the_chunk_head_loaded(chunk_checkpoint):
    policy = EmbeddedECoTConfig(checkpoint=chunk_checkpoint).build()
    assert policy.chunk_head is None and policy.action_horizon == 1  # nothing loaded until a chunk is asked for
    texts, actions = _per_step(policy)
    assert policy.load_chunk_head(5) == 5 and policy.chunk_head is not None
    texts2, actions2 = _per_step(policy)
    assert texts == texts2 and policy.action_horizon == 1
    for a, b in zip(actions, actions2, strict=True):
        np.testing.assert_array_equal(a, b)
        assert a.shape == (4, 7)


def test_a_chunk_starts_with_the_decided_action_and_follows_the_trace(chunk_checkpoint):
    policy = EmbeddedECoTConfig(checkpoint=chunk_checkpoint, action_temperature=0.0).build()
    with pytest.raises(RuntimeError, match="load_chunk_head"):
        policy.sample_chunk(_obs(), Prompt(synthetic.INSTRUCTION), Reasoning(text=""), np.zeros(7), 5,
                            np.random.default_rng(0))
    policy.load_chunk_head(5)
    obs, prompt = _obs(1), Prompt(synthetic.INSTRUCTION)
    traces = policy.sample_reasoning(obs, prompt, 8, np.random.default_rng(0))
    first = np.linspace(-0.5, 0.5, 7)
    chunks = [policy.sample_chunk(obs, prompt, t, first, 5, np.random.default_rng(0)) for t in traces]
    assert all(c.shape == (5, 7) and (c[0] == first).all() and np.abs(c).max() <= 1 for c in chunks)
    assert policy.sample_chunk(obs, prompt, traces[0], first, 3, np.random.default_rng(0)).shape == (3, 7)
    assert len({c[1:].tobytes() for c in chunks}) > 1  # greedy rows differ between traces: conditioned on them


def test_loading_a_missing_or_short_chunk_head_names_the_problem(checkpoint, chunk_checkpoint):
    with pytest.raises(ValueError, match="no action-chunk head"):
        EmbeddedECoTConfig(checkpoint=checkpoint).build().load_chunk_head(5)
    with pytest.raises(ValueError, match="predicts 5 actions, 8 are needed"):
        EmbeddedECoTConfig(checkpoint=chunk_checkpoint).build().load_chunk_head(8)
