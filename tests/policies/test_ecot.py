"""`ecot`: reasoning sampled, then N action-token sequences after the trace, decoded with norm_stats.

Runs on the tiny LLaVA checkpoint (see `tests/policies/tiny.py`; the real OpenVLA class is remote
code): it is loaded through `ECoTConfig.build` from its folder, prompted with the real E-CoT
prompt, and taught one E-CoT answer, so greedy decoding must reproduce that trace and its seven
action tokens exactly, and the decoded actions must equal OpenVLA's arithmetic on them.
"""

from __future__ import annotations

import numpy as np
import pytest

from etts.policies import _hf
from etts.policies.ecot import ECoTConfig
from etts.reasoning.ecot import ECOT
from etts.types import Prompt
from tests.policies.common import ECOT_ANSWER_TRACE, ECOT_BINS, INSTRUCTION, NORM_STATS


def openvla_unnormalize(bins: list[int]) -> np.ndarray:
    """OpenVLA's predict_action on discretised bins, written out independently."""
    edges = np.linspace(-1, 1, 256)
    centers = (edges[:-1] + edges[1:]) / 2
    norm = centers[np.clip(np.asarray(bins) - 1, 0, 254)]
    st = NORM_STATS["bridge_orig"]["action"]
    lo, hi = np.array(st["q01"]), np.array(st["q99"])
    return np.where(st["mask"], 0.5 * (norm + 1) * (hi - lo) + lo, norm)


def build(checkpoint, **kw):
    cfg = dict(checkpoint=str(checkpoint), dtype="float32", device="cpu", image_placeholder="<image>",
               trust_remote_code=False, reasoning_temperature=0.0, action_temperature=0.0, max_reasoning_tokens=200)
    cfg.update(kw)
    return ECoTConfig(**cfg).build()


@pytest.fixture(scope="module")
def policy(checkpoint):
    return build(checkpoint)


def test_greedy_reasoning_is_the_taught_trace(policy, scene_obs):
    traces = policy.sample_reasoning(scene_obs, Prompt(INSTRUCTION), 2, np.random.default_rng(0))
    assert [t.text for t in traces] == [ECOT_ANSWER_TRACE] * 2
    assert all(t.complete and t.format == "ecot" for t in traces)
    assert traces[0].fields == ECOT.parse(ECOT_ANSWER_TRACE).fields
    assert traces[0].fields["boxes"]["spoon"] == [84, 112, 121, 139]


def test_greedy_actions_follow_the_trace_and_decode_like_openvla(policy, scene_obs):
    prompt = Prompt(INSTRUCTION)
    [trace] = policy.sample_reasoning(scene_obs, prompt, 1, np.random.default_rng(0))
    acts = policy.sample_actions(scene_obs, prompt, trace, 3, np.random.default_rng(0))
    assert acts.shape == (3, 7) and policy.action_dim == 7
    np.testing.assert_allclose(acts, np.tile(openvla_unnormalize(ECOT_BINS), (3, 1)))


def test_a_trace_from_text_conditions_actions_the_same_way(checkpoint, scene_obs):
    fresh = build(checkpoint)  # nothing cached: the prefix is tokenised from the trace text
    acts = fresh.sample_actions(scene_obs, Prompt(INSTRUCTION), ECOT.parse(ECOT_ANSWER_TRACE), 1, np.random.default_rng(0))
    np.testing.assert_allclose(acts[0], openvla_unnormalize(ECOT_BINS))


def test_sampled_actions_are_action_tokens_within_the_statistics(checkpoint, scene_obs):
    pol = build(checkpoint, action_temperature=3.0)
    trace = ECOT.parse(ECOT_ANSWER_TRACE)
    a = pol.sample_actions(scene_obs, Prompt(INSTRUCTION), trace, 12, np.random.default_rng(1))
    b = pol.sample_actions(scene_obs, Prompt(INSTRUCTION), trace, 12, np.random.default_rng(1))
    st = NORM_STATS["bridge_orig"]["action"]
    assert a.shape == (12, 7) and np.array_equal(a, b)  # seeded
    assert len({tuple(r) for r in a}) > 1  # sampled, not greedy
    assert np.all(a[:, :6] >= np.array(st["q01"][:6]) - 1e-9) and np.all(a[:, :6] <= np.array(st["q99"][:6]) + 1e-9)
    assert np.all(np.abs(a[:, 6]) <= 1.0)  # gripper is not un-normalised (mask false)


def test_feedback_prompt_and_truncated_traces_are_flagged_not_fatal(checkpoint, scene_obs):
    pol = build(checkpoint, reasoning_temperature=1.0, max_reasoning_tokens=12)
    fb = Prompt(INSTRUCTION, feedback="Align the gripper with the spoon.", previous_reasoning=ECOT_ANSWER_TRACE)
    traces = pol.sample_reasoning(scene_obs, fb, 3, np.random.default_rng(2))
    assert len(traces) == 3 and all(t.format == "ecot" and not t.complete for t in traces)
    acts = pol.sample_actions(scene_obs, fb, traces[0], 2, np.random.default_rng(2))
    assert acts.shape == (2, 7) and np.all(np.isfinite(acts))


def test_decode_action_tokens_matches_openvla_bins():
    v = 32000
    ids = np.array([[v - 1, v - 256, v - 128]])  # bins 1, 256, 128
    norm = _hf.decode_action_tokens(ids, v, None)
    centers = _hf.bin_centers(256)
    np.testing.assert_allclose(norm[0], [centers[0], centers[254], centers[127]])
    assert _hf.action_token_range(v) == (v - 256, v)


def test_statistics_selection():
    assert _hf.select_stats(NORM_STATS, None) == NORM_STATS["bridge_orig"]["action"]
    with pytest.raises(ValueError, match="not in the checkpoint's statistics"):
        _hf.select_stats(NORM_STATS, "libero")
    with pytest.raises(ValueError, match="set unnorm_key"):
        _hf.select_stats({"a": {}, "b": {}}, None)


def test_gripper_range_comes_from_the_action_statistics():
    """The gripper vote's two values: the gripper dim's q01/q99, whether the stats un-normalise it
    or leave its raw values to the bins (mask false); (-1, 1) without usable statistics."""
    stats = {"q01": [-0.1, -0.2, 0.0], "q99": [0.1, 0.2, 1.0], "mask": [True, True, True]}
    assert _hf.gripper_range(stats) == (0.0, 1.0)
    assert _hf.gripper_range({**stats, "mask": [True, True, False]}) == (0.0, 1.0)  # raw values, binned
    assert _hf.gripper_range({"q01": [0.0, 0.0], "q99": [0.0, 0.0], "min": [0.0, -1.0], "max": [1.0, 1.0]}) == (-1.0, 1.0)
    assert _hf.gripper_range({"q01": [0.0, 0.5], "q99": [1.0, 0.5]}) == (-1.0, 1.0)
    assert _hf.gripper_range(None) == (-1.0, 1.0)


def test_bridge_checkpoint_gripper_votes_at_the_unit_interval_midpoint(checkpoint, tmp_path):
    """With the Bridge statistics file E-CoT's checkpoint ships, the policy's gripper range is
    [0, 1], so RoboMonkey's vote reads decoded grippers 0.196 and 0.298 as closed (0), not open."""
    import json

    from etts.engine.strategies import gripper_range_of, majority_vote
    from tests.policies.common import BRIDGE_DATASET_STATISTICS

    path = tmp_path / "dataset_statistics.json"
    path.write_text(json.dumps(BRIDGE_DATASET_STATISTICS))
    policy = build(checkpoint, norm_stats_path=str(path), unnorm_key="bridge_orig")
    assert policy.gripper_range == (0.0, 1.0)
    assert majority_vote(np.array([0.196, 0.298]), gripper_range_of(policy)) == 0.0
    assert majority_vote(np.array([0.7, 0.298, 0.9]), gripper_range_of(policy)) == 1.0
