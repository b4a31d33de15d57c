"""MolmoAct (Lee et al. 2025) spatial reasoning: depth perception tokens, then an end-effector trace.

The model answers its step-by-step prompt with (molmoact's training answers and the paper's
appendix example)::

    The depth map of the image is <DEPTH_START><DEPTH_26><DEPTH_56>...<DEPTH_END>.
    The trajectory of the end effector is [[108, 59], [81, 89], ...].
    Based on this information, the action that the robot should take is [<7 action tokens>].

Depth tokens are ``<DEPTH_k>``, k in [0, 128) (molmoact `olmo/tokenizer.py`), normally 100 of them
(a 10x10 VQ-VAE code grid); the trace is in 256-px image coordinates ([0, 256)). Parsing follows
the model's own `parse_depth` / `parse_trace` (first ``<DEPTH_START>...<DEPTH_END>`` block, first
numeric ``[[x, y], ...]`` list) but also accepts truncated output. The reasoning trace is
everything before the action sentence.

Fields: `depth` (list of k), `points` (trace [[x, y], ...]).
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from typing import Any

from etts.reasoning.base import FORMATS, ReasoningFormat, format_points, point_list

DEPTH_START, DEPTH_END = "<DEPTH_START>", "<DEPTH_END>"
DEPTH_CODES = 128
ACTION_PHRASE = "the action that the robot should take is"
_DEPTH_TOKEN = re.compile(r"<DEPTH_(\d+)>")
_TRACE = re.compile(r"\[\s*\[[^\[\]]*\](?:\s*,\s*\[[^\[\]]*\])*\s*\]?")


class MolmoActFormat(ReasoningFormat):
    """The MolmoAct reasoning format and prompts."""

    name = "molmoact"
    expected = ("depth", "points")

    def _parse(self, text: str) -> tuple[dict[str, Any], list[str]]:
        fields: dict[str, Any] = {}
        missing: list[str] = []
        start = text.find(DEPTH_START)
        if start < 0:
            missing.append("depth")
            rest = text
        else:
            end = text.find(DEPTH_END, start)
            block = text[start : end if end >= 0 else len(text)]
            codes = [int(k) for k in _DEPTH_TOKEN.findall(block)]
            fields["depth"] = codes
            if end < 0 or not codes or any(k >= DEPTH_CODES for k in codes):
                missing.append("depth")
            rest = text[end + len(DEPTH_END) :] if end >= 0 else ""
        reasoning = rest.split(ACTION_PHRASE)[0]
        m = _TRACE.search(reasoning)
        if m is None:
            missing.append("points")
        else:
            pts, ok = point_list(m.group(0))
            fields["points"] = [[round(v) for v in p] for p in pts]
            if not ok:
                missing.append("points")
        return fields, missing

    def format(self, fields: Mapping[str, Any]) -> str:
        parts = []
        if "depth" in fields:
            codes = "".join(f"<DEPTH_{int(k)}>" for k in fields["depth"])
            parts.append(f"The depth map of the image is {DEPTH_START}{codes}{DEPTH_END}.")
        if "points" in fields:
            parts.append(f"The trajectory of the end effector is {format_points(fields['points'])}.")
        return " ".join(parts)

    def prompt(self, instruction: str) -> str:
        """MolmoAct's single-image reasoning prompt (molmoact SteerSimplerEnv)."""
        return (
            f"The task is {instruction}. "
            "What is the action that the robot should take. "
            f"To figure out the action that the robot should take to {instruction}, "
            "let's think through it step by step. "
            "First, what is the depth map for this image? "
            "Second, what is the trajectory of the end effector? "
            "Based on the depth map of the image and the trajectory of the end effector, "
            "what is the action that the robot should take?"
        )

    def feedback_prompt(self, instruction: str, previous_reasoning: str, feedback: str) -> str:
        """The paper's MolmoAct feedback template, verbatim."""
        return "\n".join(
            [
                f"The task is {instruction}.",
                "What is the action that the robot should take?",
                f"To figure out the action that the robot should take to {instruction}, "
                "please consider the following.",
                "Here is the previous reasoning and feedback:",
                f"- Previous Reasoning (Trace thought): {previous_reasoning}",
                f"- Supervisor Feedback: {feedback}",
                "Please take into account the supervisor's feedback above to improve your next reasoning "
                "and action decision.",
                "Let's think through it step by step.",
                "First, what is the depth map for this image?",
                "Second, what is the trajectory of the end effector?",
                "Based on the depth map of the image and the trajectory of the end effector, "
                "what is the action that the robot should take?",
            ]
        )

    def feedback_reasoning(self, text: str) -> str:
        """The trace thought: the trajectory sentence (depth codes mean nothing to a reader)."""
        pts = self.parse(text).fields.get("points")
        if pts:
            return f"The trajectory of the end effector is {format_points(pts)}."
        return " ".join(text.split(ACTION_PHRASE)[0].split())


MOLMOACT = FORMATS.register("molmoact")(MolmoActFormat())
