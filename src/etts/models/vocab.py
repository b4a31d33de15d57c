"""Label sets of the reasoning VLA's heads, and E-CoT fields <-> head indices.

The categorical fields (plan, subtask, subtask reasoning, move) take the strings seen in the
training labels (index 0 = unknown); boxes are one slot per object name; gripper points and box
corners are binned pixel coordinates (E-CoT's 256-px frame). `move_reasoning` is composed from the
sampled subtask and move, as the labels compose it, so a trace is always self-consistent.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

REASONING_FIELDS = ("plan", "subtask", "subtask_reasoning", "move")
UNK = "<unk>"


@dataclass
class Vocab:
    """Per-field label strings (index 0 = `<unk>`) and the object names that get box slots."""

    fields: dict[str, list[str]]
    objects: list[str]

    @classmethod
    def from_labels(cls, labels: Sequence[Mapping[str, Any]]) -> Vocab:
        """Collects every distinct value (sorted, deterministic) from E-CoT label dicts."""
        fields = {f: [UNK, *sorted({str(lab[f]) for lab in labels})] for f in REASONING_FIELDS}
        objects = sorted({name for lab in labels for name in lab.get("boxes", {})})
        return cls(fields=fields, objects=objects)

    def to_dict(self) -> dict[str, Any]:
        return {"fields": self.fields, "objects": self.objects}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Vocab:
        return cls(fields={k: list(v) for k, v in d["fields"].items()}, objects=list(d["objects"]))

    def index(self, f: str, value: Any) -> int:
        """Index of `value` in field `f` (0 when unseen)."""
        try:
            return self.fields[f].index(str(value))
        except ValueError:
            return 0


def coord_bin(v: float, coord_size: int, bins: int) -> int:
    """A pixel coordinate (0..coord_size) -> its bin."""
    return int(np.clip(int(v * bins / coord_size), 0, bins - 1))


def bin_coord(b: int, coord_size: int, bins: int) -> int:
    """A bin -> its centre pixel coordinate."""
    return round((b + 0.5) * coord_size / bins)


def encode_labels(
    labels: Sequence[Mapping[str, Any]], vocab: Vocab, n_points: int, coord_size: int, bins: int
) -> dict[str, np.ndarray]:
    """E-CoT label dicts -> index arrays: fields (T,), points (T, 2P), boxes (T, O, 4), present (T, O)."""
    out: dict[str, np.ndarray] = {f: np.array([vocab.index(f, lab.get(f)) for lab in labels]) for f in REASONING_FIELDS}
    pts = np.zeros((len(labels), 2 * n_points), dtype=np.int64)
    boxes = np.zeros((len(labels), len(vocab.objects), 4), dtype=np.int64)
    present = np.zeros((len(labels), len(vocab.objects)), dtype=np.float32)
    for t, lab in enumerate(labels):
        p = [c for xy in list(lab.get("points") or [])[:n_points] for c in xy]
        p += p[-2:] * ((2 * n_points - len(p)) // 2) if p else [coord_size // 2] * (2 * n_points)
        pts[t] = [coord_bin(v, coord_size, bins) for v in p[: 2 * n_points]]
        for name, box in (lab.get("boxes") or {}).items():
            if name in vocab.objects:
                k = vocab.objects.index(name)
                boxes[t, k] = [coord_bin(v, coord_size, bins) for v in box]
                present[t, k] = 1.0
    out.update(points=pts, boxes=boxes, box_present=present)
    return out


def render_fields(
    sampled: Mapping[str, Any], instruction: str, vocab: Vocab, coord_size: int, bins: int
) -> dict[str, Any]:
    """One sampled trace (per-field indices / bins as ints or lists) -> E-CoT fields."""
    words = {f: vocab.fields[f][int(sampled[f])] for f in REASONING_FIELDS}
    pts = [bin_coord(int(b), coord_size, bins) for b in sampled["points"]]
    boxes = {
        name: [bin_coord(int(b), coord_size, bins) for b in sampled["boxes"][k]]
        for k, name in enumerate(vocab.objects)
        if int(sampled["box_present"][k])
    }
    move, subtask = words["move"], words["subtask"]
    move_reasoning = f"To {subtask}, the gripper should {move}." if move != "stop" else words["subtask_reasoning"]
    return {
        "task": instruction,
        "plan": words["plan"],
        "boxes": boxes,
        "subtask_reasoning": words["subtask_reasoning"],
        "subtask": subtask,
        "move_reasoning": move_reasoning,
        "move": move,
        "points": [pts[i : i + 2] for i in range(0, len(pts), 2)],
    }
