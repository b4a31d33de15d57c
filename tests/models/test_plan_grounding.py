"""The plan-grounding model: which plan an instruction asks for."""

from __future__ import annotations

import json

import numpy as np
import pytest

from etts.models.plan_grounding import FILE, PlanGrounding, featurize, fit

PLATE = "move to the bowl, place the bowl on the plate"
STOVE = "move to the bowl, place the bowl on the stove"
TEXTS = ["put the bowl on the plate", "set the dish onto the plate", "put the bowl on the stove", "place the dish on the cooktop"]
PLANS = [PLATE, PLATE, STOVE, STOVE]


def test_features_are_words_and_their_character_4_grams():
    assert featurize("On top") == ["w:on", "w:top", "c:<on>", "c:<top", "c:top>"]


def test_fit_learns_paraphrases_and_its_probabilities_are_a_distribution():
    g = fit(TEXTS, PLANS)
    assert g.plans == [PLATE, STOVE]
    assert g.best("position the dish on the cooktop")[0] == STOVE
    assert g.best("the bowl goes onto the plate")[0] == PLATE
    p = g.probs("anything at all")
    assert p.shape == (2,) and p.sum() == pytest.approx(1.0) and np.all(p > 0)


def test_prob_of_compares_plans_as_same_plan_does_and_knows_no_other():
    g = fit(TEXTS, PLANS)
    assert g.prob_of("put the bowl on the stove", "Move to the bowl,  place the bowl on the STOVE") == pytest.approx(
        g.probs("put the bowl on the stove")[1])
    assert g.prob_of("put the bowl on the stove", "open the drawer") is None


def test_fit_is_deterministic_and_a_saved_model_gives_the_same_probabilities(tmp_path):
    a, b = fit(TEXTS, PLANS), fit(TEXTS, PLANS)
    np.testing.assert_array_equal(a.weights, b.weights)
    path = a.save(tmp_path)
    assert path == tmp_path / FILE
    for loaded in (PlanGrounding.load(tmp_path), PlanGrounding.load(path)):
        assert loaded.plans == a.plans
        np.testing.assert_allclose(loaded.probs("dish on the cooktop"), a.probs("dish on the cooktop"), atol=1e-4)


def test_fit_refuses_mismatched_inputs_and_load_names_a_bad_file(tmp_path):
    with pytest.raises(ValueError, match="as many plans as texts"):
        fit(TEXTS, PLANS[:2])
    with pytest.raises(ValueError, match="at least one"):
        fit([], [])
    bad = tmp_path / FILE
    bad.write_text(json.dumps({"plans": ["a"]}))
    with pytest.raises(ValueError, match=r"plan_grounding\.json is not a plan-grounding model"):
        PlanGrounding.load(tmp_path)
    with pytest.raises(ValueError, match="not a plan-grounding model"):
        PlanGrounding.load(tmp_path / "missing")


def test_canonical_gives_the_likely_plans_instruction_and_survives_saving(tmp_path):
    g = fit(TEXTS, PLANS, instructions={PLATE: "put the bowl on the plate", STOVE: "put the bowl on the stove"})
    text, p = g.canonical("place the dish on the cooktop")
    assert text == "put the bowl on the stove" and p == g.best("place the dish on the cooktop")[1]
    g.save(tmp_path)
    assert PlanGrounding.load(tmp_path).canonical("set the dish onto the plate")[0] == "put the bowl on the plate"
    assert fit(TEXTS, PLANS).canonical("the plate")[0] == ""
