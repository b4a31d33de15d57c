"""Reasoning examples from the paper's appendix ("Base Models", "Examples on Feedback-Guided
Iterative Refinement") and, for E-CoT, in embodied-CoT's generation format."""

# MolmoAct (appendix "Base Models"): the depth map's 100 codes and the end-effector trace, verbatim.
MOLMOACT_DEPTH = [
    26, 56, 75, 101, 69, 55, 25, 69, 8, 32, 101, 125, 26, 75, 25, 55, 25, 9, 69, 32, 26, 74, 116, 84, 75,
    74, 116, 116, 9, 69, 26, 116, 74, 9, 125, 74, 25, 116, 9, 69, 26, 84, 28, 25, 8, 25, 116, 25, 9, 8,
    101, 55, 103, 25, 74, 56, 9, 116, 9, 32, 75, 116, 9, 74, 28, 32, 8, 69, 69, 69, 75, 26, 32, 55, 74,
    8, 56, 8, 8, 8, 75, 26, 8, 74, 74, 9, 56, 101, 56, 56, 69, 8, 84, 76, 103, 30, 69, 55, 25, 116,
]
MOLMOACT_TRACE = [[108, 59], [81, 89], [76, 111], [76, 125], [78, 71]]
MOLMOACT_PAPER = (
    "The depth map of the image is: <DEPTH_START> "
    + " ".join(f"<DEPTH_{k}>" for k in MOLMOACT_DEPTH)
    + " <DEPTH_END>. The trajectory of the end effector in the image is: "
    "[[108,59], [81,89], [76,111], [76,125], [78,71]]."
)

# Embodied-R1 (appendix "Base Models"): the paper's <think> text; the points are illustrative.
ER1_THINK = (
    "I should first grasp the handle and lift it from the base. The drawer is on the tabletop, positioned "
    "further back, closer to the wall. I need to avoid obstacles and carefully move the moka pot from the "
    "current position to the right side of the drawer."
)
ER1_PAPER = f"<think> {ER1_THINK} </think><answer><point>[[112, 140], [118, 146]]</point></answer>"

# pi0.5 (appendix "Base Models").
PI05_PAPER = "Pick up the pillow."

# E-CoT: the paper lists the fields (TASK, PLAN, SUBTASK, ...) but prints no full trace; this one
# is the paper's running task ("put the spoon on the towel") written in embodied-CoT's format.
ECOT_TRACE = (
    "TASK: Put the spoon on the towel. "
    "PLAN: Move to the spoon, grasp the spoon, move to the towel, release the spoon. "
    "VISIBLE OBJECTS: a silver spoon [84, 112, 121, 139], the blue towel [126, 118, 201, 173] "
    "SUBTASK REASONING: The spoon has not been grasped yet, so the robot must first reach it. "
    "SUBTASK: Move to the spoon. "
    "MOVE REASONING: The spoon is to the left of and below the gripper. "
    "MOVE: move left down "
    "GRIPPER POSITION: [140, 70, 131, 76, 120, 84, 110, 92, 104, 100]"
)
ECOT_FIELDS = {
    "task": "Put the spoon on the towel.",
    "plan": "Move to the spoon, grasp the spoon, move to the towel, release the spoon.",
    "boxes": {"a silver spoon": [84, 112, 121, 139], "the blue towel": [126, 118, 201, 173]},
    "subtask_reasoning": "The spoon has not been grasped yet, so the robot must first reach it.",
    "subtask": "Move to the spoon.",
    "move_reasoning": "The spoon is to the left of and below the gripper.",
    "move": "move left down",
    "points": [[140, 70], [131, 76], [120, 84], [110, 92], [104, 100]],
}

# Supervisor feedback of step 10-2 (appendix "Feedback Example"), verbatim.
PAPER_FEEDBACK = (
    "The robot seems to be focusing on moving towards the spoon but hasn't yet grasped it correctly. It "
    "should prioritize ensuring that the gripper is properly aligned with the spoon before attempting to "
    "pick it up. A minor adjustment could be refining the grip position to make sure it aligns more "
    "directly with the spoon's placement. This should help improve the action quality by making the next "
    "move more precise and effective."
)
