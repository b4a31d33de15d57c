"""Fixtures: one tiny LLaVA checkpoint taught each family's answer, saved and loaded like a real one."""

from __future__ import annotations

import pytest

from etts.reasoning.ecot import ECOT
from etts.reasoning.er1 import ER1
from etts.reasoning.molmoact import MOLMOACT
from etts.reasoning.text import TEXT
from tests.policies import tiny
from tests.policies.common import (
    ECOT_ANSWER_TRACE,
    ER1_ANSWER,
    INSTRUCTION,
    MOLMO_TRACE,
    NORM_STATS,
    PLANNER_ANSWER,
    chat,
    ecot_answer,
    molmo_answer,
    observation,
)


@pytest.fixture(autouse=True, scope="session")
def one_torch_thread():
    """Tiny models run fastest single-threaded (and the CI machine's cores are shared)."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="session")
def image():
    return tiny.scene_image(size=256)  # 256-px: the model's point coordinates are its pixels


@pytest.fixture(scope="session")
def checkpoint(tmp_path_factory, image):
    """A saved tiny LLaVA taught the E-CoT, MolmoAct, Embodied-R1 and planner answers for INSTRUCTION."""
    prompts = {
        "ecot": "<image>" + ECOT.prompt(INSTRUCTION),
        "molmoact": MOLMOACT.prompt(INSTRUCTION),
        "er1": ER1.prompt(INSTRUCTION),
        "text": TEXT.prompt(INSTRUCTION),
    }
    corpus = [*prompts.values(), ECOT_ANSWER_TRACE, MOLMOACT.format({"points": MOLMO_TRACE}), ER1_ANSWER,
              PLANNER_ANSWER, "Based on this information, the action that the robot should take is ['', ''].",
              ECOT.feedback_prompt(INSTRUCTION, "", ""), MOLMOACT.feedback_prompt(INSTRUCTION, "", ""),
              ER1.feedback_prompt(INSTRUCTION, "", ""), TEXT.feedback_prompt(INSTRUCTION, "", "")]
    tok = tiny.char_tokenizer(corpus, extra_tokens=[f"<DEPTH_{k}>" for k in range(128)] + ["<DEPTH_START>", "<DEPTH_END>"])
    model, proc = tiny.tiny_llava(tok)
    pairs = [
        (prompts["ecot"], ecot_answer(tok)),
        (chat(proc, prompts["molmoact"]), molmo_answer(tok)),
        (chat(proc, prompts["er1"]), ER1_ANSWER),
        (chat(proc, prompts["text"]), PLANNER_ANSWER),
    ]
    loss = tiny.overfit(model, proc, pairs, image)
    assert loss < 0.05, loss
    return tiny.save(model, proc, tmp_path_factory.mktemp("tiny_vla"), NORM_STATS)


@pytest.fixture
def scene_obs(image):
    return observation(image)


