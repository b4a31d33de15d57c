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
_PLAN = re.compile(r"plan should be: (.+?)(?:; not: |\.(?: |$))")


def critique(label: Mapping[str, Any], sample: Mapping[str, Any], plan: bool = False) -> str:
    """A short critique of `sample` (E-CoT fields) against the correct `label` fields.

    Names the wrong subtask and/or move and states the correct ones; when both agree it still
    restates them (a rejected trace can be wrong elsewhere, e.g. its points). With `plan`, a trace
    that states a plan other than the label's (case and spacing aside) is first told the plan:

        >>> critique({"plan": "move to the bowl, pick up the bowl", "subtask": "move to the bowl", "move": "move down"},
        ...          {"plan": "move to the plate", "subtask": "move to the bowl", "move": "move down"}, plan=True)
        'The plan should be: move to the bowl, pick up the bowl; not: move to the plate. The robot should move to the bowl. The gripper should move down.'
    """
    want_sub, got_sub = str(label.get("subtask", "")), str(sample.get("subtask", ""))
    want_move, got_move = str(label.get("move", "")), str(sample.get("move", ""))
    parts = []
    want_plan, got_plan = _norm(label.get("plan")), _norm(sample.get("plan"))
    if plan and want_plan and got_plan and not same_plan(got_plan, want_plan):
        parts.append(plan_sentence(want_plan, got_plan))
    if got_sub != want_sub:
        parts.append(f"The subtask is wrong: the robot should {want_sub}, not {got_sub or 'nothing'}.")
    else:
        parts.append(f"The robot should {want_sub}.")
    if got_move != want_move:
        parts.append(f"The gripper should {want_move}, not {got_move or 'nothing'}.")
    else:
        parts.append(f"The gripper should {want_move}.")
    return " ".join(parts)


def plan_sentence(want: str, got: str) -> str:
    """The critique's first sentence when a trace plans `got` where `want` was asked for (the
    phrasing `parse_critique` reads back and a `constrain` policy fixes)."""
    return f"The plan should be: {want}; not: {got}."


def parse_critique(text: str) -> dict[str, str | None]:
    """The subtask, move and plan a critique in `critique`'s phrasing asks for (None where it names none).

        >>> parse_critique("The robot should pick up the milk. The gripper should move down, not move left.")
        {'subtask': 'pick up the milk', 'move': 'move down', 'plan': None}
    """
    sub, move, plan = _ROBOT.search(text), _GRIPPER.search(text), _PLAN.search(text)
    return {"subtask": sub.group(1) if sub else None, "move": move.group(1) if move else None,
            "plan": plan.group(1) if plan else None}


def same_plan(got: Any, want: Any) -> bool:
    """True when two plan texts are the same plan (case and spacing aside): what the oracle, the
    critique and the verifier's training labels all count as one plan.

    >>> same_plan("Move to the milk,  pick up the milk", "move to the milk, pick up the milk")
    True
    """
    return _norm(got) == _norm(want)


def _norm(text: Any) -> str:
    """A plan's text with case and spacing normalised ('' for none)."""
    return " ".join(str(text or "").lower().split())
