"""Ground-truth correctness labels for reasoning traces, where the simulator can tell.

A labeler maps (observation, reasoning) to True/False, or None when it cannot judge. Labels are
recorded per candidate on decision steps, so the report can check the reasoning verifier's S_c
against label correctness, not only against episode success. Only scripted envs with privileged
state have labelers; real policies' formats get None.
"""

from __future__ import annotations

from collections.abc import Callable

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


LABELERS: dict[str, Labeler] = {"tabletop": _tabletop}


def reasoning_label(obs: Observation, reasoning: Reasoning) -> bool | None:
    """Whether `reasoning` targets the right objects and subtask, or None when unknown."""
    fn = LABELERS.get(reasoning.format)
    if fn is None:
        return None
    try:
        return fn(obs, reasoning)
    except (KeyError, TypeError, ValueError):
        return None
