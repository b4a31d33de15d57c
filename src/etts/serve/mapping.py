"""Robot observation dicts (openpi key conventions) -> `etts.types.Observation`, per embodiment.

A robot client sends a flat dict such as openpi's LIBERO example::

    {"observation/image": HxWx3 uint8, "observation/wrist_image": HxWx3 uint8,
     "observation/state": (8,) float, "prompt": "put the bowl on the plate"}

An `ObsMapping` says which keys are camera images (and under which camera name the policy sees
them), which vectors are concatenated into the proprioceptive state, and where the instruction is.
Presets: `libero`, `droid` (openpi's DROID example keys) and `tabletop` (the etts test env, whose
scripted components also need the simulator's ground truth under `etts/privileged`). Any other
embodiment is a YAML file with the same fields.

An embodiment also fixes what openpi's example client for it expects back and how it sends images:
`action_chunk` (the least number of actions per reply: openpi's LIBERO loop asserts
`len(actions) >= replan_steps`, 5), `image_transform` (how the client's images differ from
upright ones: openpi's LIBERO loop rotates LIBERO's bottom-up renders by 180 degrees, which is the
upright image mirrored left-right, `hflip`), and when a frame starts a new episode for clients
that never send a reset (`EpisodeBoundary`).
"""

from __future__ import annotations

import difflib
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np

from etts.config import ConfigError, load_yaml, parse
from etts.policies.conventions import (
    IMAGE_TRANSFORMS,
    LIBERO_ROLLOUT,
    ChunkRollout,
    EpisodeBoundary,
    ImageTransform,
    transform_image,
)
from etts.types import Observation

STEP_KEY = "etts/step"
"""Optional int: the control step index (default: actions returned since the last reset)."""
PRIVILEGED_KEY = "etts/privileged"
"""Simulator ground truth, accepted only by mappings that name it (the tabletop test harness)."""


class ObservationError(ValueError):
    """An observation frame that does not match the server's mapping (missing or mis-shaped keys)."""


@dataclass
class ObsMapping:
    """How one embodiment's observation dict maps to an `Observation`.

    Attributes:
        name: embodiment name (shown in errors and the server metadata).
        images: frame key -> camera name; the first is the primary camera. Images are HxWx3 or
            3xHxW, uint8 or float in [0, 1], oriented as `image_transform` says.
        optional_images: image keys that may be missing (the server makes those of cameras the
            policy needs required, see `requiring`).
        state: frame key -> expected length (0: any); the vectors are concatenated in this order.
        prompt: key of the instruction string.
        privileged: key of a simulator ground-truth dict, or "" to ignore any sent.
        privileged_keys: keys the privileged dict must hold (when `privileged` is set, it is required).
        image_transform: how every image the client sends differs from upright (`IMAGE_TRANSFORMS`);
            the server undoes it before the policy sees the image.
        action_chunk: the least number of actions per reply (the client's replan horizon).
        chunk_fill: how the chunk of a policy that predicts fewer actions is filled: `hold` its
            action, `rollout` (query it again on the state `rollout` predicts), `head` (the
            policy's action-chunk head, e.g. the embedded policy's) or `auto` (`head` when the
            policy has one, else `rollout` when `rollout` is usable, else `hold`; the server
            resolves it when it loads the policy; docs/serving.md).
        rollout: the state model of `chunk_fill: rollout`.
        episodes: automatic episode boundaries for clients that send no reset.
    """

    name: str
    images: dict[str, str]
    state: dict[str, int]
    optional_images: list[str] = field(default_factory=list)
    prompt: str = "prompt"
    privileged: str = ""
    privileged_keys: list[str] = field(default_factory=list)
    image_transform: ImageTransform = "none"
    action_chunk: int = 1
    chunk_fill: Literal["hold", "rollout", "head", "auto"] = "hold"
    rollout: ChunkRollout = field(default_factory=ChunkRollout)
    episodes: EpisodeBoundary = field(default_factory=EpisodeBoundary)

    def __post_init__(self) -> None:
        if self.image_transform not in IMAGE_TRANSFORMS:
            raise ConfigError(f"embodiment.image_transform must be one of {', '.join(IMAGE_TRANSFORMS)}, "
                              f"got {self.image_transform!r}")
        if isinstance(self.action_chunk, bool) or not isinstance(self.action_chunk, int) or self.action_chunk < 1:
            raise ConfigError(f"embodiment.action_chunk must be an integer >= 1, got {self.action_chunk!r}")
        if self.chunk_fill == "rollout" and (why := self.rollout.check()):
            raise ConfigError(f"embodiment.chunk_fill is 'rollout' but embodiment.rollout is unusable: {why}")
        unknown = [k for k in self.optional_images if k not in self.images]
        if unknown:
            raise ConfigError(f"embodiment.optional_images {unknown} are not image keys ({list(self.images)})")

    def describe(self) -> dict[str, Any]:
        """Plain-data description for the server metadata."""
        return {
            "embodiment": self.name,
            "images": dict(self.images),
            "required_images": [k for k in self.images if k not in self.optional_images],
            "optional_images": list(self.optional_images),
            "image_transform": {
                "name": self.image_transform,
                "sent_images_are": IMAGE_TRANSFORMS[self.image_transform],
                "server_applies": self.image_transform,
                "applies_to": list(self.images),
            },
            "state": dict(self.state),
            "prompt": self.prompt,
            "privileged": self.privileged or None,
            "step": STEP_KEY,
            "episode_boundary": self.episodes.describe(),
        }

    def requiring(self, cameras: tuple[str, ...] | list[str]) -> ObsMapping:
        """A copy in which the images of `cameras` (those a policy needs) are not optional.

        Raises:
            ConfigError: a needed camera has no key in this mapping.
        """
        by_camera = {cam: k for k, cam in self.images.items()}
        absent = [c for c in cameras if c not in by_camera]
        if absent:
            raise ConfigError(
                f"the policy needs camera(s) {absent}, which embodiment '{self.name}' does not send "
                f"(its cameras: {list(by_camera)}); map them under `images:`"
            )
        needed = {by_camera[c] for c in cameras}
        return replace(self, optional_images=[k for k in self.optional_images if k not in needed])

    def required_keys(self) -> list[str]:
        keys = [k for k in self.images if k not in self.optional_images]
        keys += [*self.state, self.prompt]
        return keys + ([self.privileged] if self.privileged else [])


PRESETS: dict[str, ObsMapping] = {
    "libero": ObsMapping(
        name="libero",
        images={"observation/image": "agentview", "observation/wrist_image": "wrist"},
        optional_images=["observation/wrist_image"],
        state={"observation/state": 8},  # eef pos (3) + axis-angle (3) + gripper qpos (2)
        # openpi's examples/libero/main.py: img[::-1, ::-1] of LIBERO's bottom-up renders, replan_steps 5
        image_transform="hflip",
        action_chunk=5,
        # the policy's chunk head when it has one (the embedded default does), else the rollout:
        # OSC_POSE moves the end effector ~1.3 cm per unit xyz action per step, in the state's world frame
        chunk_fill="auto",
        rollout=LIBERO_ROLLOUT,
        # one reply moves the end effector a few cm; a reset puts it back at the start pose
        episodes=EpisodeBoundary(prompt=True, state_jump=0.15, state_dims=[0, 1, 2]),
    ),
    "droid": ObsMapping(
        name="droid",
        images={
            "observation/exterior_image_1_left": "exterior_image_1_left",
            "observation/wrist_image_left": "wrist_image_left",
        },
        optional_images=["observation/wrist_image_left"],
        state={"observation/joint_position": 7, "observation/gripper_position": 1},
        action_chunk=10,  # openpi's examples/droid/main.py asserts a (10, 8) chunk (executes 8 of it)
    ),
    "tabletop": ObsMapping(
        name="tabletop",
        images={"observation/image": "agentview"},
        state={"observation/state": 3},  # gripper x, y, closed (+1) / open (-1)
        privileged=PRIVILEGED_KEY,
        privileged_keys=["blocks", "bowls", "target_block", "target_bowl", "gripper", "held", "max_delta"],
    ),
}


def load_mapping(name: str | Path) -> ObsMapping:
    """A preset by name, or an `ObsMapping` from a YAML file."""
    if str(name) in PRESETS:
        return PRESETS[str(name)]
    path = Path(name)
    if not path.suffix or not path.exists():
        raise ConfigError(f"unknown embodiment {str(name)!r} (presets: {', '.join(PRESETS)}, or a YAML file)")
    raw = load_yaml(path)
    raw.setdefault("name", path.stem)
    return parse(ObsMapping, raw, "embodiment")


def _missing_message(mapping: ObsMapping, missing: list[str], frame: Mapping[str, Any]) -> str:
    hints = []
    for k in missing:
        close = difflib.get_close_matches(k, [str(f) for f in frame], n=1, cutoff=0.6)
        hints.append(f"'{k}'" + (f" (got '{close[0]}'?)" if close else ""))
    return (
        f"missing key(s) {', '.join(hints)} for embodiment '{mapping.name}'; "
        f"frame keys: {sorted(map(str, frame))}; required: {mapping.required_keys()}"
    )


def _image(key: str, value: Any) -> np.ndarray:
    if not isinstance(value, np.ndarray):
        raise ObservationError(f"'{key}' must be an image array, got {type(value).__name__}")
    img = value
    if img.ndim == 3 and img.shape[-1] != 3 and img.shape[0] == 3:
        img = img.transpose(1, 2, 0)  # CHW (openpi's ALOHA convention) -> HWC
    if img.ndim != 3 or img.shape[-1] != 3 or img.shape[0] == 0 or img.shape[1] == 0:
        raise ObservationError(f"'{key}' must be HxWx3 or 3xHxW, got shape {value.shape}")
    if img.dtype == np.uint8:
        return np.array(img, order="C")  # a writable copy: decoded frames are read-only views
    if img.dtype.kind == "f":
        if not (np.all(np.isfinite(img)) and img.min() >= 0.0 and img.max() <= 1.0):
            raise ObservationError(f"float image '{key}' must hold values in [0, 1]")
        return np.ascontiguousarray((img * 255.0).round().astype(np.uint8))
    raise ObservationError(f"'{key}' must be uint8 or float in [0, 1], got dtype {img.dtype}")


def _vector(key: str, value: Any, dim: int) -> np.ndarray:
    if isinstance(value, str | bytes | Mapping) or value is None:
        raise ObservationError(f"'{key}' must be a numeric vector, got {type(value).__name__}")
    try:
        vec = np.array(value, dtype=np.float32).reshape(-1)
    except (TypeError, ValueError) as e:
        raise ObservationError(f"'{key}' must be a numeric vector: {e}") from None
    if dim and vec.shape[0] != dim:
        raise ObservationError(f"'{key}' must have {dim} values, got shape {np.shape(value)}")
    if not np.all(np.isfinite(vec)):
        raise ObservationError(f"'{key}' holds non-finite values")
    return vec


def _privileged(mapping: ObsMapping, value: Any) -> dict[str, Any]:
    if not isinstance(value, Mapping):
        raise ObservationError(f"'{mapping.privileged}' must be a dict, got {type(value).__name__}")
    missing = [k for k in mapping.privileged_keys if k not in value]
    if missing:
        raise ObservationError(f"'{mapping.privileged}' lacks {missing} (required: {mapping.privileged_keys})")
    return dict(value)


def to_observation(frame: Any, mapping: ObsMapping, step: int) -> Observation:
    """Validates a frame against `mapping` and builds the `Observation`.

    Args:
        frame: the decoded request dict.
        mapping: the embodiment's key mapping.
        step: the step index to use when the frame carries no `etts/step`.

    Raises:
        ObservationError: naming every missing key, or the first mis-shaped one.
    """
    if not isinstance(frame, Mapping):
        raise ObservationError(f"an observation must be a dict, got {type(frame).__name__}")
    missing = [k for k in mapping.required_keys() if k not in frame]
    if missing:
        raise ObservationError(_missing_message(mapping, missing, frame))
    prompt = frame[mapping.prompt]
    if isinstance(prompt, np.ndarray) and prompt.dtype.kind in "SU":
        prompt = str(prompt)
    if not isinstance(prompt, str):
        raise ObservationError(f"'{mapping.prompt}' must be a string, got {type(prompt).__name__}")
    images = {
        cam: transform_image(_image(k, frame[k]), mapping.image_transform)
        for k, cam in mapping.images.items() if k in frame
    }
    parts = [_vector(k, frame[k], dim) for k, dim in mapping.state.items()]
    state = np.concatenate(parts) if parts else np.zeros(0, dtype=np.float32)
    raw_step = frame.get(STEP_KEY, step)
    if isinstance(raw_step, bool) or not isinstance(raw_step, int | np.integer) or raw_step < 0:
        raise ObservationError(f"'{STEP_KEY}' must be a non-negative int, got {raw_step!r}")
    privileged = _privileged(mapping, frame[mapping.privileged]) if mapping.privileged else {}
    return Observation(
        images=images, state=state, instruction=prompt, step=int(raw_step), privileged=privileged
    )


def to_frame(obs: Observation, mapping: ObsMapping, with_step: bool = False) -> dict[str, Any]:
    """The inverse of `to_observation`: what a client of this embodiment sends for `obs`.

    Used by the tabletop test harness and `etts bench serve`; a reference for client authors.
    Images get the mapping's `image_transform`.
    """
    by_camera = {cam: k for k, cam in mapping.images.items()}
    frame: dict[str, Any] = {
        by_camera[c]: transform_image(np.asarray(img), mapping.image_transform)
        for c, img in obs.images.items() if c in by_camera
    }
    state = np.asarray(obs.state)
    offset = 0
    for k, dim in mapping.state.items():
        n = dim or state.shape[0] - offset
        frame[k] = state[offset : offset + n]
        offset += n
    frame[mapping.prompt] = obs.instruction
    if mapping.privileged:
        frame[mapping.privileged] = dict(obs.privileged)
    if with_step:
        frame[STEP_KEY] = obs.step
    return frame
