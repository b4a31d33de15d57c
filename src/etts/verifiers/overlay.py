"""Visual prompts: a reasoning trace's boxes, points and trajectories drawn on the observation.

Inputs come from `Reasoning.fields` (filled by the parsers in `etts.reasoning`):

* `boxes`: `{name: [x1, y1, x2, y2]}` — E-CoT's visible objects, drawn as labelled rectangles;
* `points`: `[[x, y], ...]` — E-CoT gripper positions, MolmoAct traces, ER-1 points — drawn as
  dots joined by lines with the paper's blue→red temporal gradient (blue = first, red = last).

Coordinates are in a `coord_size` x `coord_size` frame (256 by default, the formats' native
frame) and scaled to the image. Malformed entries are skipped, never raised on.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

_BOX_COLORS = ((0, 200, 0), (255, 200, 0), (0, 200, 255), (255, 0, 255), (255, 128, 0), (128, 255, 128))


def gradient_color(t: float) -> tuple[int, int, int]:
    """Blue (t=0) to red (t=1)."""
    t = float(min(max(t, 0.0), 1.0))
    return (round(255 * t), 0, round(255 * (1 - t)))


def _numbers(value: Any, n: int) -> list[float] | None:
    try:
        out = [float(v) for v in value]
    except (TypeError, ValueError):
        return None
    return out if len(out) == n and all(np.isfinite(out)) else None


def parse_boxes(fields: Mapping[str, Any]) -> list[tuple[str, list[float]]]:
    """Valid `(name, [x1, y1, x2, y2])` entries of `fields["boxes"]`."""
    boxes = fields.get("boxes")
    if not isinstance(boxes, Mapping):
        return []
    out = []
    for name, box in boxes.items():
        nums = _numbers(box, 4)
        if nums is not None:
            x1, y1, x2, y2 = nums
            out.append((str(name), [min(x1, x2), min(y1, y2), max(x1, x2), max(y1, y2)]))
    return out


def parse_points(fields: Mapping[str, Any]) -> list[list[float]]:
    """Valid `[x, y]` entries of `fields["points"]`, in order."""
    points: Any = fields.get("points")
    if isinstance(points, str | bytes) or not hasattr(points, "__iter__"):
        return []
    return [p for p in (_numbers(q, 2) for q in points) if p is not None]


def has_visual_prompt(fields: Mapping[str, Any]) -> bool:
    """True when the fields hold at least one drawable box or point."""
    return bool(parse_boxes(fields) or parse_points(fields))


def draw_visual_prompt(image: np.ndarray, fields: Mapping[str, Any], coord_size: float = 256.0) -> np.ndarray:
    """Returns a copy of `image` (HxWx3 uint8) with the boxes and points of `fields` drawn on it."""
    from PIL import Image, ImageDraw

    canvas = Image.fromarray(np.ascontiguousarray(image, dtype=np.uint8)).convert("RGB")
    draw = ImageDraw.Draw(canvas)
    w, h = canvas.size
    sx, sy = w / coord_size, h / coord_size
    width = max(1, round(min(w, h) / 128))
    for k, (name, (x1, y1, x2, y2)) in enumerate(parse_boxes(fields)):
        color = _BOX_COLORS[k % len(_BOX_COLORS)]
        draw.rectangle([x1 * sx, y1 * sy, x2 * sx, y2 * sy], outline=color, width=width)
        draw.text((x1 * sx + 2, max(0.0, y1 * sy - 11)), name[:24], fill=color)
    pts = [(x * sx, y * sy) for x, y in parse_points(fields)]
    n = len(pts)
    for i in range(n - 1):
        draw.line([pts[i], pts[i + 1]], fill=gradient_color((i + 0.5) / max(n - 1, 1)), width=width + 1)
    radius = max(2, round(min(w, h) / 64))
    for i, (x, y) in enumerate(pts):
        color = gradient_color(i / (n - 1) if n > 1 else 1.0)
        draw.ellipse([x - radius, y - radius, x + radius, y + radius], fill=color, outline=(255, 255, 255))
    return np.asarray(canvas, dtype=np.uint8).copy()
