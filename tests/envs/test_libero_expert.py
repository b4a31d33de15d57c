"""Scripted LIBERO experts, E-CoT labels (checked against the renderer's segmentation) and demos."""

from __future__ import annotations

import numpy as np
import pytest

from etts.envs.libero import LiberoConfig
from etts.envs.libero.labels import move_primitive
from etts.envs.libero.scene import display_name


def test_move_primitives_follow_the_robot_frame():
    assert move_primitive(np.array([0.0, 0.0, -0.8, 0, 0, 0, -1.0]), -1.0) == "move down"
    assert move_primitive(np.array([0.6, 0.5, 0.0, 0, 0, 0, -1.0]), -1.0) == "move forward left"
    assert move_primitive(np.array([0.0, -0.9, 0.1, 0, 0, 0, -1.0]), -1.0) == "move right"
    assert move_primitive(np.array([0.0, 0.0, 0.0, 0, 0, 0, 1.0]), -1.0) == "close gripper"
    assert move_primitive(np.array([0.0, 0.0, 0.0, 0, 0, 0, -1.0]), 1.0) == "open gripper"
    assert move_primitive(np.zeros(7) - np.r_[np.zeros(6), 1.0], -1.0) == "stop"


def test_display_names():
    assert display_name("akita_black_bowl_1") == "black bowl"
    assert display_name("basket_1_contain_region") == "basket"
    assert display_name("flat_stove_1_cook_region") == "cook region of the stove"
    assert display_name("red_basket_1_contain_region") == "basket"  # LIBERO-PRO's recoloured basket
    assert display_name("bigger_alphabet_soup_1") == "alphabet soup"
    assert display_name("yellow_stove_1_cook_region") == "cook region of the stove"


def _bddl_objects(path):
    """(instance, category) of a BDDL file's fixtures and objects, in file order (LIBERO's parser)."""
    from libero.libero.envs.bddl_utils import robosuite_parse_problem

    problem = robosuite_parse_problem(str(path))
    return [(inst, cat) for part in ("fixtures", "objects") for cat, insts in problem[part].items() for inst in insts]


def test_libero_pro_object_perturbations_keep_the_instructions_names():
    """Every object that a LIBERO-PRO `<suite>_object` task recolours or resizes into a category no
    LIBERO suite has is named as in the unperturbed task (which is what its instruction says)."""
    from pathlib import Path

    from libero.libero import get_libero_path

    # a new category that is another object, not a recoloured copy: LIBERO-10's book becomes a bowl
    other_objects = {("libero_10_object", "black_bowl")}

    root = Path(get_libero_path("bddl_files"))
    bases = ["libero_object", "libero_spatial", "libero_goal", "libero_10", "libero_90"]
    known = {c for b in bases for f in (root / b).glob("*.bddl") for _, c in _bddl_objects(f)}
    checked = 0
    for base in bases[:4]:
        for f in sorted((root / f"{base}_object").glob("*.bddl")):
            if not (root / base / f.name).is_file():
                continue
            orig, pert = _bddl_objects(root / base / f.name), _bddl_objects(f)
            assert len(orig) == len(pert), f
            for (ia, _), (ib, cb) in zip(orig, pert, strict=True):
                if cb in known or (f"{base}_object", cb) in other_objects:
                    continue
                assert display_name(ib) == display_name(ia), (f, ia, ib)
                assert display_name(f"{ib}_contain_region") == display_name(f"{ia}_contain_region")
                checked += 1
    assert checked >= 20


def _box_object(center, rot, half):
    """Privileged-state entry of a box-shaped object (8 corners in `_boxes`' order)."""
    signs = np.array([[a, b, c] for a in (-1, 1) for b in (-1, 1) for c in (-1, 1)], dtype=float)
    corners = center + (signs * half) @ rot.T
    return {"pos": center, "corners": corners, "collision_corners": corners, "aabb": (corners.min(0), corners.max(0))}


def _rot_x(deg):
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def test_rim_grasp_on_a_tilted_bowl_closes_across_the_level_rim():
    from etts.envs.libero.skills import PickPlace

    half = np.array([0.05, 0.05, 0.02])
    for tilt in (0.0, 35.0):
        bowl = _box_object(np.array([0.0, 0.0, 0.95]), _rot_x(tilt), half)
        skill = PickPlace("akita_black_bowl_1", None, "pick", "plate")
        point, axis = skill._rim_grasp({"objects": {"akita_black_bowl_1": bowl}}, bowl)
        assert abs(np.linalg.norm(point[:2]) - 0.045) < 0.01  # on the rim, just inside the wall
        if tilt:  # tilted about x: the rim is level at +-x, its wall inclined at +-y
            assert abs(axis[1]) < 0.3 and abs(axis[0]) > 0.9, axis


def test_pick_replans_while_the_object_settles():
    from etts.envs.libero.skills import PickPlace

    skill = PickPlace("cream_cheese_1", None, "pick", "basket")
    box = {"cream_cheese_1": _box_object(np.array([0.1, 0.0, 0.92]), np.eye(3), np.array([0.04, 0.02, 0.01]))}
    priv = {"objects": box, "eef_pos": np.array([0.0, 0.0, 1.2])}
    first = skill.step(priv).pos
    box["cream_cheese_1"] = _box_object(np.array([0.13, 0.02, 0.91]), np.eye(3), np.array([0.04, 0.02, 0.01]))
    second = skill.step(priv).pos
    np.testing.assert_allclose(second - first, [0.03, 0.02, -0.01], atol=1e-9)
    assert skill.phase == "approach"


def _resumed(eef, gap, obj_center=(0.1, 0.0, 0.92), closing=0.0):
    """A pick skill of a 4x4x8 cm box resumed with the end effector at `eef` and fingers `gap` apart
    (each finger moving inwards at `closing` m/s)."""
    from etts.envs.libero.skills import PickPlace, Place

    skill = PickPlace("milk_1", lambda priv: Place("basket", np.array([0.0, 0.3]), 0.90, 0.98), "pick", "basket")
    box = {"milk_1": _box_object(np.array(obj_center), np.eye(3), np.array([0.02, 0.02, 0.04]))}
    skill.resume({"objects": box, "eef_pos": np.array(eef, dtype=float), "gripper_qpos": np.array([gap / 2, -gap / 2]),
                  "gripper_qvel": np.array([-closing, closing])})
    return skill


def test_a_resumed_pick_starts_from_the_state_it_finds():
    grasp_z = 0.88 + 0.6 * 0.08  # the planned grasp height on this box (60 % of its height)
    held = _resumed([0.1, 0.0, 0.93], gap=0.04)  # fingers closed on the object
    assert held.phase == "lift"  # carried on, not dropped to grasp again
    assert held.carry_z >= 0.93 and held.carry_z >= 0.98 + 0.04
    high = _resumed([0.1, 0.2, 1.30], gap=0.04, obj_center=(0.1, 0.2, 1.29))
    # never down from where it is; already at the carry height: transport on (no lift/transport flip)
    assert high.phase == "transport" and high.carry_z == pytest.approx(1.30)
    assert _resumed([0.1, 0.0, 0.93], gap=0.0).phase == "approach"  # closed on nothing: start over
    assert _resumed([0.1, 0.0, grasp_z + 0.03], gap=0.078).phase == "descend"  # open, over the grasp point
    assert _resumed([0.13, 0.0, grasp_z + 0.03], gap=0.078).phase == "approach"  # 3 cm off: align first
    assert _resumed([0.1, 0.0, grasp_z + 0.12], gap=0.078).phase == "approach"  # still above the approach height
    closing = _resumed([0.1, 0.0, 0.93], gap=0.05, closing=0.05)  # fingers still closing on it
    assert closing.phase == "grasp" and np.allclose(closing.grasp, [0.1, 0.0, 0.93])  # finish the grasp in place
    assert _resumed([0.1, 0.0, 0.93], gap=0.05, closing=-0.05).phase == "release"  # letting go: go on opening
    assert _resumed([0.1, 0.0, 0.93], gap=0.05, closing=0.001).phase == "lift"  # settled on it: carry on
    # held and lowered over the basket's centre (release height: bottom 0.90 + eef above the box bottom + 1 cm)
    assert _resumed([0.0, 0.3, 0.95], gap=0.04, obj_center=(0.0, 0.3, 0.945)).phase == "release"
    # over it and still high: lowered on (lifting first would undo it)
    assert _resumed([0.0, 0.3, 1.10], gap=0.04, obj_center=(0.0, 0.3, 1.095)).phase == "lower"
    assert _resumed([0.1, 0.3, 1.10], gap=0.04, obj_center=(0.1, 0.3, 1.095)).phase == "transport"  # 10 cm off: carried over


@pytest.fixture(scope="module")
def recorded():
    """One expert episode of libero_object/0 (init state 0) with segmentation, recorded."""
    from etts.envs.libero.expert import run_episode

    env = LiberoConfig(suite="libero_object", cameras=("agentview",), segmentation=True).build()  # labels use agentview only
    try:
        yield run_episode(env, "libero_object/0", 0, 0, record=True)
    finally:
        env.close()


@pytest.mark.sim
@pytest.mark.slow
def test_expert_solves_an_object_task(recorded):
    assert recorded["success"] and recorded["steps"] < 280
    phases = [i.phase for i in recorded["infos"]]
    order = [p for k, p in enumerate(phases) if k == 0 or phases[k - 1] != p]
    assert order[:8] == ["approach", "descend", "grasp", "lift", "transport", "lower", "release", "retreat"][: len(order[:8])]


@pytest.mark.sim
@pytest.mark.slow
def test_labels_boxes_overlap_segmented_object_pixels(recorded):
    from etts.envs.libero.labels import label_step

    obs_list, actions, infos = recorded["observations"], recorded["actions"], recorded["infos"]
    checked = 0
    for t in (0, len(obs_list) // 2, len(obs_list) - 1):
        lab = label_step(obs_list, actions, infos, t, coord_size=128)  # same scale as the 128-px image
        seg = obs_list[t].privileged["segmentation"]
        assert lab["task"] == "pick up the alphabet soup and place it in the basket"
        assert lab["plan"].startswith("move to the alphabet soup, pick up the alphabet soup, move to the basket")
        assert len(lab["points"]) == 5 and all(0 <= c <= 128 for p in lab["points"] for c in p)
        for i, name in enumerate(seg["names"]):
            mask = seg["objects"] == i
            label = display_name(name)
            if mask.sum() < 5:
                continue
            assert label in lab["boxes"], (t, label)
            x1, y1, x2, y2 = lab["boxes"][label]
            inside = mask[max(0, y1) : y2 + 1, max(0, x1) : x2 + 1].sum()
            assert inside >= 0.8 * mask.sum(), (t, label, inside, mask.sum())
            checked += 1
    assert checked >= 10
    moves = {label_step(obs_list, actions, infos, t)["move"] for t in range(len(obs_list))}
    assert {"close gripper", "open gripper", "move down"} <= moves


@pytest.fixture(scope="module")
def spatial_env():
    """One spatial env without cameras (the expert reads privileged state only), shared by the tasks."""
    env = LiberoConfig(suite="libero_spatial", cameras=()).build()
    yield env
    env.close()


@pytest.mark.sim
@pytest.mark.slow
@pytest.mark.parametrize("task,episode", [("libero_spatial/0", 0), ("libero_spatial/6", 1)])
def test_expert_solves_spatial_tasks(spatial_env, task, episode):
    from etts.envs.libero.expert import run_episode

    assert run_episode(spatial_env, task, episode, 0)["success"]


def test_plan_opens_a_drawer_once_when_the_goal_asks_twice():
    from etts.envs.libero.plan import plan_for
    from etts.envs.libero.skills import PickPlace
    from etts.envs.libero.skills_goal import OpenDrawer

    region = "wooden_cabinet_1_top_region"
    priv = {
        "goal": [["Open", region], ["In", "akita_black_bowl_1", region]],  # libero_goal/3's predicates
        "objects": {"akita_black_bowl_1": {"fixture": False}, "wooden_cabinet_1": {"fixture": True}},
        "sites": {region: {}},
        "joints": {"wooden_cabinet_1_top_level": {"object": "wooden_cabinet_1", "type": "slide", "qpos": 0.0, "range": [-0.16, 0.01]}},
    }
    skills = plan_for(priv)
    assert [type(s) for s in skills] == [OpenDrawer, PickPlace]
    assert skills[0].name == "open the top drawer" and skills[1].name.endswith("in the top drawer")


def test_plan_opens_no_drawer_to_place_on_top_of_the_cabinet():
    from etts.envs.libero.plan import plan_for
    from etts.envs.libero.skills import PickPlace

    top = "wooden_cabinet_1_top_side"  # libero_goal/4: put the bowl on top of the cabinet
    priv = {
        "goal": [["On", "akita_black_bowl_1", top]],
        "objects": {"akita_black_bowl_1": {"fixture": False}, "wooden_cabinet_1": {"fixture": True}},
        "sites": {top: {}},
        "joints": {"wooden_cabinet_1_top_level": {"object": "wooden_cabinet_1", "type": "slide", "qpos": 0.0, "range": [-0.16, 0.01]}},
    }
    skills = plan_for(priv)
    assert [type(s) for s in skills] == [PickPlace]  # it used to open the top drawer first (130 steps)
    assert "drawer" not in skills[0].name


def test_open_drawer_approaches_the_bar_from_the_front_level():
    from etts.envs.libero.skills import rot_angle
    from etts.envs.libero.skills_goal import OpenDrawer, _down_from_front

    bar = _box_object(np.array([0.03, -0.14, 1.015]), np.eye(3), np.array([0.044, 0.008, 0.008]))
    face = _box_object(np.array([0.02, -0.165, 1.02]), np.eye(3), np.array([0.109, 0.003, 0.034]))
    joint = {"axis": np.array([0.0, -1.0, 0.0]), "qpos": 0.0, "corners": np.concatenate([face["corners"], bar["corners"]])}
    down = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])  # LIBERO's start: pointing down
    priv = {"joints": {"top_level": joint}, "eef_pos": np.array([-0.2, 0.0, 1.17]), "eef_mat": down}
    priv["gripper_qpos"] = np.array([0.04, -0.04])  # wide open
    skill = OpenDrawer("top_level", "open the top drawer", open_sign=-1.0)
    cmd = skill.step(priv)
    assert cmd.phase == "approach" and cmd.gripper == 1.0  # closes to half open: clear of the other handles
    priv["gripper_qpos"] = np.array([0.022, -0.022])
    assert skill.step(priv).gripper == 0.0  # then holds
    np.testing.assert_allclose(cmd.pos, [0.03, -0.14 - 0.005 + 0.09, 1.015], atol=1e-9)  # in front of the bar (+y)
    m = cmd.mat
    np.testing.assert_allclose(m @ m.T, np.eye(3), atol=1e-9)
    assert np.linalg.det(m) > 0.99
    np.testing.assert_allclose(m[:, 2], [0.0, -1.0, 0.0], atol=1e-9)  # pointing into the drawer, level
    assert abs(m[2, 0]) > 0.999  # fingers close above and below the bar
    back = _down_from_front(m)
    np.testing.assert_allclose(back[:, 2], [0.0, 0.0, -1.0], atol=1e-9)
    assert np.linalg.det(back) > 0.99 and abs(rot_angle(back @ m.T) - np.pi / 2) < 1e-6  # a quarter turn about the bar


@pytest.mark.sim
@pytest.mark.slow
def test_expert_opens_the_middle_drawer():
    from etts.envs.libero.expert import run_episode

    env = LiberoConfig(suite="libero_goal", cameras=()).build()
    try:
        out = run_episode(env, "libero_goal/0", 0, 0)  # the middle handle is under the top drawer's
    finally:
        env.close()
    assert out["success"] and out["steps"] < 200
