"""From a LIBERO task's BDDL goal predicates to the scripted expert's list of skills."""

from __future__ import annotations

from typing import Any

from etts.envs.libero.scene import display_name
from etts.envs.libero.skills import PickPlace, Skill, _place_in_region, _place_on_object
from etts.envs.libero.skills_goal import OpenDrawer, TurnKnob


def _owner(priv: dict[str, Any], site: str) -> str | None:
    return next((k for k in priv["objects"] if site.startswith(k + "_")), None)


def _drawer_joint(priv: dict[str, Any], region: str) -> str | None:
    """The slide joint of the drawer holding `region` (`<cabinet>_<level>_region` -> `<cabinet>_<level>_level`);
    None for other sites, such as the cabinet's top surface (`<cabinet>_top_side`)."""
    owner = _owner(priv, region)
    if owner is None:
        return None
    parts = region[len(owner) + 1 :].split("_")
    if len(parts) != 2 or parts[1] != "region":
        return None
    level = parts[0]
    for name, j in priv["joints"].items():
        if j["object"] == owner and j["type"] == "slide" and level in name:
            return name
    return None


def _drawer_name(region: str) -> str:
    """`wooden_cabinet_1_top_region` -> `top drawer`."""
    return f"{display_name(region).split(' of ')[0].replace(' region', '')} drawer"


def _open_sign(j: dict[str, Any]) -> float:
    return -1.0 if j["range"][0] < -0.05 else 1.0


def _pick_place(priv: dict[str, Any], op: str, obj: str, target: str) -> list[Skill]:
    objects, sites = priv["objects"], priv["sites"]
    what = display_name(obj)
    if target in objects:
        where = display_name(target)
        return [PickPlace(obj, _place_on_object(target), f"pick up the {what} and place it on the {where}", where)]
    if target not in sites:
        raise NotImplementedError(f"no skill for goal ({op} {obj} {target})")
    skills: list[Skill] = []
    joint = _drawer_joint(priv, target)
    if joint is not None:
        j = priv["joints"][joint]
        if abs(j["qpos"]) < 0.1:
            skills.append(OpenDrawer(joint, f"open the {_drawer_name(target)}", _open_sign(j)))
    container = _owner(priv, target)
    movable = container is not None and not objects[container]["fixture"]
    where = display_name(container if movable else target) if container else display_name(target)
    if joint is not None:
        where = _drawer_name(target)
    prep = "in" if op == "in" else "on"
    name = f"pick up the {what} and place it {prep} the {where}"
    skills.append(PickPlace(obj, _place_in_region(target, container if movable else None), name, where))
    return skills


def plan_for(priv: dict[str, Any]) -> list[Skill]:
    """Skills for the task's goal predicates; raises NotImplementedError for unsupported goals."""
    skills: list[Skill] = []
    for pred in priv["goal"]:
        op, *args = [a.lower() for a in pred]
        if op in ("in", "on") and len(args) == 2 and args[0] in priv["objects"]:
            skills += _pick_place(priv, op, *args)
        elif op == "open" and len(args) == 1 and (joint := _drawer_joint(priv, args[0])):
            j = priv["joints"][joint]
            skills.append(OpenDrawer(joint, f"open the {_drawer_name(args[0])}", _open_sign(j)))
        elif op == "turnon" and len(args) == 1:
            hinge = next((n for n, j in priv["joints"].items() if j["object"] == args[0] and j["type"] == "hinge"), None)
            if hinge is None:
                raise NotImplementedError(f"no hinge to turn on for {pred}")
            skills.append(TurnKnob(hinge, f"turn on the {display_name(args[0])}"))
        else:
            raise NotImplementedError(f"no skill for goal {pred}")
    return _drop_repeated_openings(skills)


def _drop_repeated_openings(skills: list[Skill]) -> list[Skill]:
    """One opening per drawer ("open the top drawer and put the bowl inside" asks for it twice)."""
    seen: set[str] = set()
    out: list[Skill] = []
    for s in skills:
        if isinstance(s, OpenDrawer):
            if s.joint in seen:
                continue
            seen.add(s.joint)
        out.append(s)
    return out
