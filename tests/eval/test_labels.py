import numpy as np
import pytest

from etts.eval.labels import named_objects, reasoning_label
from etts.reasoning.ecot import ECOT
from etts.types import Observation, Reasoning

TRACE = (
    "TASK: pick up the milk and place it in the basket PLAN: move to the {o}, pick up the {o}, move to the basket, "
    "place the {o} in the basket VISIBLE OBJECTS: basket [174, 98, 238, 162], milk [50, 98, 70, 138], "
    "tomato sauce [138, 106, 158, 134], black bowl 2 [1, 2, 3, 4] SUBTASK REASONING: The gripper is above it. "
    "SUBTASK: pick up the {s} MOVE REASONING: To pick it up, the gripper should move down. MOVE: move down "
    "GRIPPER POSITION: [54, 110, 62, 114]"
)
OBS = Observation(images={}, state=np.zeros(3), instruction="pick up the milk and place it in the basket")


def test_named_objects_stop_at_prepositions():
    assert named_objects("place the tomato sauce in the basket") == ["tomato sauce", "basket"]
    assert named_objects("put the black bowl on the plate, open the top drawer of the cabinet") == [
        "black bowl", "plate", "top drawer", "cabinet"]
    assert named_objects("done") == []


def test_ecot_traces_are_labelled_by_the_objects_their_plan_and_subtask_name():
    assert reasoning_label(OBS, ECOT.parse(TRACE.format(o="milk", s="milk"))) is True
    assert reasoning_label(OBS, ECOT.parse(TRACE.format(o="tomato sauce", s="tomato sauce"))) is False
    assert reasoning_label(OBS, ECOT.parse(TRACE.format(o="milk", s="tomato sauce"))) is False  # the subtask strays
    # no object named at all: no label
    assert reasoning_label(OBS, Reasoning(text="", fields={"plan": "done", "subtask": "done"}, format="ecot")) is None
    # the object the plan heads for first counts even when the trace's box list misses it; other
    # names outside the box list (regions, parts) do not
    unseen = {"plan": "move to the cream cheese, place it in the basket", "subtask": "pick up the cream cheese", "boxes": {}}
    assert reasoning_label(OBS, Reasoning(text="", fields=unseen, format="ecot")) is False
    region = {"plan": "move to the milk, place it in the cook region of the basket", "subtask": "pick up the milk",
              "boxes": {"milk": [1, 2, 3, 4]}}
    assert reasoning_label(OBS, Reasoning(text="", fields=region, format="ecot")) is True
    assert reasoning_label(OBS, Reasoning(text="garbage", fields={}, format="ecot")) is None
    # numbered duplicates ("black bowl 2") count as the object they name
    bowl = Observation(images={}, state=np.zeros(3), instruction="put the black bowl in the basket")
    assert reasoning_label(bowl, ECOT.parse(TRACE.format(o="black bowl", s="black bowl"))) is True


@pytest.mark.sim
def test_on_libero_a_trace_is_labelled_by_the_experts_plan_whatever_the_instruction_says():
    pytest.importorskip("libero")
    from etts.envs.libero import LiberoConfig

    env = LiberoConfig(suite="libero_goal_lan", cameras=(), image_size=64).build()
    try:
        obs = env.reset("libero_goal_lan/7", 0, seed=0)  # "switch on the stove": no word of the plan's
    finally:
        env.close()
    assert obs.instruction == "switch on the stove"
    right = {"plan": "turn on the stove", "subtask": "turn on the stove"}
    wrong = {"plan": "open the middle drawer", "subtask": "open the middle drawer"}
    assert reasoning_label(obs, Reasoning(text="", fields=right, format="ecot")) is True
    assert reasoning_label(obs, Reasoning(text="", fields=wrong, format="ecot")) is False
