"""Reasoning formats: parse a model's raw output, format fields back to text, and render prompts.

A `ReasoningFormat` knows one VLA family's reasoning: how to read it (`parse`, which never raises
on truncated or malformed text: it returns what it found, `complete=False` and the `missing`
field names), how to write it (`format`), and how that family is prompted — plainly (`prompt`) or
with a rejected trace and supervisor feedback (`feedback_prompt`, the paper's template for the
family, appendix "Prompts for Sampling with Feedback").

`Reasoning.fields` keys shared by every format (so visual prompts can be drawn from any of them):

- `boxes`: ``{name: [x1, y1, x2, y2]}`` — object boxes, ints, 256-px image coordinates
  (x right, y down, on a 256x256 rescaling of the upright image).
- `points`: ``[[x, y], ...]`` — image points in the same 256-px coordinates, in temporal order
  (E-CoT future gripper positions, MolmoAct end-effector trace, Embodied-R1 points).
- `subtask`, `move`, `plan`, `task`: text, where the format has them.

Format-specific keys are documented in each module. Formats register by name in `FORMATS`.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from typing import Any, ClassVar

from etts.registry import Registry
from etts.types import Prompt, Reasoning

FORMATS: Registry = Registry("reasoning format")
"""Name -> `ReasoningFormat` instance (`ecot`, `molmoact`, `er1`, `text`)."""

COORD_SCALE = 256
"""Reasoning coordinates are on a COORD_SCALE x COORD_SCALE grid over the image."""

_NUM = r"-?\d+(?:\.\d+)?"


class ReasoningFormat:
    """Base of reasoning formats; subclasses set `name`, `expected` and implement the hooks.

    Attributes:
        name: registry name, also `Reasoning.format`.
        expected: field names a complete trace has, in generation order.
    """

    name: ClassVar[str] = ""
    expected: ClassVar[tuple[str, ...]] = ()

    def parse(self, text: str) -> Reasoning:
        """Parses raw model text into a `Reasoning`; never raises, flags what is missing."""
        try:
            fields, missing = self._parse(text if isinstance(text, str) else str(text))
        except Exception as e:  # a parser bug must not crash an episode; record it instead
            fields, missing = {"parse_error": f"{type(e).__name__}: {e}"}, list(self.expected)
        return Reasoning(
            text=text, format=self.name, fields=fields, complete=not missing, missing=tuple(missing)
        )

    def _parse(self, text: str) -> tuple[dict[str, Any], list[str]]:  # pragma: no cover - abstract
        raise NotImplementedError

    def format(self, fields: Mapping[str, Any]) -> str:  # pragma: no cover - abstract
        """Writes fields as the model would generate them (inverse of `parse` on its output)."""
        raise NotImplementedError

    def prompt(self, instruction: str) -> str:
        """The family's plain prompt for an instruction (no feedback)."""
        return instruction

    def feedback_prompt(self, instruction: str, previous_reasoning: str, feedback: str) -> str:
        """The family's prompt with a previous attempt and supervisor feedback inserted."""
        return Prompt(instruction, feedback, previous_reasoning).text()

    def feedback_reasoning(self, text: str) -> str:
        """The part of a previous trace that goes into the feedback prompt (default: all of it)."""
        return " ".join(text.split())

    def render(self, prompt: Prompt) -> str:
        """`prompt(I)` without feedback, else `feedback_prompt(I, previous reasoning, F)`."""
        if not prompt.feedback:
            return self.prompt(prompt.instruction)
        prev = self.feedback_reasoning(prompt.previous_reasoning or "")
        return self.feedback_prompt(prompt.instruction, prev, prompt.feedback)


def get_format(name: str) -> ReasoningFormat:
    """The registered format `name` (imports the built-in formats first)."""
    _load_formats()
    return FORMATS.get(name)


def format_names() -> list[str]:
    """Names of the registered formats."""
    _load_formats()
    return FORMATS.names()


def _load_formats() -> None:
    import importlib

    for mod in ("ecot", "molmoact", "er1", "text"):
        importlib.import_module(f"etts.reasoning.{mod}")


# ----------------------------------------------------------------------------- number helpers


def numbers(text: str) -> list[int | float]:
    """All numbers in `text`, as ints where integral (``"[12, 3.5"`` -> ``[12, 3.5]``)."""
    out: list[int | float] = []
    for s in re.findall(_NUM, text):
        v = float(s)
        out.append(int(v) if v.is_integer() else v)
    return out


def pairs(values: list[int | float]) -> list[list[int | float]]:
    """Groups a flat list into [x, y] pairs, dropping a trailing odd value."""
    return [[values[i], values[i + 1]] for i in range(0, len(values) - 1, 2)]


def point_list(text: str) -> tuple[list[list[int | float]], bool]:
    """Parses ``[[x, y], [x, y], ...]``; returns (points, well_formed).

    Truncated input (``"[[1, 2], [3,"``) yields the complete points and `well_formed=False`.
    """
    rows = []
    well = bool(re.fullmatch(r"\s*\[\s*(\[[^\[\]]*\]\s*,?\s*)*\]\s*\.?\s*", text))
    for m in re.findall(r"\[([^\[\]]*)\]", text):
        nums = numbers(m)
        if len(nums) == 2:
            rows.append(nums)
        else:
            well = False
    return rows, well and bool(rows)


def format_points(points: Any) -> str:
    """``[[x, y], ...]`` as models write it: ``[[108, 59], [81, 89]]``."""
    return "[" + ", ".join(f"[{_num(p[0])}, {_num(p[1])}]" for p in points) + "]"


def _num(v: Any) -> str:
    f = float(v)
    return str(int(f)) if f.is_integer() else f"{f:g}"


def rescale_points(points: Any, src: tuple[float, float], dst: tuple[float, float]) -> list[list[float]]:
    """Maps [x, y] points from an image of size `src` (W, H) to one of size `dst` (W, H)."""
    sx, sy = dst[0] / src[0], dst[1] / src[1]
    return [[float(p[0]) * sx, float(p[1]) * sy] for p in points]
