"""`etts serve` options that change the embodiment: chunk length, chunk fill, episode detection."""

from __future__ import annotations

import pytest

from etts.config import ConfigError
from etts.serve.build import adjust_mapping, chunk_metadata
from etts.serve.mapping import PRESETS


def test_chunk_options_and_the_metadata_that_states_them() -> None:
    libero = PRESETS["libero"]
    assert libero.chunk_fill == "auto"  # resolved per policy by the server; unresolved it is the rollout
    assert chunk_metadata(libero, 1)["fill"] == "rollout" and chunk_metadata(libero, 1)["rollout"]["gain"] == 0.013
    assert chunk_metadata(libero, 50)["fill"] == "policy"  # a chunk head long enough
    assert chunk_metadata(libero, None)["fill"] == "policy"  # unknown: its replies, held if short
    held = adjust_mapping(libero, 8, True, "hold")
    meta = chunk_metadata(held, 1)
    assert (meta["length"], meta["fill"]) == (8, "hold") and "rollout" not in meta
    head = chunk_metadata(adjust_mapping(libero, None, True, "head"), 1)
    assert head["fill"] == "head" and "chunk head" in head["description"] and "first actions" in head["decision"]
    off = adjust_mapping(libero, None, False)
    assert off.episodes.prompt is False and off.episodes.state_jump == 0.0 and off.action_chunk == 5


def test_bad_chunk_options_name_the_problem() -> None:
    with pytest.raises(ConfigError, match="--chunk must be >= 1"):
        adjust_mapping(PRESETS["libero"], 0, True)
    with pytest.raises(ConfigError, match="rollout is unusable"):
        adjust_mapping(PRESETS["tabletop"], 3, True, "rollout")  # no state model for the tabletop


def test_auto_fill_resolves_to_the_policys_chunk_head_else_rollout_else_hold(tmp_path) -> None:
    from etts.models.checkpoint import random_model, save_model
    from etts.models.chunk_head import for_policy, save_chunk_head, weights_digest
    from etts.models.vocab import Vocab
    from etts.policies.embedded import EmbeddedECoTConfig
    from etts.serve.build import resolve_fill
    from tests.models import synthetic

    model = random_model(Vocab.from_labels(synthetic.steps().labels), seed=1, **synthetic.SMALL)
    plain = save_model(model, tmp_path / "plain")
    with_head = save_model(model, tmp_path / "with_head")
    head = for_policy(model, horizon=5, hidden=8)
    head.config.policy_digest = weights_digest(with_head)
    save_chunk_head(head, with_head)
    auto = PRESETS["libero"]
    policy = EmbeddedECoTConfig(checkpoint=str(with_head)).build()
    assert resolve_fill(auto, policy, 1).chunk_fill == "head" and policy.chunk_head is not None
    assert resolve_fill(auto, EmbeddedECoTConfig(checkpoint=str(plain)).build(), 1).chunk_fill == "rollout"
    longer = adjust_mapping(PRESETS["libero"], 8, True, "auto")  # the head predicts 5: too short for 8
    assert resolve_fill(longer, EmbeddedECoTConfig(checkpoint=str(with_head)).build(), 1).chunk_fill == "rollout"
    tabletop = adjust_mapping(PRESETS["tabletop"], 3, True, "auto")  # no rollout model there
    assert resolve_fill(tabletop, object(), 1).chunk_fill == "hold"
    rollout = adjust_mapping(PRESETS["libero"], None, True, "rollout")
    assert resolve_fill(rollout, policy, 1) is rollout  # explicit fills stay
