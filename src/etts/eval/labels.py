"""Ground-truth correctness labels for reasoning traces, where the simulator can tell.

A labeler maps (observation, reasoning) to True/False, or None when it cannot judge. Labels are
recorded per candidate on decision steps, so the report can check the reasoning verifier's S_c
against label correctness, not only against episode success. The scripted tabletop env labels
from privileged state; E-CoT traces get a partial label by the scripted expert's plan where the
observation carries the LIBERO task's goal (privileged: does the trace plan what the expert would?),
else partially from the instruction alone (do the plan and the subtask name the instruction's
objects?); button-sequence traces (`tabletop_buttons`) by whether they work on the next button;
other formats get None.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Mapping
from typing import Any

from etts.types import Observation, Reasoning

Labeler = Callable[[Observation, Reasoning], "bool | None"]


def _tabletop(obs: Observation, reasoning: Reasoning) -> bool | None:
    from etts.envs.tabletop import subgoal

    priv = obs.privileged
    if "target_block" not in priv:
        return None
    kind, _ = subgoal(priv, priv["target_block"], priv["target_bowl"])
    f = reasoning.fields
    right = f.get("target_object") == priv["target_block"] and f.get("kind") == kind
    if kind == "place":
        right = right and f.get("target_bowl") == priv["target_bowl"]
    return bool(right)


def _buttons(obs: Observation, reasoning: Reasoning) -> bool | None:
    priv = obs.privileged
    if "sequence" not in priv:
        return None
    seq = list(priv["sequence"])
    return reasoning.fields.get("target") == seq[min(int(priv["progress"]), len(seq) - 1)]


# "the <object>" up to the next preposition, comma or the end: "place the milk in the basket" ->
# milk, basket (LIBERO's and E-CoT's phrasing of plan steps and subtasks)
_THE = re.compile(r"\bthe ([a-z][a-z ]*?)(?= (?:in|on|into|onto|to|from|of|at|and|next|inside|under|over)\b|,|\.|$)")


def named_objects(text: str) -> list[str]:
    """The objects a plan step or subtask names ("the X"), in order."""
    return [m.strip() for m in _THE.findall(text.lower())]


def expert_plan(privileged: Mapping[str, Any]) -> str | None:
    """The LIBERO scripted expert's plan for the task whose goal `privileged` holds (the label's
    `plan` field), or None without a goal or for goals the expert has no skill for."""
    if "goal" not in privileged:
        return None
    try:
        from etts.envs.libero.plan import plan_for

        return ", ".join(sub for skill in plan_for(dict(privileged)) for sub in skill.subtasks())
    except (ImportError, NotImplementedError, KeyError, TypeError, ValueError):
        return None


def _ecot(obs: Observation, reasoning: Reasoning) -> bool | None:
    """With the task's goal in the privileged state and a plan in the trace: whether the plan is
    the expert's (a paraphrased instruction shares no words with it). Otherwise whether the plan
    and the subtask head for the instruction's objects: False when the first
    object either names, or any scene object (one of the trace's own visible objects) they name,
    is not in the instruction; True when all are; None when they name none.
    A partial label: it says nothing about the subtask's phase, the move or the boxes."""
    f = reasoning.fields
    if f.get("plan") and (want := expert_plan(obs.privileged or {})) is not None:
        from etts.models.critique import same_plan

        return bool(same_plan(str(f["plan"]), want))
    scene = {re.sub(r" \d+$", "", str(n)).lower() for n in (f.get("boxes") or {})}
    plan, subtask = named_objects(str(f.get("plan", ""))), named_objects(str(f.get("subtask", "")))
    # the first object each heads for counts even when the trace's own box list misses it
    names = [n for n in plan + subtask if n in scene] + plan[:1] + subtask[:1]
    if not names:
        return None
    instruction = obs.instruction.lower()
    return all(re.search(rf"\b{re.escape(n)}\b", instruction) for n in names)


LABELERS: dict[str, Labeler] = {"tabletop": _tabletop, "buttons": _buttons, "ecot": _ecot}


def reasoning_label(obs: Observation, reasoning: Reasoning) -> bool | None:
    """Whether `reasoning` targets the right objects and subtask, or None when unknown."""
    fn = LABELERS.get(reasoning.format)
    if fn is None:
        return None
    try:
        return fn(obs, reasoning)
    except (KeyError, TypeError, ValueError):
        return None
