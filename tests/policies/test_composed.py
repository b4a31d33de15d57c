"""`composed`: a planner VLM writes the subtask, a language-conditioned actor (openpi here) acts on it."""

from __future__ import annotations

import numpy as np
import pytest

from etts.config import ConfigError, parse_component
from etts.policies.base import PolicyConfig
from etts.policies.composed import ComposedConfig, FixedPlannerConfig, HFPlannerConfig
from etts.policies.openpi import OpenPIConfig
from etts.types import Prompt
from tests.policies.common import INSTRUCTION, PLANNER_ANSWER
from tests.policies.openpi_server import LoopbackServer, NoisyChunkPolicy

# openpi-client 0.1.2 opens its connection without a context manager; websockets 17 warns about it.
pytestmark = pytest.mark.filterwarnings("ignore:connect\\(\\) must be used:DeprecationWarning")


@pytest.fixture
def server():
    with LoopbackServer(NoisyChunkPolicy(horizon=2)) as s:
        yield s


def test_planner_subtask_is_the_reasoning_and_the_actor_prompt(checkpoint, server, scene_obs):
    cfg = ComposedConfig(
        planner=HFPlannerConfig(checkpoint=str(checkpoint), dtype="float32", device="cpu", temperature=0.0),
        actor=OpenPIConfig(port=server.port),
    )
    pol = cfg.build()
    traces = pol.sample_reasoning(scene_obs, Prompt(INSTRUCTION), 2, np.random.default_rng(0))
    assert [t.fields["subtask"] for t in traces] == [PLANNER_ANSWER] * 2 and all(t.complete for t in traces)
    acts = pol.sample_actions(scene_obs, Prompt(INSTRUCTION), traces[0], 3, np.random.default_rng(0))
    assert acts.shape == (3, 2, 7)
    assert [r["prompt"] for r in server.policy.received] == [PLANNER_ANSWER] * 3


def test_actor_can_keep_the_instruction(server, scene_obs):
    pol = ComposedConfig(planner=FixedPlannerConfig(subtasks=["grasp the spoon"]),
                         actor=OpenPIConfig(port=server.port), actor_prompt="instruction").build()
    [trace] = pol.sample_reasoning(scene_obs, Prompt(INSTRUCTION), 1, np.random.default_rng(0))
    assert trace.fields["subtask"] == "grasp the spoon"
    pol.sample_actions(scene_obs, Prompt(INSTRUCTION), trace, 1, np.random.default_rng(0))
    assert server.policy.received[-1]["prompt"] == INSTRUCTION


def test_hf_planner_sees_the_feedback_prompt(checkpoint, scene_obs):
    planner = HFPlannerConfig(checkpoint=str(checkpoint), dtype="float32", device="cpu", max_new_tokens=6).build()
    out = planner.sample_subtasks(scene_obs, Prompt(INSTRUCTION, "Grasp first.", PLANNER_ANSWER), 3,
                                  np.random.default_rng(0))
    assert len(out) == 3 and all(isinstance(s, str) and "\n" not in s for s in out)


def test_fixed_planner_draws_with_the_callers_generator(scene_obs):
    p = FixedPlannerConfig(subtasks=["a", "b", "c"]).build()
    draw = lambda seed: p.sample_subtasks(scene_obs, Prompt("x"), 20, np.random.default_rng(seed))  # noqa: E731
    assert draw(1) == draw(1) and set(draw(1)) == {"a", "b", "c"}
    assert FixedPlannerConfig().build().sample_subtasks(scene_obs, Prompt("do it"), 2, np.random.default_rng(0)) == [
        "do it", "do it"]


def test_yaml_shaped_config_nests_planner_and_actor():
    cfg = parse_component(PolicyConfig, {"type": "composed", "planner": {"type": "hf", "checkpoint": "x"},
                                         "actor": {"type": "openpi", "port": 9000}}, "policy")
    assert isinstance(cfg.planner, HFPlannerConfig) and cfg.actor.port == 9000
    with pytest.raises(ConfigError, match=r"policy.planner.type: unknown planner 'hff'; did you mean 'hf'"):
        parse_component(PolicyConfig, {"type": "composed", "planner": {"type": "hff"}}, "policy")
