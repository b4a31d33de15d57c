"""Contract and behaviour of the `scene_consistency` reasoning verifier."""

import numpy as np
import pytest

from etts.config import ConfigError, parse
from etts.models.checkpoint import random_model, save_model
from etts.models.vocab import Vocab
from etts.protocols import ReasoningVerifier
from etts.registry import ACTION_VERIFIERS, REASONING_VERIFIERS
from etts.types import Observation, Reasoning, Scores
from tests.models import synthetic


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    path = tmp_path_factory.mktemp("consistency") / "model"
    save_model(random_model(Vocab.from_labels(synthetic.steps().labels), seed=2, text_scope="plan", **synthetic.SMALL), path)
    return str(path)


def _obs():
    rng = np.random.default_rng(0)
    return Observation(images={c: rng.integers(0, 255, (32, 32, 3), dtype=np.uint8) for c in ("agentview", "wrist")},
                       state=rng.normal(size=8).astype(np.float32), instruction=synthetic.INSTRUCTION,
                       privileged={"objects": "must never be read"})


def _trace(t):
    return Reasoning(text=f"trace {t}", format="ecot", fields=synthetic.label(t))


def test_registered_verifier_contract(folder):
    v = REASONING_VERIFIERS.get("scene_consistency")(model=folder).build()
    assert isinstance(v, ReasoningVerifier)
    s = v.score(_obs(), synthetic.INSTRUCTION, [_trace(t) for t in range(4)], ())
    assert isinstance(s, Scores) and s.shape == (4,) and s.ok.all()
    assert np.all((s.values > 0) & (s.values <= 1)) and len(set(s.values.round(8))) > 1


def test_power_and_fields_shape_the_score(folder):
    cls = REASONING_VERIFIERS.get("scene_consistency")
    traces = [_trace(t) for t in range(3)]
    base = cls(model=folder).build().score(_obs(), synthetic.INSTRUCTION, traces, ()).values
    half = cls(model=folder, power=0.5).build().score(_obs(), synthetic.INSTRUCTION, traces, ()).values
    np.testing.assert_allclose(half, np.sqrt(base), rtol=1e-6)
    off = cls(model=folder, power=0.0).build().score(_obs(), synthetic.INSTRUCTION, traces, ()).values
    np.testing.assert_allclose(off, 1.0)
    move = parse(cls, {"model": folder, "fields": ["move"]}).build().score(_obs(), synthetic.INSTRUCTION, traces, ()).values
    assert not np.allclose(move, base)


def test_an_unparsed_trace_is_a_failure_not_a_verdict(folder):
    v = REASONING_VERIFIERS.get("scene_consistency")(model=folder).build()
    s = v.score(_obs(), synthetic.INSTRUCTION, [_trace(0), Reasoning(text="garbled", format="ecot")], ())
    assert s.ok.tolist() == [True, False] and s.values[1] == 0.0 and s.notes


def test_bad_config_names_the_key_and_the_allowed_values(folder):
    cls = REASONING_VERIFIERS.get("scene_consistency")
    with pytest.raises(ConfigError, match=r"fields must be a non-empty subset of subtask, subtask_reasoning, move, points, boxes"):
        parse(cls, {"model": folder, "fields": ["plan"]}, "verifier")
    with pytest.raises(ConfigError, match="power"):
        parse(cls, {"model": folder, "power": -1}, "verifier")
    with pytest.raises(ValueError, match="verifier.model"):
        cls().build()


def test_under_plan_grounded_the_plan_factor_multiplies_it(folder, tmp_path):
    from etts.models.plan_grounding import fit

    plan = synthetic.label(0)["plan"]
    fit([synthetic.INSTRUCTION, "put the butter in the basket"], [plan, "move to the butter"]).save(tmp_path)
    cfg = parse(REASONING_VERIFIERS.get("plan_grounded"), {"model": str(tmp_path), "base": {"type": "scene_consistency", "model": folder}})
    both = cfg.build().score(_obs(), synthetic.INSTRUCTION, [_trace(0), _trace(1)], ())
    alone = REASONING_VERIFIERS.get("scene_consistency")(model=folder).build().score(_obs(), synthetic.INSTRUCTION, [_trace(0), _trace(1)], ())
    np.testing.assert_allclose(both.values, alone.values, rtol=1e-6)  # the traces have the likely plan: factor 1


def test_scene_action_verifier_contract_and_its_own_best_action_wins(folder):
    import torch

    from etts.models.checkpoint import load_model
    from etts.models.consistency import observation_features, trace_indices
    from etts.protocols import ActionVerifier

    cls = ACTION_VERIFIERS.get("scene_action")
    v = cls(model=folder).build()
    assert isinstance(v, ActionVerifier)
    obs, trace = _obs(), _trace(0)
    rng = np.random.default_rng(0)
    acts = rng.uniform(-1, 1, (6, 7))
    s = v.score(obs, synthetic.INSTRUCTION, trace, acts)
    assert s.shape == (6,) and np.all(np.isfinite(s)) and np.all(s <= 0)
    np.testing.assert_array_equal(s, cls(model=folder).build().score(obs, synthetic.INSTRUCTION, trace, acts))
    # the head's own argmax bins (likelihood) and its expected action (distance) beat every random action
    m = load_model(folder)
    with torch.no_grad():
        logits = m.action_logits(observation_features(m, obs, synthetic.INSTRUCTION), trace_indices(m, [trace.fields]))
    best = m.bins_to_actions(logits.argmax(-1))[0].double().numpy()
    mean = m.expected_action(logits)[0].double().numpy()
    assert v.score(obs, synthetic.INSTRUCTION, trace, np.vstack([best, acts])).argmax() == 0
    far = cls(model=folder, mode="distance").build().score(obs, synthetic.INSTRUCTION, trace, np.vstack([mean, acts]))
    assert far.argmax() == 0 and far[0] == pytest.approx(0.0, abs=1e-9)
    # without a trace the model's own most likely trace is used
    assert v.score(obs, synthetic.INSTRUCTION, None, acts).shape == (6,)


def test_scene_action_config_names_the_key_and_the_allowed_values(folder):
    cls = ACTION_VERIFIERS.get("scene_action")
    with pytest.raises(ConfigError, match=r"mode must be one of 'likelihood', 'distance', got 'nearest'"):
        parse(cls, {"model": folder, "mode": "nearest"}, "action_verifier")
    with pytest.raises(ConfigError, match=r"trace must be one of 'candidate', 'own', got 'mine'"):
        parse(cls, {"model": folder, "trace": "mine"}, "action_verifier")
    with pytest.raises(ValueError, match="action_verifier.model"):
        cls().build()


def test_features_are_computed_once_per_observation_and_scores_do_not_change(folder, monkeypatch):
    import etts.models.consistency as C

    v = REASONING_VERIFIERS.get("scene_consistency")(model=folder).build()
    obs, traces = _obs(), [_trace(t) for t in range(3)]
    first = v.score(obs, synthetic.INSTRUCTION, traces, ()).values
    calls = []
    real = C.observation_features
    monkeypatch.setattr(C, "observation_features", lambda *a, **k: calls.append(1) or real(*a, **k))
    np.testing.assert_array_equal(v.score(obs, synthetic.INSTRUCTION, traces[:1], ()).values, first[:1])  # same observation
    assert calls == []
    other = Observation(images={k: 255 - x for k, x in obs.images.items()}, state=obs.state, instruction=obs.instruction)
    assert not np.allclose(v.score(other, synthetic.INSTRUCTION, traces, ()).values, first) and calls == [1]
