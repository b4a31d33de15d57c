"""`instruction_grounded`: the base policy reads the canonical instruction of the grounded plan."""

from __future__ import annotations

import numpy as np
import pytest

from etts.config import parse
from etts.models.plan_grounding import fit
from etts.policies.grounded import InstructionGroundedConfig, InstructionGroundedPolicy
from etts.types import Observation, Prompt, Reasoning

PLATE, STOVE = "move to the bowl, place it on the plate", "move to the bowl, place it on the stove"
CANON = {PLATE: "put the bowl on the plate", STOVE: "put the bowl on the stove"}


def grounding():
    return fit(["put the bowl on the plate", "set the dish onto the plate", "put the bowl on the stove", "place the dish on the cooktop"],
               [PLATE, PLATE, STOVE, STOVE], instructions=CANON)


class Recorder:
    reasoning_format, action_dim = "text", 2

    def __init__(self):
        self.prompts: list[Prompt] = []

    def reset(self):
        self.prompts.clear()

    def sample_reasoning(self, obs, prompt, n, rng):
        self.prompts.append(prompt)
        return [Reasoning(text="x", format="text")] * n

    def sample_actions(self, obs, prompt, reasoning, n, rng):
        self.prompts.append(prompt)
        return np.zeros((n, 2))


OBS = Observation(images={"agentview": np.zeros((4, 4, 3), np.uint8)}, state=np.zeros(8), instruction="dish on the cooktop")


def test_prompts_carry_the_canonical_instruction_and_keep_their_feedback():
    base = Recorder()
    pol = InstructionGroundedPolicy(base, grounding(), 0.0)
    rng = np.random.default_rng(0)
    r = pol.sample_reasoning(OBS, Prompt("position the dish on the cooktop", "The plan should be: x.", "prev"), 2, rng)
    pol.sample_actions(OBS, Prompt("position the dish on the cooktop"), r[0], 3, rng)
    assert [p.instruction for p in base.prompts] == ["put the bowl on the stove"] * 2
    assert base.prompts[0].feedback == "The plan should be: x." and base.prompts[0].previous_reasoning == "prev"
    assert pol.reasoning_format == "text" and pol.action_dim == 2  # forwarded
    unsure = InstructionGroundedPolicy(Recorder(), grounding(), 1.0)
    assert unsure.grounded("position the dish on the cooktop") == "position the dish on the cooktop"


def test_a_model_without_canonical_instructions_is_refused(tmp_path):
    fit(["a b"], ["plan a"]).save(tmp_path)
    cfg = parse(InstructionGroundedConfig, {"model": str(tmp_path), "base": {"type": "tabletop_scripted"}})
    with pytest.raises(ValueError, match="no canonical instructions"):
        cfg.build()
    with pytest.raises(ValueError, match="policy.model is required"):
        parse(InstructionGroundedConfig, {"base": {"type": "tabletop_scripted"}}).build()
