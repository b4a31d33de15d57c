"""The composed policy's planner on an `etts.backends` engine (a tiny Qwen2.5-VL built offline)."""

from __future__ import annotations

import numpy as np

from etts.config import parse
from etts.policies.composed import BackendPlanner, ComposedConfig
from etts.types import Prompt
from tests.conftest import make_obs


def test_backend_planner_samples_subtasks_through_the_engine():
    cfg = parse(ComposedConfig, {
        "planner": {"type": "backend", "backend": {"type": "transformers", "model": "tiny:32", "device": "cpu"},
                    "max_new_tokens": 6, "temperature": 1.0},
        "actor": {"type": "tabletop_scripted"},
    }, "policy")
    planner = cfg.planner.build()
    assert isinstance(planner, BackendPlanner)
    obs = make_obs()
    subtasks = planner.sample_subtasks(obs, Prompt(obs.instruction), 3, np.random.default_rng(0))
    assert len(subtasks) == 3 and all(isinstance(s, str) for s in subtasks)
    again = planner.sample_subtasks(obs, Prompt(obs.instruction), 3, np.random.default_rng(0))
    assert again == subtasks  # seeded from the step's generator
    fb = planner.sample_subtasks(obs, Prompt(obs.instruction, "Grasp the red block first.", "move left"), 2,
                                 np.random.default_rng(1))
    assert len(fb) == 2
