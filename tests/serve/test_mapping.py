"""Observation mapping: openpi-style key presets -> Observation, with errors that name the key."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from etts.config import ConfigError
from etts.envs.tabletop import TabletopEnv
from etts.policies.conventions import IMAGE_TRANSFORMS, transform_image
from etts.serve.mapping import PRESETS, STEP_KEY, ObservationError, load_mapping, to_frame, to_observation


def _libero_frame(rng: np.random.Generator) -> dict:
    # The keys and layout openpi's examples/libero/main.py sends.
    return {
        "observation/image": rng.integers(0, 255, (224, 224, 3), dtype=np.uint8),
        "observation/wrist_image": rng.integers(0, 255, (224, 224, 3), dtype=np.uint8),
        "observation/state": rng.normal(size=8),
        "prompt": "put the bowl on the plate",
    }


def test_libero_preset_maps_cameras_state_and_prompt() -> None:
    frame = _libero_frame(np.random.default_rng(0))
    frame["observation/state"] = frame["observation/state"].astype(np.float32)
    for k in ("observation/image", "observation/state"):
        frame[k].flags.writeable = False  # as decoded from a frame
    obs = to_observation(frame, PRESETS["libero"], step=4)
    assert list(obs.images) == ["agentview", "wrist"]
    # openpi's LIBERO images are the upright scene mirrored left-right: the preset mirrors them back
    np.testing.assert_array_equal(obs.image, frame["observation/image"][:, ::-1])
    np.testing.assert_array_equal(obs.images["wrist"], frame["observation/wrist_image"][:, ::-1])
    assert obs.state.dtype == np.float32 and obs.state.shape == (8,)
    np.testing.assert_allclose(obs.state, frame["observation/state"], rtol=1e-6)
    assert obs.instruction == "put the bowl on the plate" and obs.step == 4 and not obs.privileged
    assert obs.image.flags.writeable and obs.state.flags.writeable  # policies may work in place


def test_droid_preset_concatenates_joint_and_gripper_state() -> None:
    rng = np.random.default_rng(1)
    frame = {  # openpi's examples/droid/main.py
        "observation/exterior_image_1_left": rng.integers(0, 255, (224, 224, 3), dtype=np.uint8),
        "observation/wrist_image_left": rng.integers(0, 255, (224, 224, 3), dtype=np.uint8),
        "observation/joint_position": rng.normal(size=7),
        "observation/gripper_position": np.array([0.3]),
        "prompt": "wipe the table",
    }
    obs = to_observation(frame, PRESETS["droid"], step=0)
    assert list(obs.images) == ["exterior_image_1_left", "wrist_image_left"]
    np.testing.assert_allclose(obs.state[:7], frame["observation/joint_position"], rtol=1e-6)
    assert obs.state[7] == pytest.approx(0.3)


def test_chw_and_float_images_are_converted_to_upright_uint8_hwc() -> None:
    frame = _libero_frame(np.random.default_rng(2))
    hwc = frame["observation/image"]
    frame["observation/image"] = hwc.transpose(2, 0, 1).astype(np.float32) / 255.0
    del frame["observation/wrist_image"]  # optional
    obs = to_observation(frame, replace(PRESETS["libero"], image_transform="none"), step=0)
    assert list(obs.images) == ["agentview"]
    np.testing.assert_array_equal(obs.image, hwc)


def test_openpi_libero_preprocessing_is_undone_by_the_libero_preset() -> None:
    env = TabletopEnv()
    upright = env.reset(env.tasks()[0].name, 0, 1).image
    raw = upright[::-1]  # LIBERO/robosuite renders: OpenGL rows, bottom-up
    sent = np.ascontiguousarray(raw[::-1, ::-1])  # openpi's examples/libero/main.py: rotate 180 degrees
    frame = {"observation/image": sent, "observation/state": np.zeros(8), "prompt": "p"}
    np.testing.assert_array_equal(to_observation(frame, PRESETS["libero"], step=0).image, upright)


@pytest.mark.parametrize("name", list(IMAGE_TRANSFORMS))
def test_image_transforms_are_involutions_and_round_trip_through_to_frame(name: str) -> None:
    img = np.random.default_rng(5).integers(0, 255, (6, 9, 3), dtype=np.uint8)
    assert np.array_equal(transform_image(transform_image(img, name), name), img)
    assert (name == "none") == np.array_equal(transform_image(img, name), img)
    mapping = replace(PRESETS["libero"], image_transform=name)
    obs = to_observation({"observation/image": img, "observation/state": np.zeros(8), "prompt": "p"}, mapping, 0)
    np.testing.assert_array_equal(to_frame(obs, mapping)["observation/image"], img)


def test_metadata_states_the_convention_chunk_and_boundaries_as_fields() -> None:
    d = PRESETS["libero"].describe()
    assert d["image_transform"]["name"] == "hflip" and d["image_transform"]["server_applies"] == "hflip"
    assert d["image_transform"]["applies_to"] == ["observation/image", "observation/wrist_image"]
    assert d["required_images"] == ["observation/image"]
    assert d["episode_boundary"] == {"prompt_change": True, "state_jump": 0.15, "state_dims": [0, 1, 2]}
    assert PRESETS["libero"].action_chunk == 5 and PRESETS["droid"].action_chunk == 10


def test_cameras_a_policy_needs_become_required() -> None:
    libero = PRESETS["libero"].requiring(("agentview", "wrist"))
    assert libero.optional_images == [] and PRESETS["libero"].optional_images == ["observation/wrist_image"]
    frame = _libero_frame(np.random.default_rng(6))
    del frame["observation/wrist_image"]
    with pytest.raises(ObservationError, match="'observation/wrist_image'"):
        to_observation(frame, libero, step=0)
    with pytest.raises(ConfigError, match=r"needs camera\(s\) \['depth'\].*agentview"):
        PRESETS["libero"].requiring(("depth",))


def test_bad_conventions_name_the_key_and_the_allowed_values(tmp_path: Path) -> None:
    (tmp_path / "a.yaml").write_text("images: {a: b}\nstate: {}\nimage_transform: mirror\n")
    with pytest.raises(ConfigError, match="image_transform must be one of 'none', 'hflip', 'vflip', 'rot180'"):
        load_mapping(tmp_path / "a.yaml")
    (tmp_path / "b.yaml").write_text("images: {a: b}\nstate: {}\naction_chunk: 0\n")
    with pytest.raises(ConfigError, match="action_chunk must be an integer >= 1"):
        load_mapping(tmp_path / "b.yaml")
    (tmp_path / "c.yaml").write_text("images: {a: b}\nstate: {}\nepisodes: {state_jump: 0.1, jump: x}\n")
    with pytest.raises(ConfigError, match=r"episodes.jump.*allowed: prompt, state_dims, state_jump"):
        load_mapping(tmp_path / "c.yaml")
    with pytest.raises(ValueError, match="allowed: none, hflip, vflip, rot180"):
        transform_image(np.zeros((2, 2, 3), np.uint8), "flip")


def test_missing_keys_are_all_named_with_a_hint_for_near_misses() -> None:
    frame = _libero_frame(np.random.default_rng(3))
    frame["observation/states"] = frame.pop("observation/state")
    del frame["prompt"]
    with pytest.raises(ObservationError) as e:
        to_observation(frame, PRESETS["libero"], step=0)
    msg = str(e.value)
    assert "'observation/state' (got 'observation/states'?)" in msg and "'prompt'" in msg and "libero" in msg


@pytest.mark.parametrize(
    ("key", "value", "message"),
    [
        ("observation/state", np.zeros(7), "must have 8 values"),
        ("observation/state", np.array([np.nan] * 8), "non-finite"),
        ("observation/state", "abc", "numeric vector"),
        ("observation/image", np.zeros((224, 224), dtype=np.uint8), "HxWx3"),
        ("observation/image", np.zeros((224, 224, 4), dtype=np.uint8), "HxWx3"),
        ("observation/image", np.full((8, 8, 3), 2.0), r"\[0, 1\]"),
        ("observation/image", np.zeros((8, 8, 3), dtype=np.int16), "uint8 or float"),
        ("observation/image", [[1, 2, 3]], "image array"),
        ("prompt", 3, "must be a string"),
        (STEP_KEY, -1, "non-negative int"),
    ],
)
def test_mis_shaped_values_name_the_key(key: str, value: object, message: str) -> None:
    frame = _libero_frame(np.random.default_rng(4))
    frame[key] = value
    with pytest.raises(ObservationError, match=message) as e:
        to_observation(frame, PRESETS["libero"], step=0)
    assert f"'{key}'" in str(e.value)


def test_non_dict_request_is_an_observation_error() -> None:
    with pytest.raises(ObservationError, match="must be a dict"):
        to_observation([1, 2], PRESETS["libero"], step=0)


def test_tabletop_frames_round_trip_including_privileged_state() -> None:
    env = TabletopEnv()
    obs = env.reset(env.tasks()[1].name, 0, 7)
    mapping = PRESETS["tabletop"]
    back = to_observation(to_frame(obs, mapping, with_step=True), mapping, step=99)
    np.testing.assert_array_equal(back.image, obs.image)
    np.testing.assert_array_equal(back.state, obs.state)
    assert back.instruction == obs.instruction and back.step == obs.step
    assert back.privileged["target_block"] == obs.privileged["target_block"]
    frame = to_frame(obs, mapping)
    frame["etts/privileged"] = {"blocks": {}}
    with pytest.raises(ObservationError, match="lacks"):
        to_observation(frame, mapping, step=0)


def test_custom_embodiment_from_yaml(tmp_path: Path) -> None:
    path = tmp_path / "ur5.yaml"
    path.write_text("images: {base_rgb: front}\nstate: {joints: 6, gripper: 1}\nprompt: task\n")
    mapping = load_mapping(path)
    assert mapping.name == "ur5"
    frame = {"base_rgb": np.zeros((4, 4, 3), np.uint8), "joints": np.ones(6), "gripper": [0.0], "task": "go"}
    obs = to_observation(frame, mapping, step=0)
    assert obs.state.shape == (7,) and list(obs.images) == ["front"]
    with pytest.raises(ConfigError, match="unknown embodiment"):
        load_mapping("franka")
    (tmp_path / "bad.yaml").write_text("images: {a: b}\nstate: {}\ncolour: red\n")
    with pytest.raises(ConfigError, match="colour"):
        load_mapping(tmp_path / "bad.yaml")
