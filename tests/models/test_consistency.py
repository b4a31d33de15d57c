"""The teacher-forced trace judgement of a reasoning VLA (`etts.models.consistency`)."""

import numpy as np
import pytest
import torch

from etts.models.checkpoint import random_model
from etts.models.consistency import FIELDS, consistency, log_ratios, observation_features, trace_indices
from etts.models.vocab import Vocab, render_fields
from etts.types import Observation
from tests.models import synthetic

pytestmark = pytest.mark.usefixtures("torch_one_thread")


@pytest.fixture(scope="module")
def model():
    return random_model(Vocab.from_labels(synthetic.steps().labels), seed=3, text_scope="plan", **synthetic.SMALL).eval()


def _obs(seed=0):
    rng = np.random.default_rng(seed)
    return Observation(images={c: rng.integers(0, 255, (32, 32, 3), dtype=np.uint8) for c in ("agentview", "wrist")},
                       state=rng.normal(size=8).astype(np.float32), instruction=synthetic.INSTRUCTION)


def _greedy(model, obs):
    """The model's own most likely trace (every field at its argmax given the fields before it)."""
    h = observation_features(model, obs, obs.instruction)
    r = model.sample_reasoning(h, 0.0, torch.Generator().manual_seed(0))
    c = model.config
    return render_fields({f: r[f][0].tolist() for f in r}, obs.instruction, model.vocab, c.coord_size, c.coord_bins)


def test_the_models_own_trace_scores_one_and_every_edit_scores_less(model):
    obs = _obs()
    best = _greedy(model, obs)
    other_subtask = next(s for s in synthetic.SUBTASKS if s != best["subtask"])
    other_move = next(m for m in synthetic.MOVES if m != best["move"])
    edits = [
        dict(best, subtask=other_subtask),
        dict(best, move=other_move),
        dict(best, points=[[p[0] + 60, p[1]] for p in best["points"]]),
    ]
    s = consistency(model, obs, obs.instruction, [best, *edits])
    assert s.shape == (4,) and s[0] == pytest.approx(1.0, abs=1e-5)
    assert np.all(s[1:] < s[0]) and np.all(s > 0)


def test_each_field_judged_alone_is_a_log_ratio_at_most_zero(model):
    obs = _obs(1)
    best = _greedy(model, obs)
    traces = [best, dict(best, move=next(m for m in synthetic.MOVES if m != best["move"]))]
    h = observation_features(model, obs, obs.instruction).expand(2, -1)
    ratios = log_ratios(model, h, trace_indices(model, traces))
    assert set(ratios) == set(FIELDS)
    for f, v in ratios.items():
        assert v.shape == (2,) and torch.all(v <= 1e-6), f
        assert v[0].item() == pytest.approx(0.0, abs=1e-5), f
    assert ratios["move"][1] < 0 and ratios["subtask"][1] == pytest.approx(0.0, abs=1e-5)  # the edit is judged where it is
    with pytest.raises(ValueError, match="allowed: subtask"):
        log_ratios(model, h, trace_indices(model, traces), ("plan",))


def test_a_plan_scoped_model_judges_without_reading_the_instruction(model):
    obs = _obs(2)
    traces = [synthetic.label(t) for t in range(5)]
    np.testing.assert_allclose(consistency(model, obs, obs.instruction, traces),
                               consistency(model, obs, "put the butter in the basket", traces), rtol=1e-6)
    assert consistency(model, obs, obs.instruction, []).shape == (0,)
