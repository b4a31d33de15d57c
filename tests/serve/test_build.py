"""`etts serve` options that change the embodiment: chunk length, chunk fill, episode detection."""

from __future__ import annotations

import pytest

from etts.config import ConfigError
from etts.serve.build import adjust_mapping, chunk_metadata
from etts.serve.mapping import PRESETS


def test_chunk_options_and_the_metadata_that_states_them() -> None:
    libero = PRESETS["libero"]
    assert chunk_metadata(libero, 1)["fill"] == "rollout" and chunk_metadata(libero, 1)["rollout"]["gain"] == 0.013
    assert chunk_metadata(libero, 50)["fill"] == "policy"  # a chunk head long enough
    assert chunk_metadata(libero, None)["fill"] == "policy"  # unknown: its replies, held if short
    held = adjust_mapping(libero, 8, True, "hold")
    meta = chunk_metadata(held, 1)
    assert (meta["length"], meta["fill"]) == (8, "hold") and "rollout" not in meta
    off = adjust_mapping(libero, None, False)
    assert off.episodes.prompt is False and off.episodes.state_jump == 0.0 and off.action_chunk == 5


def test_bad_chunk_options_name_the_problem() -> None:
    with pytest.raises(ConfigError, match="--chunk must be >= 1"):
        adjust_mapping(PRESETS["libero"], 0, True)
    with pytest.raises(ConfigError, match="rollout is unusable"):
        adjust_mapping(PRESETS["tabletop"], 3, True, "rollout")  # no state model for the tabletop
