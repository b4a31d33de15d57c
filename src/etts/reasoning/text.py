"""Plain-text subtask reasoning (π0.5-style: the model first infers a subtask, e.g. "Pick up the pillow.").

Used by the `composed` and `openpi` adapters, where a planner writes the subtask that a
language-conditioned actor executes. The paper gives no feedback template for this family, so
`feedback_prompt` appends the previous subtask and the feedback in the wording of the generic
`etts.types.Prompt.text` rendering.

Fields: `subtask` (the text, whitespace-normalised).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from etts.reasoning.base import FORMATS, ReasoningFormat


class TextFormat(ReasoningFormat):
    """One subtask sentence."""

    name = "text"
    expected = ("subtask",)

    def _parse(self, text: str) -> tuple[dict[str, Any], list[str]]:
        subtask = " ".join(text.split())
        return ({"subtask": subtask}, []) if subtask else ({}, ["subtask"])

    def format(self, fields: Mapping[str, Any]) -> str:
        return str(fields.get("subtask", ""))

    def prompt(self, instruction: str) -> str:
        """A planner prompt asking for the next subtask."""
        return (
            f"The robot's task is: {instruction}. "
            "Look at the image and answer with the single next subtask the robot should do, as a short "
            "imperative sentence (for example: Pick up the pillow.)."
        )

    def feedback_prompt(self, instruction: str, previous_reasoning: str, feedback: str) -> str:
        lines = [self.prompt(instruction)]
        if previous_reasoning:  # same wording as the generic `Prompt.text`
            lines.append(f"Previous reasoning: {previous_reasoning}")
        lines.append(f"Supervisor feedback: {feedback}")
        return "\n".join(lines)


TEXT = FORMATS.register("text")(TextFormat())
