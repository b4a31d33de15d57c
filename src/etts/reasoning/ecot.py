"""E-CoT (Embodied Chain-of-Thought, Zawalski et al. 2024) reasoning, in its real generation order.

The model (an OpenVLA checkpoint fine-tuned on Bridge with reasonings) continues the prompt
``... USER: What action should the robot take to {instruction}? ASSISTANT: TASK:`` with::

    TASK: <task> PLAN: <plan> VISIBLE OBJECTS: <name> [x1, y1, x2, y2], <name> [...]
    SUBTASK REASONING: <why> SUBTASK: <subtask> MOVE REASONING: <why> MOVE: <primitive move>
    GRIPPER POSITION: [x, y, x, y, ...] ACTION: <7 action tokens>

(one line, tags as in embodied-CoT's `prismatic/util/cot_utils.py`; boxes and gripper positions in
256-px coordinates of the image; GRIPPER POSITION lists the current and 4 future gripper positions,
flattened). The reasoning trace is everything before ``ACTION:``.

Fields: `task`, `plan`, `boxes` ({name: [x1, y1, x2, y2]}), `subtask_reasoning`, `subtask`,
`move_reasoning`, `move`, `points` (gripper positions as [[x, y], ...]).
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from typing import Any

from etts.reasoning.base import FORMATS, ReasoningFormat, numbers, pairs

SYSTEM_PROMPT = (
    "A chat between a curious user and an artificial intelligence assistant. "
    "The assistant gives helpful, detailed, and polite answers to the user's questions."
)

# (tag, field) in generation order; ACTION ends the reasoning.
TAGS: tuple[tuple[str, str], ...] = (
    ("TASK:", "task"),
    ("PLAN:", "plan"),
    ("VISIBLE OBJECTS:", "boxes"),
    ("SUBTASK REASONING:", "subtask_reasoning"),
    ("SUBTASK:", "subtask"),
    ("MOVE REASONING:", "move_reasoning"),
    ("MOVE:", "move"),
    ("GRIPPER POSITION:", "points"),
)
ACTION_TAG = "ACTION:"

# Longest tags first so "SUBTASK REASONING:" wins over "SUBTASK:"; the look-behind keeps "TASK:"
# from matching inside "SUBTASK:".
_TAG_RE = re.compile(
    r"(?<![A-Za-z])("
    + "|".join(re.escape(t) for t in sorted([t for t, _ in TAGS] + [ACTION_TAG], key=len, reverse=True))
    + ")"
)
_ALL_TAGS = (*tuple(t for t, _ in TAGS), ACTION_TAG)
_PARTIAL_TAG_RE = re.compile(r"(?:^|\s)([A-Z][A-Z ]*:?)$")
_BOX_RE = re.compile(r"([^\[\]]*?)\s*\[\s*(-?\d+)\s*,\s*(-?\d+)\s*,\s*(-?\d+)\s*,\s*(-?\d+)\s*\]")


def split_tags(text: str) -> dict[str, str]:
    """Tag -> raw value (first occurrence of each tag), for the 8 reasoning tags and ACTION."""
    found: dict[str, str] = {}
    matches = list(_TAG_RE.finditer(text))
    for i, m in enumerate(matches):
        end = matches[i + 1].start() if i + 1 < len(matches) else len(text)
        value = text[m.end() : end].strip()
        if i + 1 == len(matches):  # output cut inside the next tag ("... spoon. VISIBLE OBJ")
            frag = _PARTIAL_TAG_RE.search(value)
            if frag and any(t.startswith(frag.group(1)) and t != frag.group(1) for t in _ALL_TAGS):
                value = value[: frag.start()].rstrip()
        found.setdefault(m.group(1), value)
    return found


def parse_boxes(value: str) -> tuple[dict[str, list[int]], bool]:
    """``"spoon [1, 2, 3, 4], towel [5, 6, 7, 8]"`` -> ({name: box}, well_formed)."""
    boxes: dict[str, list[int]] = {}
    rest = value
    for m in _BOX_RE.finditer(value):
        name = m.group(1).strip().strip(",").strip()
        if name:
            boxes[name] = [int(m.group(k)) for k in range(2, 6)]
        rest = rest.replace(m.group(0), "", 1)
    leftover = rest.strip().strip(",").strip()
    return boxes, not leftover


class ECoTFormat(ReasoningFormat):
    """The E-CoT reasoning format and prompts."""

    name = "ecot"
    expected = tuple(f for _, f in TAGS)

    def _parse(self, text: str) -> tuple[dict[str, Any], list[str]]:
        raw = split_tags(text)
        fields: dict[str, Any] = {}
        missing: list[str] = []
        for tag, key in TAGS:
            if tag not in raw:
                missing.append(key)
                continue
            value = raw[tag]
            if key == "boxes":
                boxes, ok = parse_boxes(value)
                fields[key] = boxes
            elif key == "points":
                nums: list[int | float] = [round(v) for v in numbers(value)]
                fields[key] = pairs(nums)
                ok = bool(re.fullmatch(r"\[[\s\d,.-]*\]", value)) and len(nums) >= 2 and len(nums) % 2 == 0
            else:
                fields[key] = value.rstrip()
                ok = bool(value)
            if not ok:
                missing.append(key)
        return fields, missing

    def format(self, fields: Mapping[str, Any]) -> str:
        parts = []
        for tag, key in TAGS:
            if key not in fields:
                continue
            value = fields[key]
            if key == "boxes":
                value = ", ".join(f"{n} [{', '.join(str(int(v)) for v in b)}]" for n, b in value.items())
            elif key == "points":
                value = "[" + ", ".join(str(int(v)) for p in value for v in p) + "]"
            parts.append(f"{tag} {value}".rstrip())
        return " ".join(parts)

    def question(self, instruction: str) -> str:
        """The user turn the E-CoT model was trained on."""
        return f"What action should the robot take to {instruction.lower()}?"

    def prompt(self, instruction: str) -> str:
        """The full E-CoT prompt (embodied-CoT README), ending in ``ASSISTANT: TASK:``."""
        return f"{SYSTEM_PROMPT} USER: {self.question(instruction)} ASSISTANT: TASK:"

    def feedback_prompt(self, instruction: str, previous_reasoning: str, feedback: str) -> str:
        """The paper's E-CoT feedback template (system prompt and ``USER:`` turn marker added)."""
        body = "\n".join(
            [
                f"What action should the robot take to {instruction.lower()}",
                "You are a robotic assistant. Execute the following task based on observations.",
                "Previous Attempt:",
                f"Robot's Reasoning: {previous_reasoning}",
                f"Supervisor Feedback: {feedback}",
                "Consider the feedback above when planning your next action.",
            ]
        )
        return f"{SYSTEM_PROMPT} USER: {body}\nASSISTANT: TASK:"

    def feedback_reasoning(self, text: str) -> str:
        return " ".join(text.split(ACTION_TAG)[0].split())


ECOT = FORMATS.register("ecot")(ECoTFormat())
