"""`molmoact`: depth + trace reasoning, then N action continuations parsed from token strings.

On the tiny LLaVA checkpoint (MolmoAct's class is remote code), prompted with MolmoAct's real
prompt through a chat template and taught a MolmoAct answer; the action is decoded by the
`builtin` parser (the arithmetic of MolmoAct's `parse_action`, with the checkpoint's tokenizer).
"""

from __future__ import annotations

import numpy as np
import pytest

from etts.policies.molmoact import MolmoActConfig, action_token_lists
from etts.reasoning.molmoact import MOLMOACT
from etts.types import Prompt
from tests.policies.common import INSTRUCTION, MOLMO_BINS, MOLMO_DEPTH, MOLMO_TRACE, NORM_STATS


def molmoact_unnormalize(bins: list[int]) -> np.ndarray:
    edges = np.linspace(-1, 1, 256)
    centers = (edges[:-1] + edges[1:]) / 2
    norm = centers[np.clip(np.asarray(bins) - 1, 0, 254)]
    st = NORM_STATS["bridge_orig"]["action"]
    lo, hi = np.array(st["q01"]), np.array(st["q99"])
    mask = np.array(st["mask"]).copy()
    mask[-1] = False
    return np.where(mask, 0.5 * (norm + 1) * (hi - lo) + lo, norm)


def build(checkpoint, **kw):
    cfg = dict(checkpoint=str(checkpoint), dtype="float32", device="cpu", image_in_chat=True, nest_images=False,
               trust_remote_code=False, reasoning_temperature=0.0, action_temperature=0.0,
               max_reasoning_tokens=150, max_action_tokens=40, action_parser="builtin")
    cfg.update(kw)
    return MolmoActConfig(**cfg).build()


@pytest.fixture(scope="module")
def policy(checkpoint):
    return build(checkpoint)


def test_reasoning_has_the_depth_tokens_and_trace(policy, scene_obs):
    [trace] = policy.sample_reasoning(scene_obs, Prompt(INSTRUCTION), 1, np.random.default_rng(0))
    assert trace.complete and trace.format == "molmoact"
    assert trace.fields["depth"] == MOLMO_DEPTH and trace.fields["points"] == MOLMO_TRACE
    assert trace.text == MOLMOACT.format({"depth": MOLMO_DEPTH, "points": MOLMO_TRACE})


def test_actions_are_parsed_and_unnormalised(policy, scene_obs):
    prompt = Prompt(INSTRUCTION)
    [trace] = policy.sample_reasoning(scene_obs, prompt, 1, np.random.default_rng(0))
    acts = policy.sample_actions(scene_obs, prompt, trace, 2, np.random.default_rng(0))
    assert acts.shape == (2, 7) and policy.unparsed == 0
    np.testing.assert_allclose(acts, np.tile(molmoact_unnormalize(MOLMO_BINS), (2, 1)))


def test_chunks_and_unparseable_samples(checkpoint, scene_obs):
    pol = build(checkpoint, chunk=3, action_temperature=2.0, max_action_tokens=6)
    trace = MOLMOACT.parse(MOLMOACT.format({"depth": MOLMO_DEPTH, "points": MOLMO_TRACE}))
    acts = pol.sample_actions(scene_obs, Prompt(INSTRUCTION), trace, 3, np.random.default_rng(0))
    assert acts.shape == (3, 3, 7) and np.all(np.isfinite(acts))
    assert pol.unparsed == 3  # 6 tokens cannot hold a 7-token list: neutral actions, counted


def test_builtin_parser_reads_token_string_lists(policy):
    tok = policy.tokenizer
    names = tok.convert_ids_to_tokens([tok.vocab_size - b for b in MOLMO_BINS])
    text = f"... the action that the robot should take is {names!s}. [[1, 2]] ['a', 'b']"
    assert action_token_lists(text, 7) == [list(names)]
    np.testing.assert_allclose(policy.parse_action(text)[0], molmoact_unnormalize(MOLMO_BINS))
    assert policy.parse_action("the action that the robot should take is [1, 2, 3, 4, 5, 6, 7]") is None


def test_feedback_prompt_runs(checkpoint, scene_obs):
    pol = build(checkpoint, reasoning_temperature=1.0, max_reasoning_tokens=10)
    fb = Prompt(INSTRUCTION, feedback="Move lower.", previous_reasoning="The trajectory of the end effector is [[1, 2]].")
    traces = pol.sample_reasoning(scene_obs, fb, 2, np.random.default_rng(0))
    assert len(traces) == 2 and all(t.format == "molmoact" for t in traces)
