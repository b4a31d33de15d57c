"""Robot observation dicts (openpi key conventions) -> `etts.types.Observation`, per embodiment.

A robot client sends a flat dict such as openpi's LIBERO example::

    {"observation/image": HxWx3 uint8, "observation/wrist_image": HxWx3 uint8,
     "observation/state": (8,) float, "prompt": "put the bowl on the plate"}

An `ObsMapping` says which keys are camera images (and under which camera name the policy sees
them), which vectors are concatenated into the proprioceptive state, and where the instruction is.
Presets: `libero`, `droid` (openpi's DROID example keys) and `tabletop` (the etts test env, whose
scripted components also need the simulator's ground truth under `etts/privileged`). Any other
embodiment is a YAML file with the same fields.
"""

from __future__ import annotations

import difflib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from etts.config import ConfigError, load_yaml, parse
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
            3xHxW, uint8 or float in [0, 1], upright.
        optional_images: image keys that may be missing.
        state: frame key -> expected length (0: any); the vectors are concatenated in this order.
        prompt: key of the instruction string.
        privileged: key of a simulator ground-truth dict, or "" to ignore any sent.
        privileged_keys: keys the privileged dict must hold (when `privileged` is set, it is required).
    """

    name: str
    images: dict[str, str]
    state: dict[str, int]
    optional_images: list[str] = field(default_factory=list)
    prompt: str = "prompt"
    privileged: str = ""
    privileged_keys: list[str] = field(default_factory=list)

    def describe(self) -> dict[str, Any]:
        """Plain-data description for the server metadata."""
        return {
            "embodiment": self.name,
            "images": dict(self.images),
            "optional_images": list(self.optional_images),
            "state": dict(self.state),
            "prompt": self.prompt,
            "privileged": self.privileged or None,
            "step": STEP_KEY,
        }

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
    ),
    "droid": ObsMapping(
        name="droid",
        images={
            "observation/exterior_image_1_left": "exterior_image_1_left",
            "observation/wrist_image_left": "wrist_image_left",
        },
        optional_images=["observation/wrist_image_left"],
        state={"observation/joint_position": 7, "observation/gripper_position": 1},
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
    images = {cam: _image(k, frame[k]) for k, cam in mapping.images.items() if k in frame}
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
    """
    by_camera = {cam: k for k, cam in mapping.images.items()}
    frame: dict[str, Any] = {by_camera[c]: img for c, img in obs.images.items() if c in by_camera}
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
