"""The fixture checkpoint itself: saved in the HF layout and answering each family's prompt."""

from __future__ import annotations

from etts.policies import _hf
from etts.reasoning.ecot import ECOT
from etts.reasoning.er1 import ER1
from etts.reasoning.molmoact import MOLMOACT
from etts.reasoning.text import TEXT
from tests.policies.common import (
    ER1_ANSWER,
    INSTRUCTION,
    NORM_STATS,
    PLANNER_ANSWER,
    chat,
    ecot_answer,
    molmo_answer,
)


def test_checkpoint_loads_like_a_real_one_and_answers(checkpoint, image):
    from PIL import Image

    model, proc = _hf.load_model(str(checkpoint), dtype="float32", device="cpu", trust_remote_code=False)
    assert type(model).__name__ == "LlavaForConditionalGeneration"
    assert _hf.load_norm_stats(model, None) == NORM_STATS
    tok = proc.tokenizer
    cases = [
        ("<image>" + ECOT.prompt(INSTRUCTION), ecot_answer(tok)),
        (chat(proc, MOLMOACT.prompt(INSTRUCTION)), molmo_answer(tok)),
        (chat(proc, ER1.prompt(INSTRUCTION)), ER1_ANSWER),
        (chat(proc, TEXT.prompt(INSTRUCTION)), PLANNER_ANSWER),
    ]
    for prompt, answer in cases:
        enc = proc(text=prompt, images=Image.fromarray(image), return_tensors="pt")
        [ids] = _hf.sample(model, enc, 1, temperature=0.0, max_new_tokens=200, batched=True)
        assert tok.decode(ids, skip_special_tokens=True) == answer
