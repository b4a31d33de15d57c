import json

import numpy as np
import pytest

from etts.data import verifier_data as D
from etts.train import reasoning_verifier as RV
from tests.models import synthetic

pytestmark = pytest.mark.usefixtures("torch_one_thread")


@pytest.fixture(scope="module")
def steps():
    return synthetic.steps(n=16, size=16, episodes=2)


def _toy(steps, idx):
    """Labels vs traces that state another, never-seen plan of action (separable from the text)."""
    out = []
    for i in idx:
        lab = steps.labels[i]
        bad = {**lab, "subtask": "open the drawer", "move": "stop", "move_reasoning": "The task is complete."}
        out += [D.Example(i, D.to_reasoning(lab), 1, "label"), D.Example(i, D.to_reasoning(bad), 0, "wrong_subtask")]
    return out


CFG = RV.RVTrainConfig(hidden=32, layers=1, history=1, lr=5e-3, batch=8, max_steps=12, ckpt_every=100)


def test_auroc_counts_ordered_pairs_and_ties():
    assert RV.auroc([0.9, 0.8, 0.1], [1, 1, 0]) == 1.0
    assert RV.auroc([0.1, 0.9], [1, 0]) == 0.0
    assert RV.auroc([0.5, 0.5], [1, 0]) == 0.5
    assert np.isnan(RV.auroc([0.5], [1]))


def test_training_on_a_separable_set_raises_auroc_and_the_saved_folder_scores_the_same(tmp_path, steps):
    from etts.config import parse_component
    from etts.verifiers.base import ReasoningVerifierConfig

    ex = _toy(steps, range(1, 16, 2))
    v = RV.build_verifier(CFG)
    before = RV.evaluate(v, steps, ex, CFG.history)
    state = RV.train(v, steps, ex, CFG, out=tmp_path)
    after = RV.evaluate(v, steps, ex, CFG.history)
    assert state["step"] == CFG.max_steps and np.mean(state["losses"][-3:]) < np.mean(state["losses"][:3])
    assert after["auroc"] > max(0.9, before["auroc"] + 0.2), (before["auroc"], after["auroc"])
    assert set(after["auroc_per_negative"]) == {"wrong_subtask"} and after["ms_per_trace"] > 0

    RV.save_fp16(v.backend.model, v.backend.processor, tmp_path / "model")
    cfg = parse_component(ReasoningVerifierConfig, {
        "type": "vlm", "prompt": "textual", "history": CFG.history, "history_images": False, "visual_prompt": True,
        "camera": "agentview", "backend": {"type": "transformers", "model": str(tmp_path / "model"), "device": "cpu",
                                           "share": False}}, "reasoning_verifier")
    loaded = cfg.build()
    i = ex[0].index
    args = (D.observation(steps, i), steps.instructions[i], [e.reasoning for e in ex[:2]], D.history(steps, i, 2))
    np.testing.assert_allclose(loaded.score(*args), v.score(*args), atol=0.02)


def _cache(tmp_path, steps):
    return D.save_steps_cache(steps, tmp_path / "steps.npz")


def test_cli_writes_summary_and_resumes(tmp_path, steps, capsys):
    cache = _cache(tmp_path, steps)
    out = tmp_path / "run"
    common = ["--demos", "unused", "--out", str(out), "--cache", str(cache), "--hidden", "32", "--layers", "1",
              "--history", "1", "--stride", "4", "--test-stride", "4", "--held-out", "0.5", "--batch", "4"]
    assert RV.main([*common, "--max-steps", "2"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["steps"] == 2 and 0 <= summary["held_out"]["auroc"] <= 1
    assert (out / "model" / "config.json").is_file() and (out / "examples_test.jsonl").is_file()
    assert RV.main([*common, "--max-steps", "3"]) == 0
    assert '"resumed_at_step": 2' in capsys.readouterr().out
    assert json.loads((out / "summary.json").read_text())["steps"] == 3
    from etts.train.command import load_config

    saved = load_config(RV.RVTrainConfig, out)  # the resolved config of the latest run, next to its model
    assert (saved.max_steps, saved.hidden, saved.held_out, saved.cache) == (3, 32, 0.5, str(cache))


def test_cli_init_fine_tunes_a_model_folder_and_a_resume_ignores_it(tmp_path, steps, capsys):
    import torch

    cache = _cache(tmp_path, steps)
    common = ["--demos", "unused", "--cache", str(cache), "--hidden", "32", "--layers", "1", "--history", "1",
              "--stride", "4", "--test-stride", "4", "--held-out", "0.5", "--batch", "4"]
    assert RV.main([*common, "--out", str(tmp_path / "a"), "--max-steps", "2"]) == 0
    init = tmp_path / "a" / "model"
    # a different hidden size on the command line: the init folder's architecture and tokenizer win
    assert RV.main([*common, "--out", str(tmp_path / "b"), "--init", str(init), "--hidden", "48", "--max-steps", "0"]) == 0
    a = RV.build_verifier(CFG, init).backend
    b = RV.build_verifier(CFG, tmp_path / "b" / "model").backend
    assert b.model.config.to_dict()["text_config"]["hidden_size"] == 32
    assert a.processor.tokenizer.get_vocab() == b.processor.tokenizer.get_vocab()
    for (name, pa), pb in zip(a.model.state_dict().items(), b.model.state_dict().values(), strict=True):
        torch.testing.assert_close(pa, pb, msg=name)
    assert RV.main([*common, "--out", str(tmp_path / "b"), "--init", str(tmp_path / "missing"), "--max-steps", "1"]) == 0
    assert '"resumed_at_step": 0' in capsys.readouterr().out  # its own checkpoint, not --init
    with pytest.raises(FileNotFoundError, match="not a model folder"):
        RV.main([*common, "--out", str(tmp_path / "c"), "--init", str(tmp_path / "missing")])


def test_the_language_model_loss_covers_only_the_judged_trace_of_sound_examples(steps):
    import torch

    from etts.backends.hf_forward import hidden_states_plain

    v = RV.build_verifier(CFG)
    ex = _toy(steps, [3, 5])
    encs = RV.encode(v, steps, ex, CFG.history)
    hidden, ids = hidden_states_plain(v.backend.model, encs, v.backend.pad_id)
    assert hidden.shape[:2] == ids.shape
    start, nxt = RV.trace_targets(encs, ids)
    for b, e in enumerate(encs):
        trace = len(e.ids) - e.spans[-1][1] - 1  # tokens after the last image, predicted from the one before
        assert int((nxt[b] != -100).sum()) == trace
        assert nxt[b][nxt[b] != -100].tolist() == e.ids[e.spans[-1][1] + 1 :]
    torch.manual_seed(0)
    base = RV.loss_on(v, steps, ex, CFG.history, 0.0)
    with_lm = RV.loss_on(v, steps, ex, CFG.history, 1.0)
    assert float(with_lm.detach()) > float(base.detach()) > 0
    only_bad = [e for e in ex if not e.label]
    assert torch.isfinite(RV.loss_on(v, steps, only_bad, CFG.history, 1.0))  # nothing to predict: no NaN


def test_a_fresh_verifier_tokenizer_is_trained_on_the_examples_prompts(steps):
    ex = _toy(steps, range(1, 16, 2))
    plain = RV.build_verifier(CFG)
    domain = RV.build_verifier(CFG, None, steps, ex)
    lens = [sum(len(e.ids) for e in RV.encode(v, steps, ex[:4], CFG.history)) for v in (plain, domain)]
    assert lens[1] < lens[0]


def test_evaluation_reports_auroc_among_the_policy_samples(steps):
    ex = _toy(steps, [3, 5, 7])
    kinds = {"label": "policy_pos", "wrong_subtask": "policy"}
    sampled = [D.Example(e.index, e.reasoning, e.label, kinds[e.kind]) for e in ex]
    m = RV.evaluate(RV.build_verifier(CFG), steps, ex + sampled, CFG.history)
    assert m["n_policy_samples"] == len(sampled) and 0 <= m["auroc_policy_samples"] <= 1
    only = RV.evaluate(RV.build_verifier(CFG), steps, sampled, CFG.history)
    assert only["auroc_policy_samples"] == only["auroc"]
    # policy samples heading for another object: counted, and ranked against those that are not
    stray = [D.Example(i, D.to_reasoning(D.wrong_object(dict(steps.labels[i]), np.random.default_rng(i), {})), 0, "policy")
             for i in (3, 5, 7)]
    m = RV.evaluate(RV.build_verifier(CFG), steps, sampled + stray, CFG.history)
    # (the toy negatives' subtask, "open the drawer", heads for an object the instruction lacks too)
    assert m["n_policy_wrong_object"] == only["n_policy_wrong_object"] + 3 and 0 <= m["auroc_policy_objects"] <= 1


def test_prepare_rewrites_training_and_held_out_instructions_from_their_own_splits(tmp_path, monkeypatch):
    """The verifier learns under the rewrites it may see (`rewrites`) and is scored under others
    (`test_rewrites`): what it knows of the rewrites and the policy does not."""
    import etts.data.rewrites as R

    steps = synthetic.steps(n=40, size=16, episodes=10)
    cache = D.save_steps_cache(steps, tmp_path / "steps.npz")
    tables = {"libero_goal:tune,train": {synthetic.INSTRUCTION: ["soup into the basket"]},
              "libero_goal:eval": {synthetic.INSTRUCTION: ["basket gets the soup"]}}
    monkeypatch.setattr(R, "rewrite_table", lambda spec: tables[spec])
    cfg = RV.RVTrainConfig(rewrites="libero_goal:tune,train", test_rewrites="libero_goal:eval", rewrite_share=1.0,
                           held_out=0.2, stride=4, test_stride=4, n_corrupt=1)
    train, test, train_ex, test_ex = RV.prepare("", "", tmp_path, cfg, str(cache))
    assert set(train.instructions) == {"soup into the basket"} and set(test.instructions) == {"basket gets the soup"}
    assert all(lab["task"] == "soup into the basket" for lab in train.labels)
    assert train_ex and all(train.labels[e.index]["task"] == "soup into the basket" for e in train_ex)
