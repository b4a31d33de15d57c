"""Contract and behaviour of the plan-grounded reasoning verifier and advisor."""

from __future__ import annotations

import numpy as np
import pytest

from etts.config import ConfigError, parse
from etts.models.plan_grounding import fit
from etts.protocols import ActionVerifier, FeedbackAdvisor, ReasoningVerifier
from etts.registry import ACTION_VERIFIERS, ADVISORS, REASONING_VERIFIERS
from etts.types import JointPair, Observation, Reasoning, Rejected, Scores

PLATE = "move to the bowl, place the bowl on the plate"
STOVE = "move to the bowl, place the bowl on the stove"
INSTRUCTION = "place the dish on the cooktop"


@pytest.fixture()
def model(tmp_path):
    fit(["put the bowl on the plate", "set the dish onto the plate", "put the bowl on the stove", "place the dish on the cooktop"],
        [PLATE, PLATE, STOVE, STOVE]).save(tmp_path)
    return str(tmp_path)


def trace(plan: str | None, subtask: str = "move to the bowl") -> Reasoning:
    fields = {"subtask": subtask, "move": "move down", **({"plan": plan} if plan is not None else {})}
    return Reasoning(text=f"PLAN: {plan} SUBTASK: {subtask}", fields=fields, format="ecot")


OBS = Observation(images={"agentview": np.zeros((8, 8, 3), np.uint8)}, state=np.zeros(8), instruction=INSTRUCTION)


def test_registered_verifier_contract_scores_in_unit_interval(model):
    v = REASONING_VERIFIERS.get("plan_grounded")(model=model).build()
    assert isinstance(v, ReasoningVerifier)
    s = v.score(OBS, INSTRUCTION, [trace(STOVE), trace(PLATE), trace("open the drawer"), trace(None)], ())
    assert isinstance(s, Scores) and s.shape == (4,) and np.all((s.values >= 0) & (s.values <= 1)) and s.ok.all()
    # the most likely plan keeps the (absent) base's score 1; another plan loses; an unknown plan scores
    # unknown_plan (0); a trace without a plan keeps the base's score
    assert s.values[0] == pytest.approx(1.0) and 0 < s.values[1] < 0.5 and s.values[2] == 0.0 and s.values[3] == 1.0


def test_verifier_multiplies_the_base_score_and_keeps_its_failures(model):
    cfg = parse(REASONING_VERIFIERS.get("plan_grounded"), {"model": model, "base": {"type": "fixed", "scores": [0.8]}})
    v = cfg.build()
    g = v.grounding
    ratio = g.prob_of(INSTRUCTION, PLATE) / g.best(INSTRUCTION)[1]
    np.testing.assert_allclose(v.score(OBS, INSTRUCTION, [trace(STOVE), trace(PLATE)], ()).values, [0.8, 0.8 * ratio])
    raw = parse(REASONING_VERIFIERS.get("plan_grounded"), {"model": model, "normalize": "none", "power": 2.0}).build()
    assert raw.score(OBS, INSTRUCTION, [trace(PLATE)], ()).values[0] == pytest.approx(g.prob_of(INSTRUCTION, PLATE) ** 2)

    class Failing:
        def score(self, obs, instruction, reasonings, history):
            return Scores.failed(len(reasonings), "server down")

    v.base = Failing()
    s = v.score(OBS, INSTRUCTION, [trace(PLATE)], ())
    assert not s.ok[0] and s.values[0] == 0.0 and s.notes == ("server down",)


def test_advisor_contract_states_the_likely_plan_only_when_the_trace_plans_another(model):
    a = ADVISORS.get("plan_grounded")(model=model).build()
    assert isinstance(a, FeedbackAdvisor) and a.uses_history is False
    wrong = a.feedback(Rejected(OBS, INSTRUCTION, JointPair(trace(PLATE), np.zeros(7), 0, 0), 0.1, None, ()))
    assert wrong == f"The plan should be: {STOVE}; not: {PLATE}."
    # nothing to add (the trace plans the likely plan, or the model is unsure): None, not an empty answer
    assert a.feedback(Rejected(OBS, INSTRUCTION, JointPair(trace(STOVE), np.zeros(7), 0, 0), 0.1, None, ())) is None
    unsure = ADVISORS.get("plan_grounded")(model=model, min_confidence=1.0).build()
    assert unsure.feedback(Rejected(OBS, INSTRUCTION, JointPair(trace(PLATE), np.zeros(7), 0, 0), 0.1, None, ())) is None


def test_advisor_replaces_the_base_critiques_plan_sentence(model):
    base = {"type": "fixed", "template": "The plan should be: open the drawer; not: x. The robot should move to the bowl."}
    a = parse(ADVISORS.get("plan_grounded"), {"model": model, "base": base}).build()
    wrong = a.feedback(Rejected(OBS, INSTRUCTION, JointPair(trace(PLATE), np.zeros(7), 0, 0), 0.1, None, ()))
    assert wrong == f"The plan should be: {STOVE}; not: {PLATE}. The robot should move to the bowl."
    right = a.feedback(Rejected(OBS, INSTRUCTION, JointPair(trace(STOVE), np.zeros(7), 0, 0), 0.1, None, ()))
    assert right == "The robot should move to the bowl."


def test_configs_name_the_missing_model_and_a_bad_base_type():
    with pytest.raises(ValueError, match="verifier.model is required"):
        REASONING_VERIFIERS.get("plan_grounded")().build()
    with pytest.raises(ValueError, match="advisor.model is required"):
        ADVISORS.get("plan_grounded")().build()
    with pytest.raises(ConfigError, match="base.type"):
        parse(REASONING_VERIFIERS.get("plan_grounded"), {"base": {"type": "nope"}})


def test_action_verifier_asks_its_base_about_the_grounded_canonical_instruction(tmp_path):
    fit(["put the bowl on the plate", "put the bowl on the stove", "place the dish on the cooktop"], [PLATE, STOVE, STOVE],
        instructions={PLATE: "put the bowl on the plate", STOVE: "put the bowl on the stove"}).save(tmp_path)
    seen = []

    class Base:
        calibration = "fitted"

        def score(self, obs, instruction, reasoning, actions):
            seen.append(instruction)
            return np.arange(len(actions), dtype=float)

    cfg = parse(ACTION_VERIFIERS.get("plan_grounded"), {"model": str(tmp_path), "base": {"type": "fixed"}})
    v = cfg.build()
    assert isinstance(v, ActionVerifier)
    v.base = Base()
    np.testing.assert_array_equal(v.score(OBS, INSTRUCTION, trace(PLATE), np.zeros((3, 7))), [0, 1, 2])
    assert seen == ["put the bowl on the stove"] and v.calibration == "fitted"
    assert ACTION_VERIFIERS.get("plan_grounded")(model=str(tmp_path)).build() is None  # base none: no verifier
    unsure = parse(ACTION_VERIFIERS.get("plan_grounded"), {"model": str(tmp_path), "base": {"type": "fixed"}, "min_confidence": 1.0})
    assert unsure.build().grounded(INSTRUCTION) == INSTRUCTION
