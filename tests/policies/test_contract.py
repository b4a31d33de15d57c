"""The `ReasoningPolicy` contract, over every registered policy, each against the nearest real thing.

A new adapter must add a builder to `BUILDERS` (the completeness test fails otherwise): a
config that builds it offline plus an observation it can act on.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from etts.policies.composed import ComposedConfig, HFPlannerConfig
from etts.policies.ecot import ECoTConfig
from etts.policies.er1 import ER1Config
from etts.policies.molmoact import MolmoActConfig
from etts.policies.openpi import OpenPIConfig
from etts.protocols import ReasoningPolicy
from etts.reasoning import format_names
from etts.registry import POLICIES
from etts.types import Observation, Prompt, Reasoning
from tests.policies.common import observation, pinhole
from tests.policies.openpi_server import LoopbackServer, NoisyChunkPolicy

# openpi-client 0.1.2 opens its connection without a context manager; websockets 17 warns about it.
pytestmark = pytest.mark.filterwarnings("ignore:connect\\(\\) must be used:DeprecationWarning")

HF = {"dtype": "float32", "device": "cpu", "trust_remote_code": False}


def _hf_obs(ctx: dict[str, Any]) -> Observation:
    cam = pinhole(256, 256, depth=np.full((256, 256), 0.9))
    return observation(ctx["image"], cameras={"agentview": cam})


def _embedded(ctx: dict[str, Any]) -> tuple[Any, Observation]:
    from etts.models.checkpoint import random_model, save_model
    from etts.models.vocab import Vocab
    from etts.policies.embedded import EmbeddedECoTConfig
    from tests.models import synthetic

    path = Path(ctx["ckpt"]).parent / "embedded_ecot"
    if not path.is_dir():
        save_model(random_model(Vocab.from_labels(synthetic.steps().labels), **synthetic.SMALL), path)
    img = ctx["image"]  # 256 px: the policy resizes to its own input size
    obs = Observation(images={"agentview": img, "wrist": img}, state=np.zeros(8, np.float32), instruction="put the spoon on the towel")
    return EmbeddedECoTConfig(checkpoint=str(path)), obs


def _tabletop(ctx: dict[str, Any]) -> tuple[Any, Observation]:
    from etts.envs.tabletop import TabletopEnv

    return POLICIES.get("tabletop_scripted")(), TabletopEnv().reset("tabletop/0", 0, 0)


def _buttons(ctx: dict[str, Any]) -> tuple[Any, Observation]:
    from etts.envs.buttons import TabletopButtonsEnv

    return POLICIES.get("tabletop_buttons_scripted")(), TabletopButtonsEnv().reset("tabletop_buttons/0", 0, 0)


def _grounded(ctx: dict[str, Any]) -> tuple[Any, Observation]:
    from etts.models.plan_grounding import fit
    from etts.policies.grounded import InstructionGroundedConfig

    folder = Path(ctx["ckpt"]).parent / "plan_grounding"
    fit(["put the spoon on the towel", "spoon onto the cloth"], ["move to the spoon"] * 2,
        instructions={"move to the spoon": "put the spoon on the towel"}).save(folder)
    base, obs = _embedded(ctx)
    return InstructionGroundedConfig(base=base, model=str(folder)), obs


def _simpler_expert(ctx: dict[str, Any]) -> tuple[Any, Observation]:
    from etts.policies.simpler_expert import SimplerExpertConfig

    privileged = {"task": "widowx_carrot_on_plate", "tcp_pose": [-0.15, 0.03, 1.0, 0, 0, 0, 1],
                  "source_obj_pose": [-0.24, -0.08, 0.89, 0, 0, 0, 1], "target_obj_pose": [-0.24, 0.08, 0.87, 1, 0, 0, 0]}
    obs = Observation(images={"3rd_view_camera": ctx["image"]}, state=np.zeros(9, np.float32),
                      instruction="put carrot on plate", privileged=privileged)
    return SimplerExpertConfig(action_noise=0.005), obs


BUILDERS: dict[str, Callable[[dict[str, Any]], tuple[Any, Observation]]] = {
    "ecot": lambda c: (ECoTConfig(checkpoint=c["ckpt"], image_placeholder="<image>", max_reasoning_tokens=24, **HF),
                       _hf_obs(c)),
    "molmoact": lambda c: (MolmoActConfig(checkpoint=c["ckpt"], image_in_chat=True, nest_images=False,
                                          max_reasoning_tokens=24, max_action_tokens=24, **HF), _hf_obs(c)),
    "er1": lambda c: (ER1Config(checkpoint=c["ckpt"], max_new_tokens=24, **HF), _hf_obs(c)),
    "openpi": lambda c: (OpenPIConfig(port=c["port"]), _hf_obs(c)),
    "composed": lambda c: (ComposedConfig(planner=HFPlannerConfig(checkpoint=c["ckpt"], max_new_tokens=8,
                                                                 dtype="float32", device="cpu"),
                                          actor=OpenPIConfig(port=c["port"])), _hf_obs(c)),
    "tabletop_scripted": _tabletop,
    "tabletop_buttons_scripted": _buttons,
    "embedded_ecot": _embedded,
    "instruction_grounded": _grounded,
    "simpler_expert": _simpler_expert,
}


def test_every_registered_policy_has_a_contract_builder():
    # `test_*` names are test doubles that other test modules register (e.g. a crashing policy).
    shipped = {n for n in POLICIES.names() if not n.startswith("test_")}
    assert shipped <= set(BUILDERS), shipped - set(BUILDERS)


@pytest.fixture(scope="module")
def server():
    with LoopbackServer(NoisyChunkPolicy(horizon=3)) as s:
        yield s


@pytest.mark.parametrize("name", sorted(BUILDERS))
def test_contract(name, checkpoint, image, server):
    cfg, obs = BUILDERS[name]({"ckpt": str(checkpoint), "image": image, "port": server.port})
    assert cfg.type == name
    policy = cfg.build()
    assert isinstance(policy, ReasoningPolicy)
    assert policy.reasoning_format in [*format_names(), "tabletop", "buttons"]
    policy.reset()
    for prompt in (Prompt(obs.instruction), Prompt(obs.instruction, "Align the gripper first.", "previous")):
        traces = policy.sample_reasoning(obs, prompt, 2, np.random.default_rng(0))
        assert len(traces) == 2 and all(isinstance(t, Reasoning) for t in traces)
        assert all(t.format == policy.reasoning_format and t.complete == (not t.missing) for t in traces)
        acts = policy.sample_actions(obs, prompt, traces[0], 3, np.random.default_rng(0))
        assert acts.shape[0] == 3 and acts.shape[-1] == policy.action_dim and acts.ndim in (2, 3)
        assert np.all(np.isfinite(acts))
