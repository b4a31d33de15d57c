"""Rollout videos: raw agentview frames recorded by the runner, annotated copies made by the report.

The runner keeps the frames of the first `videos` episodes per arm and task and encodes them to
MP4 (`DIR/videos/raw/...`, never in SQLite). The report draws, under each frame, the executed
reasoning of that step and a strip of the latest verified decision's candidate scores (the
executed one green, the threshold η dashed), reading the decisions from the store.
"""

from __future__ import annotations

import re
import tempfile
import textwrap
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from etts.eval.store.results import EpisodeKey
from etts.eval.store.rows import StepRow


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._=,-]+", "_", text).strip("_") or "_"


def video_relpath(key: EpisodeKey, kind: str = "raw") -> str:
    """`videos/<kind>/<arm>/<task>_ep<k>.mp4` with file-system-safe names."""
    return f"videos/{kind}/{_slug(key.arm)}/{_slug(key.task)}_ep{key.episode}.mp4"


def _even(frame: np.ndarray) -> np.ndarray:
    """Pads to even height and width (H.264 with yuv420p needs them)."""
    h, w = frame.shape[:2]
    if h % 2 == 0 and w % 2 == 0:
        return frame
    return np.pad(frame, ((0, h % 2), (0, w % 2), (0, 0)), mode="edge")


def write_mp4(frames: Sequence[np.ndarray], path: str | Path, fps: int = 10) -> Path:
    """Encodes RGB uint8 frames (H, W, 3) to an H.264 MP4 file."""
    import imageio.v2 as imageio

    if not frames:
        raise ValueError("no frames to encode")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    writer = imageio.get_writer(
        path, format="FFMPEG", fps=fps, codec="libx264", quality=8, macro_block_size=1,
        pixelformat="yuv420p", ffmpeg_log_level="error",
    )
    try:
        for f in frames:
            writer.append_data(_even(np.ascontiguousarray(f, dtype=np.uint8)))
    finally:
        writer.close()
    return path


def encode_mp4(frames: Sequence[np.ndarray], fps: int = 10) -> bytes:
    """The MP4 bytes of `frames` (workers return bytes so that only the driver writes files)."""
    with tempfile.TemporaryDirectory() as tmp:
        return write_mp4(frames, Path(tmp) / "v.mp4", fps).read_bytes()


def read_mp4(path: str | Path) -> list[np.ndarray]:
    """Decodes every frame of an MP4 file."""
    import imageio.v2 as imageio

    reader: Any = imageio.get_reader(path, format="FFMPEG")
    try:
        return [np.asarray(f) for f in reader]
    finally:
        reader.close()


# ------------------------------------------------------------------------------ annotation

PANEL_LINES = 5
STRIP_H = 36
BG, FG, DIM = (24, 24, 28), (235, 235, 235), (150, 150, 150)
GOOD, OTHER, LINE = (60, 200, 90), (110, 120, 140), (230, 170, 40)


def _font(size: int) -> Any:
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size)
    except (TypeError, OSError):  # Pillow without FreeType: the fixed bitmap font
        return ImageFont.load_default()


def _scores(rec: StepRow) -> np.ndarray:
    s = np.array([np.nan if c.score is None else c.score for c in rec.candidates], dtype=float)
    return np.nan_to_num(s, nan=0.0)


def _strip(draw: Any, rec: StepRow | None, box: tuple[int, int, int, int], threshold: float | None) -> None:
    """Bars of the candidate scores of one decision in `box` (x0, y0, x1, y1)."""
    x0, y0, x1, y1 = box
    if rec is None or not rec.candidates:
        return
    s = _scores(rec)
    bounded = bool(np.all((s >= 0) & (s <= 1)))
    lo, hi = (0.0, 1.0) if bounded else (float(s.min()), float(s.max()) if s.max() > s.min() else float(s.min()) + 1)
    n = len(s)
    width = (x1 - x0) / n
    for k, v in enumerate(s):
        h = (v - lo) / (hi - lo) * (y1 - y0)
        xa = x0 + k * width
        colour = GOOD if k == rec.executed else OTHER
        draw.rectangle([xa, y1 - max(h, 1), xa + max(width - 1, 1), y1], fill=colour)
    if threshold is not None and bounded:
        y = y1 - threshold * (y1 - y0)
        draw.line([x0, y, x1, y], fill=LINE, width=1)


def annotate_frames(
    frames: Sequence[np.ndarray], records: Sequence[StepRow], threshold: float | None = None,
    width: int = 320,
) -> list[np.ndarray]:
    """Frames with the step's executed reasoning and the latest decision's score strip drawn below.

    Frame i is the observation at control step i; the record of step i was decided on it.
    """
    from PIL import Image, ImageDraw

    by_step = {r.step: r for r in records}
    font = _font(11)
    line_h = 13
    out: list[np.ndarray] = []
    last_rec: StepRow | None = None
    last_decision: StepRow | None = None
    for i, frame in enumerate(frames):
        rec = by_step.get(i, last_rec)
        last_rec = rec
        if rec is not None and rec.is_decision:
            last_decision = rec
        h, w = frame.shape[:2]
        scale = max(1, width // w)
        scene = Image.fromarray(np.asarray(frame, dtype=np.uint8)).resize((w * scale, h * scale), Image.Resampling.NEAREST)
        panel_h = line_h * PANEL_LINES + STRIP_H + 12
        canvas = Image.new("RGB", (max(scene.width, width), scene.height + panel_h), BG)
        canvas.paste(scene, ((canvas.width - scene.width) // 2, 0))
        draw = ImageDraw.Draw(canvas)
        y = scene.height + 3
        draw.text((4, y), _header(i, rec), fill=FG, font=font)
        chars = max(20, canvas.width // 6)
        for line in textwrap.wrap(_reasoning(rec), chars)[: PANEL_LINES - 1]:
            y += line_h
            draw.text((4, y), line, fill=DIM, font=font)
        top = scene.height + line_h * PANEL_LINES + 6
        if last_decision is not None:
            draw.text((4, top), f"t={last_decision.step}", fill=DIM, font=font)
        _strip(draw, last_decision, (44, top, canvas.width - 4, top + STRIP_H), threshold)
        out.append(np.asarray(canvas))
    return out


def _header(i: int, rec: StepRow | None) -> str:
    if rec is None:
        return f"t={i}"
    ex = rec.executed_candidate
    score = ex.score if ex is not None else None
    s = f"  S={score:.2f}" if isinstance(score, int | float) else ""
    verified = f"  batch {rec.batches}  {len(rec.candidates)} cand" if rec.is_decision else ""
    return f"t={i}  {rec.mode}{verified}{s}"


def _reasoning(rec: StepRow | None) -> str:
    if rec is None or not rec.candidates:
        return ""
    return rec.reasoning_text(rec.executed)


def annotate_video(
    raw_path: str | Path, records: Sequence[StepRow], out_path: str | Path, fps: int = 10,
    threshold: float | None = None,
) -> Path:
    """Reads a raw rollout, draws reasoning and score strips, writes the annotated MP4."""
    frames = read_mp4(raw_path)
    return write_mp4(annotate_frames(frames, records, threshold), out_path, fps)
