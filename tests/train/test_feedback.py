import json

import numpy as np
import pytest

from etts.data import verifier_data as D
from etts.models.critique import critique
from etts.train import feedback as FB
from tests.models import synthetic

pytestmark = pytest.mark.usefixtures("torch_one_thread")


@pytest.fixture(scope="module")
def steps():
    return synthetic.steps(n=16, size=16, episodes=2)


CFG = FB.FBTrainConfig(hidden=32, layers=1, lr=1e-2, batch=2, max_steps=8, ckpt_every=100, max_new_tokens=12)


def test_judge_reads_the_stated_subtask_and_move():
    lab = {"subtask": "pick up the milk", "move": "move down"}
    wrong = critique(lab, {"subtask": "move to the basket", "move": "move left"})
    assert FB.judge(wrong, lab, wrong) == {"exact": True, "subtask": True, "move": True}
    right = critique(lab, lab)
    assert FB.judge(right, lab, wrong) == {"exact": False, "subtask": True, "move": True}
    swapped = critique({"subtask": "move to the basket", "move": "move down"}, lab)
    assert FB.judge(swapped, lab, wrong) == {"exact": False, "subtask": False, "move": True}
    assert FB.judge("", lab, wrong) == {"exact": False, "subtask": False, "move": False}


def test_plan_critiques_are_wanted_and_judged_where_the_trace_plans_another_task(steps):
    other = "move to the alphabet soup, pick up the alphabet soup, move to the butter"
    ex = [D.Example(3, D.to_reasoning({**steps.labels[3], "plan": other}), 0, "wrong_plan")]
    (plain,) = FB.requests(steps, ex, seed=0)
    (req,) = FB.requests(steps, ex, seed=0, plan=True)
    assert "plan" not in plain.target and req.target.startswith(f"The plan should be: {steps.labels[3]['plan']}; not: {other}.")
    lab = steps.labels[3]
    assert FB.judge(req.target, lab, req.target)["plan"] is True
    assert FB.judge(plain.target, lab, req.target) == {"exact": False, "subtask": True, "move": True, "plan": False}
    assert "plan" not in FB.judge(plain.target, lab, plain.target)  # no plan wanted: none judged
    held = FB.held_out_requests(steps, [*ex, D.Example(4, D.to_reasoning({**steps.labels[4], "move": "move up"}), 0, "wrong_move")],
                                seed=0, n=10, plan_only=True)
    assert [r.example.kind for r in held] == ["wrong_plan"]  # only the critiques that state the plan


def test_only_the_critique_and_end_token_are_supervised(steps):
    adv = FB.build_advisor(CFG)
    ex = [D.Example(3, D.to_reasoning({**steps.labels[3], "move": "move up"}), 0, "wrong_move")]
    (req,) = FB.requests(steps, ex, seed=0)
    assert "not move up" in req.target
    inputs = FB.lm_inputs(adv, steps, [req])
    tok = adv.backend.tokenizer
    kept = inputs["labels"][0][inputs["labels"][0] >= 0]
    assert tok.decode(kept) == req.target + "<|im_end|>"
    assert "Evaluation Score" in tok.decode(inputs["input_ids"][0][inputs["labels"][0] < 0])


def test_training_lowers_the_loss_and_the_saved_folder_answers_through_the_advisor_config(tmp_path, steps):
    from etts.config import parse_component
    from etts.train.tiny_vlm import save_fp16
    from etts.verifiers.base import AdvisorConfig

    ex = [D.Example(i, D.to_reasoning({**steps.labels[i], "move": "move up"}), 0, "wrong_move") for i in (2, 6)]
    reqs = FB.requests(steps, ex, seed=0)
    adv = FB.build_advisor(CFG)
    state = FB.train(adv, steps, reqs, CFG, out=tmp_path)
    assert state["losses"][-1] < state["losses"][0] - 0.5, state["losses"]
    assert json.loads((tmp_path / "ckpt" / "state.json").read_text())["step"] == CFG.max_steps

    save_fp16(adv.backend.model, adv.backend.processor, tmp_path / "model")
    cfg = parse_component(AdvisorConfig, {"type": "vlm", "max_new_tokens": 12, "temperature": 0.0, "backend": {
        "type": "transformers", "model": str(tmp_path / "model"), "device": "cpu", "share": False}}, "advisor")
    metrics = FB.evaluate(cfg.build(), steps, reqs)
    assert metrics["n"] == 2 and metrics["ms_per_call"] > 0
    assert isinstance(metrics["samples"][0]["generated"], str)
    assert np.isfinite(metrics["exact"])
