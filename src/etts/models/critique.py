"""The written critique of a rejected E-CoT trace, derived from how it differs from the label.

One phrasing is shared by three places so that they agree: the feedback advisor is trained to write
it, the embedded policy is trained with it as supervisor feedback (so feedback steers it), and the
scripted fallback uses it. Pure Python (no torch).

    >>> critique({"subtask": "pick up the milk", "move": "move down"},
    ...          {"subtask": "move to the basket", "move": "move left"})
    'The subtask is wrong: the robot should pick up the milk, not move to the basket. The gripper should move down, not move left.'
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from typing import Any

_ROBOT = re.compile(r"robot should (.+?)(?:, not |\.(?: |$))")
_GRIPPER = re.compile(r"gripper should (.+?)(?:, not |\.(?: |$))")


def critique(label: Mapping[str, Any], sample: Mapping[str, Any]) -> str:
    """A short critique of `sample` (E-CoT fields) against the correct `label` fields.

    Names the wrong subtask and/or move and states the correct ones; when both agree it still
    restates them (a rejected trace can be wrong elsewhere, e.g. its points).
    """
    want_sub, got_sub = str(label.get("subtask", "")), str(sample.get("subtask", ""))
    want_move, got_move = str(label.get("move", "")), str(sample.get("move", ""))
    parts = []
    if got_sub != want_sub:
        parts.append(f"The subtask is wrong: the robot should {want_sub}, not {got_sub or 'nothing'}.")
    else:
        parts.append(f"The robot should {want_sub}.")
    if got_move != want_move:
        parts.append(f"The gripper should {want_move}, not {got_move or 'nothing'}.")
    else:
        parts.append(f"The gripper should {want_move}.")
    return " ".join(parts)


def parse_critique(text: str) -> dict[str, str | None]:
    """The subtask and move a critique in `critique`'s phrasing asks for (None where it names none).

        >>> parse_critique("The robot should pick up the milk. The gripper should move down, not move left.")
        {'subtask': 'pick up the milk', 'move': 'move down'}
    """
    sub, move = _ROBOT.search(text), _GRIPPER.search(text)
    return {"subtask": sub.group(1) if sub else None, "move": move.group(1) if move else None}
