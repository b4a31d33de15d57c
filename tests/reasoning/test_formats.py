"""Reasoning formats: round trips on the paper's examples, partial and malformed output, prompts."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from etts.reasoning import format_names, get_format
from etts.reasoning.er1 import ER1Format
from etts.types import Prompt
from tests.reasoning.examples import (
    ECOT_FIELDS,
    ECOT_TRACE,
    ER1_PAPER,
    ER1_THINK,
    MOLMOACT_DEPTH,
    MOLMOACT_PAPER,
    MOLMOACT_TRACE,
    PAPER_FEEDBACK,
    PI05_PAPER,
)

ECOT, MOLMO, ER1, TEXT = (get_format(n) for n in ("ecot", "molmoact", "er1", "text"))


def test_registry_lists_the_four_families():
    assert set(format_names()) >= {"ecot", "molmoact", "er1", "text"}
    with pytest.raises(KeyError, match="did you mean 'ecot'"):
        get_format("ecto")


def test_ecot_parses_every_field_in_generation_order():
    r = ECOT.parse(ECOT_TRACE + " ACTION: \u0100\u0101")
    assert r.complete and r.missing == () and r.format == "ecot"
    assert dict(r.fields) == ECOT_FIELDS
    assert list(r.fields) == [k for k in ECOT.expected]


def test_ecot_round_trip():
    assert ECOT.format(ECOT_FIELDS) == ECOT_TRACE
    assert dict(ECOT.parse(ECOT.format(ECOT_FIELDS)).fields) == ECOT_FIELDS


def test_ecot_task_tag_is_not_matched_inside_subtask():
    r = ECOT.parse("SUBTASK: grasp the spoon.")
    assert "task" not in r.fields and r.fields["subtask"] == "grasp the spoon."


def test_ecot_truncated_keeps_what_it_has_and_flags_the_rest():
    cut = ECOT_TRACE.index("the blue towel") + 10  # inside the second box
    r = ECOT.parse(ECOT_TRACE[:cut])
    assert not r.complete
    assert r.fields["boxes"] == {"a silver spoon": [84, 112, 121, 139]}
    assert r.missing == ("boxes", "subtask_reasoning", "subtask", "move_reasoning", "move", "points")


def test_ecot_truncated_gripper_list_is_flagged():
    r = ECOT.parse(ECOT_TRACE[:-6])  # "... 104, 1"
    assert "points" in r.missing and r.fields["points"][:4] == ECOT_FIELDS["points"][:4]


def test_ecot_empty_visible_objects_is_complete():
    r = ECOT.parse(ECOT_TRACE.replace("a silver spoon [84, 112, 121, 139], the blue towel [126, 118, 201, 173] ", ""))
    assert r.complete and r.fields["boxes"] == {}


def test_molmoact_paper_example():
    r = MOLMO.parse(MOLMOACT_PAPER)
    assert r.complete
    assert r.fields["depth"] == MOLMOACT_DEPTH and len(r.fields["depth"]) == 100
    assert r.fields["points"] == MOLMOACT_TRACE


def test_molmoact_round_trip_and_action_sentence_ignored():
    text = MOLMO.format({"depth": MOLMOACT_DEPTH, "points": MOLMOACT_TRACE})
    assert text.startswith("The depth map of the image is <DEPTH_START><DEPTH_26><DEPTH_56>")
    r = MOLMO.parse(text + " Based on this information, the action that the robot should take is [[1, 2]].")
    assert r.complete and r.fields["points"] == MOLMOACT_TRACE and r.fields["depth"] == MOLMOACT_DEPTH


@pytest.mark.parametrize(
    ("text", "missing"),
    [
        ("The depth map of the image is <DEPTH_START><DEPTH_3><DEPTH_9", ("depth", "points")),
        ("<DEPTH_START><DEPTH_3><DEPTH_END>. The trajectory of the end effector is [[1, 2], [3,", ("points",)),
        ("<DEPTH_START><DEPTH_300><DEPTH_END>. The trajectory is [[1, 2]].", ("depth",)),
        ("no reasoning at all", ("depth", "points")),
    ],
)
def test_molmoact_partial(text, missing):
    r = MOLMO.parse(text)
    assert not r.complete and r.missing == missing


def test_er1_paper_example_and_round_trip():
    r = ER1.parse(ER1_PAPER)
    assert r.complete and r.fields["think"] == ER1_THINK
    assert r.fields["points"] == [[112, 140], [118, 146]]
    again = ER1.parse(ER1.format(r.fields))
    assert dict(again.fields) == dict(r.fields)


def test_er1_converts_model_pixels_to_256px():
    fmt = ER1Format(image_size=(512, 384))
    r = fmt.parse("<think>t</think><answer><point>[[256, 192]]</point></answer>")
    assert r.fields["points"] == [[128, 128]] and r.fields["points_px"] == [[256, 192]]
    assert "[[256, 192]]" in fmt.format({"think": "t", "points": [[128, 128]]})


@pytest.mark.parametrize(
    "text",
    ["<think> I should grasp", "<think>x</think><answer><point>[[1, 2], [3", "<think>x</think>", ""],
)
def test_er1_partial(text):
    r = ER1.parse(text)
    assert not r.complete and "points" in r.missing


def test_text_pi05_example():
    r = TEXT.parse(PI05_PAPER)
    assert r.complete and r.fields == {"subtask": "Pick up the pillow."}
    assert TEXT.format(r.fields) == PI05_PAPER
    assert not TEXT.parse("  \n ").complete


@settings(max_examples=60, deadline=None)
@given(st.text(max_size=300), st.sampled_from(["ecot", "molmoact", "er1", "text"]))
def test_parsers_never_raise(text, name):
    r = get_format(name).parse(text)
    assert r.text == text and r.complete == (not r.missing)


@settings(max_examples=40, deadline=None)
@given(st.integers(1, len(ECOT_TRACE) - 1))
def test_ecot_any_truncation_parses_partially(cut):
    r = ECOT.parse(ECOT_TRACE[:cut])
    assert not r.complete or cut > len(ECOT_TRACE) - 2
    keys = list(r.fields)
    for key in keys[:-1]:  # fields followed by the next tag are whole
        assert r.fields[key] == ECOT_FIELDS[key]
    if keys and isinstance(r.fields[keys[-1]], str):  # free text cut mid-way is a prefix
        assert ECOT_FIELDS[keys[-1]].startswith(r.fields[keys[-1]])


# --------------------------------------------------------------------------- prompts


def test_ecot_prompts():
    assert ECOT.prompt("Put the spoon on the towel") == (
        "A chat between a curious user and an artificial intelligence assistant. The assistant gives helpful, "
        "detailed, and polite answers to the user's questions. USER: What action should the robot take to "
        "put the spoon on the towel? ASSISTANT: TASK:"
    )
    p = ECOT.render(Prompt("put the spoon on the towel", PAPER_FEEDBACK, ECOT_TRACE + " ACTION: xyz"))
    assert p.endswith(
        "USER: What action should the robot take to put the spoon on the towel\n"
        "You are a robotic assistant. Execute the following task based on observations.\n"
        "Previous Attempt:\n"
        f"Robot's Reasoning: {ECOT_TRACE}\n"
        f"Supervisor Feedback: {PAPER_FEEDBACK}\n"
        "Consider the feedback above when planning your next action.\n"
        "ASSISTANT: TASK:"
    )


def test_molmoact_feedback_prompt_is_the_papers_and_uses_the_trace_thought():
    p = MOLMO.render(Prompt("put the spoon on the towel", "Go lower.", MOLMOACT_PAPER))
    assert p.split("\n") == [
        "The task is put the spoon on the towel.",
        "What is the action that the robot should take?",
        "To figure out the action that the robot should take to put the spoon on the towel, please consider "
        "the following.",
        "Here is the previous reasoning and feedback:",
        "- Previous Reasoning (Trace thought): The trajectory of the end effector is "
        "[[108, 59], [81, 89], [76, 111], [76, 125], [78, 71]].",
        "- Supervisor Feedback: Go lower.",
        "Please take into account the supervisor's feedback above to improve your next reasoning and action "
        "decision.",
        "Let's think through it step by step.",
        "First, what is the depth map for this image?",
        "Second, what is the trajectory of the end effector?",
        "Based on the depth map of the image and the trajectory of the end effector, what is the action that "
        "the robot should take?",
    ]
    assert MOLMO.render(Prompt("close the drawer")).startswith("The task is close the drawer. What is the action")


def test_er1_feedback_prompt_is_the_papers():
    p = ER1.render(Prompt("the spoon", "Pick the handle.", ER1_PAPER)).split("\n")
    assert p[0] == "Provide one or more points coordinate of objects region this sentence describes: the spoon."
    assert p[1] == "The results are presented in a format <point>[[x1,y1], [x2,y2], ...]</point>."
    assert p[2:5] == ["Previous Attempt:", f"Robot's Reasoning: {' '.join(ER1_PAPER.split())}",
                      "Supervisor Feedback: Pick the handle."]
    assert p[-1] == "<think> reasoning process here </think><answer><point>[[x1, y1], [x2, y2], ...]</point></answer>"
    assert "Previous Attempt:" not in ER1.render(Prompt("the spoon"))


def test_text_feedback_prompt_carries_reasoning_and_feedback():
    p = TEXT.render(Prompt("tidy up", "Pick the cup first.", "Pick up the pillow."))
    assert p.endswith("Previous reasoning: Pick up the pillow.\nSupervisor feedback: Pick the cup first.")
    assert TEXT.render(Prompt("tidy up")).startswith("The robot's task is: tidy up.")
