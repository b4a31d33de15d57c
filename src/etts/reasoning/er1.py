"""Embodied-R1 (Yuan et al. 2025) reasoning: a textual ``<think>`` monologue, then points.

The model (Qwen2.5-VL-3B, RL-fine-tuned for pointing) answers::

    <think> I should first grasp the handle ... </think><answer><point>[[x1, y1], [x2, y2]]</point></answer>

Embodied-R1 writes points in pixels of the image it was given. `ER1Format(image_size=(W, H))`
converts them to the 256-px coordinates shared by all formats (and back in `format`); the
registered instance assumes the model saw a 256x256 image (identity).

Fields: `think` (the monologue), `points` ([[x, y], ...], 256-px), `points_px` (as written).
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from typing import Any

from etts.reasoning.base import (
    COORD_SCALE,
    FORMATS,
    ReasoningFormat,
    format_points,
    point_list,
    rescale_points,
)

_THINK = re.compile(r"<think>(.*?)(?:</think>|$)", re.DOTALL)
_POINT = re.compile(r"<point>(.*?)(?:</point>|$)", re.DOTALL)


def _tidy(points: list[list[float]]) -> list[list[int | float]]:
    return [[round(v) if abs(v - round(v)) < 1e-6 else round(v, 2) for v in p] for p in points]


class ER1Format(ReasoningFormat):
    """The Embodied-R1 reasoning format and prompts (REG, "select grasp point", by default).

    Args:
        image_size: (W, H) of the image the model saw, for converting its pixel points.
    """

    name = "er1"
    expected = ("think", "points")

    def __init__(self, image_size: tuple[int, int] = (COORD_SCALE, COORD_SCALE)) -> None:
        self.image_size = (int(image_size[0]), int(image_size[1]))

    def _parse(self, text: str) -> tuple[dict[str, Any], list[str]]:
        fields: dict[str, Any] = {}
        missing: list[str] = []
        think = _THINK.search(text)
        if think is None or "</think>" not in text or not think.group(1).strip():
            missing.append("think")
        if think is not None:
            fields["think"] = think.group(1).strip()
        answer = text.split("<answer>", 1)[1] if "<answer>" in text else ""
        point = _POINT.search(answer)
        if point is None:
            missing.append("points")
            return fields, missing
        pts, ok = point_list(point.group(1))
        closed = "</point>" in answer and "</answer>" in answer
        fields["points_px"] = _tidy([[float(v) for v in p] for p in pts])
        fields["points"] = _tidy(rescale_points(pts, self.image_size, (COORD_SCALE, COORD_SCALE)))
        if not (ok and closed):
            missing.append("points")
        return fields, missing

    def format(self, fields: Mapping[str, Any]) -> str:
        think = fields.get("think", "")
        if "points_px" in fields:
            px = fields["points_px"]
        else:
            px = _tidy(rescale_points(fields.get("points", []), (COORD_SCALE, COORD_SCALE), self.image_size))
        return f"<think>{think}</think><answer><point>{format_points(px)}</point></answer>"

    def _task_line(self, instruction: str) -> str:
        return f"Provide one or more points coordinate of objects region this sentence describes: {instruction}."

    _FORMAT_LINES = (
        "You FIRST think about the reasoning process as an internal monologue and then provide the final answer.",
        "The reasoning process and answer are enclosed within <think> </think> and <answer> </answer> tags.",
        "The answer consists only of several coordinate points, with the overall format being:",
        "<think> reasoning process here </think><answer><point>[[x1, y1], [x2, y2], ...]</point></answer>",
    )

    def prompt(self, instruction: str) -> str:
        """The Embodied-R1 REG prompt, worded as in the paper's template (no previous attempt)."""
        return "\n".join(
            [
                self._task_line(instruction),
                "The results are presented in a format <point>[[x1,y1], [x2,y2], ...]</point>.",
                *self._FORMAT_LINES,
            ]
        )

    def feedback_prompt(self, instruction: str, previous_reasoning: str, feedback: str) -> str:
        """The paper's ER-1 feedback template ("Select grasp point"), verbatim."""
        return "\n".join(
            [
                self._task_line(instruction),
                "The results are presented in a format <point>[[x1,y1], [x2,y2], ...]</point>.",
                "Previous Attempt:",
                f"Robot's Reasoning: {previous_reasoning}",
                f"Supervisor Feedback: {feedback}",
                *self._FORMAT_LINES,
            ]
        )


ER1 = FORMATS.register("er1")(ER1Format())
