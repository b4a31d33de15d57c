"""Constants and helpers shared by the adapter tests (the answers the tiny checkpoint is taught)."""

from __future__ import annotations

from etts.reasoning.molmoact import MOLMOACT
from etts.types import CameraModel, Observation

INSTRUCTION = "put the spoon on the towel"
ECOT_ANSWER_TRACE = (
    "TASK: Put the spoon on the towel. PLAN: grasp the spoon, move to the towel, release. "
    "VISIBLE OBJECTS: spoon [84, 112, 121, 139], towel [126, 118, 201, 173] "
    "SUBTASK REASONING: the spoon is not grasped. SUBTASK: grasp the spoon. "
    "MOVE REASONING: the spoon is left. MOVE: move left GRIPPER POSITION: [140, 70, 131, 76]"
)
ECOT_BINS = [10, 50, 100, 128, 200, 250, 3]  # discretised bins 1..256 -> token id V - bin
MOLMO_DEPTH = [3, 17, 40, 99, 127, 0, 64, 5, 8, 2]
MOLMO_TRACE = [[100, 60], [90, 80]]
MOLMO_BINS = [200, 60, 128, 1, 256, 140, 20]
ER1_ANSWER = "<think>The spoon is in the middle; grasp it.</think><answer><point>[[128, 128]]</point></answer>"
PLANNER_ANSWER = "Pick up the spoon."
NORM_STATS = {
    "bridge_orig": {
        "action": {
            "q01": [-0.03, -0.04, -0.02, -0.1, -0.1, -0.2, 0.0],
            "q99": [0.03, 0.04, 0.05, 0.1, 0.1, 0.2, 1.0],
            "mask": [True, True, True, True, True, True, False],
        }
    }
}


def ecot_answer(tok) -> str:
    return ECOT_ANSWER_TRACE[len("TASK:") :] + " ACTION: " + "".join(tok.convert_ids_to_tokens([tok.vocab_size - b for b in ECOT_BINS]))


def molmo_answer(tok) -> str:
    acts = tok.convert_ids_to_tokens([tok.vocab_size - b for b in MOLMO_BINS])
    return (
        MOLMOACT.format({"depth": MOLMO_DEPTH, "points": MOLMO_TRACE})
        + " Based on this information, the action that the robot should take is "
        + str(list(acts)) + "."
    )


def chat(proc, text: str) -> str:
    return proc.apply_chat_template(
        [{"role": "user", "content": [{"type": "image"}, {"type": "text", "text": text}]}],
        tokenize=False, add_generation_prompt=True,
    )


def observation(image, **kw) -> Observation:
    return Observation(images={"agentview": image}, state=kw.pop("state", [0.0] * 8), instruction=INSTRUCTION, **kw)


def pinhole(width: int, height: int, depth=None) -> CameraModel:
    """A camera 1 m above the table looking straight down (world z up), focal length = width."""
    import numpy as np

    k = np.array([[width, 0, width / 2], [0, width, height / 2], [0, 0, 1.0]])
    e = np.array([[1.0, 0, 0, 0], [0, -1, 0, 0], [0, 0, -1, 1.0], [0, 0, 0, 1]])
    return CameraModel(intrinsics=k, extrinsics=e, depth=depth)


# The `bridge_orig` entry of the Bridge E-CoT / OpenVLA checkpoints' dataset_statistics.json, as
# those checkpoints ship it: the gripper (last dim) is left un-normalised (mask false) and its
# raw values live in [0, 1] (1 = open).
BRIDGE_DATASET_STATISTICS = {
    "bridge_orig": {
        "action": {
            "mean": [0.0002334194869035855, 0.00013004911306779832, -0.00012762474943883717,
                     -0.0001556558854645118, -0.0004039328487124294, 0.00023557482927571982, 0.5764579176902771],
            "std": [0.009765930473804474, 0.013689135201275349, 0.012667362578213215, 0.028534092009067535,
                    0.030637972056865692, 0.07691419124603271, 0.4973701536655426],
            "max": [0.41691166162490845, 0.25864794850349426, 0.21218234300613403, 3.122201919555664,
                    1.8618112802505493, 6.280478477478027, 1.0],
            "min": [-0.4007510244846344, -0.13874775171279907, -0.22553899884223938, -3.2010786533355713,
                    -1.8618112802505493, -6.279075622558594, 0.0],
            "q01": [-0.02872725307941437, -0.04170349963009357, -0.026093858778476715, -0.08092105075716972,
                    -0.09288699507713317, -0.20718276381492615, 0.0],
            "q99": [0.028309678435325586, 0.040855254605412394, 0.040161586627364146, 0.08192047759890528,
                    0.07792850524187081, 0.20382574498653397, 1.0],
            "mask": [True, True, True, True, True, True, False],
        },
        "num_transitions": 2135463,
        "num_trajectories": 60064,
    }
}
