import numpy as np
import pytest
import torch

from etts.data.steps import split_episodes
from etts.models.checkpoint import is_model_folder, load_model, random_model, save_model
from etts.models.images import downsample
from etts.models.vocab import UNK, Vocab, encode_labels, render_fields
from etts.reasoning.ecot import ECOT
from etts.train.policy import Batches, evaluate, losses, soft_ce
from tests.models import synthetic

pytestmark = pytest.mark.usefixtures("torch_one_thread")


def _model(seed=0):
    s = synthetic.steps()
    return s, random_model(Vocab.from_labels(s.labels), seed=seed, **synthetic.SMALL)


def test_vocab_round_trips_labels_to_ecot_text():
    s = synthetic.steps()
    vocab = Vocab.from_labels(s.labels)
    assert vocab.fields["move"][0] == UNK and set(synthetic.MOVES) <= set(vocab.fields["move"])
    lab = encode_labels(s.labels[:2], vocab, 5, 256, 64)
    row = {k: lab[k][1].tolist() for k in ("plan", "subtask", "subtask_reasoning", "move", "points", "boxes")}
    row["box_present"] = lab["box_present"][1].astype(int).tolist()
    fields = render_fields(row, synthetic.INSTRUCTION, vocab, 256, 64)
    parsed = ECOT.parse(ECOT.format(fields))
    assert parsed.complete, parsed.missing
    assert parsed.fields["subtask"] == s.labels[1]["subtask"] and parsed.fields["move"] == s.labels[1]["move"]
    assert set(parsed.fields["boxes"]) == set(s.labels[1]["boxes"])
    # binned coordinates come back within one bin (4 px) of the label
    assert np.abs(np.array(parsed.fields["points"]) - np.array(s.labels[1]["points"])).max() <= 4
    assert vocab.index("move", "fly away") == 0


def test_downsample_block_average_and_episode_split():
    img = np.arange(4 * 4 * 3, dtype=np.uint8).reshape(1, 4, 4, 3)
    assert downsample(img, 2)[0, 0, 0, 0] == round(img[0, :2, :2, 0].mean())
    rgb = np.random.default_rng(0).integers(0, 256, size=(3, 24, 24, 3), dtype=np.uint8)[:, ::-1]  # a flipped view
    for size in (12, 8, 6, 1):  # the same pixels as rounding the float block mean (half to even)
        f = 24 // size
        want = np.round(rgb.reshape(3, size, f, size, f, 3).mean(axis=(2, 4))).astype(np.uint8)
        assert np.array_equal(downsample(rgb, size), want), size
    s = synthetic.steps(episodes=4)
    tr, te = split_episodes(s, 0.25, np.random.default_rng(0))
    assert len(set(tr.episode) & set(te.episode)) == 0 and len(np.unique(te.episode)) == 1


def test_temperature_sampling_is_diverse_and_greedy_is_deterministic():
    s, m = _model()
    b = Batches(s, m.vocab, m.config).get(np.zeros(64, dtype=int), np.random.default_rng(0))
    h = m.encode(b["agentview"], b["wrist"], b["state"], b["instructions"], b["feedback"])
    g = torch.Generator().manual_seed(0)
    hot = m.sample_reasoning(h, 2.0, g)
    assert len(set(hot["move"].tolist())) > 1 and len({tuple(p) for p in hot["points"].tolist()}) > 1
    cold = m.sample_reasoning(h, 0.0, g)
    assert len(set(cold["move"].tolist())) == 1


def test_actions_depend_on_reasoning_after_training():
    s, m = _model()
    data = Batches(s, m.vocab, m.config)
    opt = torch.optim.Adam(m.parameters(), lr=3e-3)
    rng = np.random.default_rng(0)
    m.train()
    first = None
    for _ in range(60):
        loss = sum(losses(m, data.get(np.arange(len(s)), rng, p_feedback=0.3)).values())
        first = float(loss.detach()) if first is None else first
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert float(loss.detach()) < 0.7 * first
    ev = evaluate(m, data)
    # the actions are a function of the move label: label reasoning must beat shuffled reasoning clearly
    assert ev["mse_label_reasoning"] < 0.5 * ev["mse_shuffled_reasoning"]


def test_soft_ce_is_minimised_at_target():
    t = torch.tensor([5])
    good = torch.full((1, 16), -5.0)
    good[0, 5] = 5.0
    bad = torch.full((1, 16), -5.0)
    bad[0, 12] = 5.0
    assert soft_ce(good, t, 1.0) < soft_ce(bad, t, 1.0)


def test_checkpoint_round_trip(tmp_path):
    s, m = _model(seed=3)
    save_model(m, tmp_path / "model")
    assert is_model_folder(tmp_path / "model") and not is_model_folder(tmp_path)
    m2 = load_model(tmp_path / "model")
    for (k, a), (_, b) in zip(m.state_dict().items(), m2.state_dict().items(), strict=True):
        assert torch.equal(a, b), k
    assert m2.vocab == m.vocab and m2.config == m.config


def _train_args(out, **over):
    """A small `etts train policy` config (synthetic steps are monkeypatched in by the caller)."""
    from etts.train import policy as train_policy

    kw = dict(demos=["unused"], out=str(out), epochs=2, max_minutes=1e9, batch=16, lr=1e-3,
              image_size=16, channels=8, hidden=32, p_feedback=0.25, shift=1, held_out=0.25, eval_every=1,
              threads=1, seed=0, obs_bottleneck=128, export="", init="")
    return train_policy.PolicyTrainConfig(**{**kw, **over})


def test_train_resumes_from_checkpoint(tmp_path, monkeypatch):
    from etts.train import policy as train_policy

    s = synthetic.steps(n=40)
    monkeypatch.setattr(train_policy, "load_steps", lambda *a, **k: s)
    args = _train_args(tmp_path / "run")
    first = train_policy.train(args)
    assert first["epochs"] == 2 and (tmp_path / "run" / "model" / "model.safetensors").is_file()
    args.epochs = 3
    second = train_policy.train(args)
    state = torch.load(tmp_path / "run" / "trainer_state.pt", weights_only=False)
    assert second["epochs"] == 3 and [r["epoch"] for r in state["history"]] == [1, 2, 3]


def test_train_init_fine_tunes_a_checkpoint_and_rejects_labels_outside_its_vocabulary(tmp_path, monkeypatch):
    from etts.train import policy as train_policy

    s = synthetic.steps(n=40)
    init = random_model(Vocab.from_labels(s.labels), seed=5, image_size=16, channels=8, hidden=32)
    save_model(init, tmp_path / "init")
    sizes = []
    monkeypatch.setattr(train_policy, "load_steps", lambda *a, **k: sizes.append(k["image_size"]) or s)
    args = train_policy.PolicyTrainConfig(
        demos=["unused"], out=str(tmp_path / "ft"), epochs=1, max_minutes=1e9, batch=16, lr=0.0,
        image_size=64, channels=4, hidden=16, p_feedback=0.0, shift=0, held_out=0.25, eval_every=1,
        threads=1, seed=0, obs_bottleneck=128, export="", init=str(tmp_path / "init"),
    )
    train_policy.train(args)  # lr 0: the weights stay the checkpoint's; its sizes win over the flags
    tuned = load_model(tmp_path / "ft" / "model")
    assert sizes == [16] and tuned.config == init.config and tuned.vocab == init.vocab
    for (k, a), (_, b) in zip(init.state_dict().items(), tuned.state_dict().items(), strict=True):
        assert torch.allclose(a, b), k
    state = torch.load(tmp_path / "ft" / "trainer_state.pt", weights_only=False)
    assert state["init"] == str(tmp_path / "init")
    args.epochs = 2
    train_policy.train(args)  # resumed: the run's own image size again, not the flag's
    assert sizes == [16, 16] and torch.load(tmp_path / "ft" / "trainer_state.pt", weights_only=False)["epoch"] == 2
    args.epochs = 1

    narrow = Vocab.from_labels(s.labels)
    narrow.fields["subtask"] = narrow.fields["subtask"][:2]
    save_model(random_model(narrow, seed=5, image_size=16, channels=8, hidden=32), tmp_path / "narrow")
    args.out, args.init = str(tmp_path / "ft2"), str(tmp_path / "narrow")
    with pytest.raises(ValueError, match="vocabulary lacks.*subtask="):
        train_policy.train(args)
    args.out, args.init = str(tmp_path / "ft3"), str(tmp_path / "missing")
    with pytest.raises(FileNotFoundError, match="not a reasoning-VLA checkpoint"):
        train_policy.train(args)


def test_directive_drops_negated_clauses_so_bag_of_words_keeps_the_direction():
    from etts.models.critique import critique
    from etts.models.reasoning_vla import directive, hash_words

    a = critique({"subtask": "pick up the milk", "move": "move down"}, {"subtask": "move to the basket", "move": "move up"})
    b = critique({"subtask": "move to the basket", "move": "move up"}, {"subtask": "pick up the milk", "move": "move down"})
    assert "not move to the basket" in a and "not move up" in a
    assert directive(a) == "The subtask is wrong: the robot should pick up the milk. The gripper should move down."
    ids_a, ids_b = hash_words([directive(a)], 1024)[0], hash_words([directive(b)], 1024)[0]
    assert sorted(ids_a.tolist()) != sorted(ids_b.tolist())
    assert critique({"subtask": "x", "move": "y"}, {"subtask": "x", "move": "y"}) == "The robot should x. The gripper should y."


def test_instruction_film_changes_features_and_old_checkpoints_load_without_it(tmp_path):
    import json

    s, m = _model(seed=1)
    assert m.film is not None
    img = torch.from_numpy(s.agentview[:1])
    wr, st = torch.from_numpy(s.wrist[:1]), torch.from_numpy(s.state[:1])
    with torch.no_grad():
        h1 = m.encode(img, wr, st, ["pick up the milk"], [""])
        torch.nn.init.normal_(m.film.weight)
        h2 = m.encode(img, wr, st, ["pick up the milk"], [""])
    assert not torch.allclose(h1, h2)
    m.config.film = False
    from etts.models.reasoning_vla import ReasoningVLA

    old = ReasoningVLA(m.config, m.vocab)
    save_model(old, tmp_path / "old")
    meta = json.loads((tmp_path / "old" / "config.json").read_text())
    del meta["config"]["film"]  # written before the knob existed
    (tmp_path / "old" / "config.json").write_text(json.dumps(meta))
    assert load_model(tmp_path / "old").film is None


def test_sampled_subtasks_are_steps_of_the_sampled_plan():
    from etts.models.reasoning_vla import plan_subtask_mask

    s, m = _model(seed=2)
    mask = plan_subtask_mask(m.vocab)
    plans, subtasks = m.vocab.fields["plan"], m.vocab.fields["subtask"]
    for i in range(1, len(plans)):
        for j in range(1, len(subtasks)):
            assert bool(mask[i, j]) == (subtasks[j] == "done" or subtasks[j] in plans[i].split(", "))
    h = torch.randn(256, m.config.hidden) * 5
    r = m.sample_reasoning(h, 3.0, torch.Generator().manual_seed(0))  # hot: every allowed value
    assert bool(mask[r["plan"], r["subtask"]].all())


def test_half_precision_export_halves_the_file_and_loads_as_float32(tmp_path):
    s, m = _model(seed=5)
    full, half = save_model(m, tmp_path / "f"), save_model(m, tmp_path / "h", half=True)
    size = lambda d: (d / "model.safetensors").stat().st_size  # noqa: E731
    assert size(half) < 0.6 * size(full)
    m2 = load_model(half)
    for (k, a), (_, b) in zip(m.state_dict().items(), m2.state_dict().items(), strict=True):
        assert b.dtype == a.dtype and torch.allclose(a, b, atol=1e-2, rtol=1e-3), k


def test_fixed_fields_are_set_and_the_plan_is_drawn_among_plans_that_contain_the_subtask():
    plans = ["move to a, pick up a", "move to b, pick up b", "move to a, move to b"]
    fields = {"plan": [UNK, *plans], "subtask": [UNK, "move to a", "pick up a", "move to b", "pick up b", "open c"],
              "subtask_reasoning": [UNK, "r"], "move": [UNK, "move up", "move down"]}
    model = random_model(Vocab(fields=fields, objects=["a", "b"]), seed=3, **synthetic.SMALL)
    h = torch.randn(1, synthetic.SMALL["hidden"]).expand(64, -1)
    sub = fields["subtask"].index
    for temperature in (5.0, 0.0):
        g = torch.Generator().manual_seed(0)
        r = model.sample_reasoning(h, temperature, g, fixed={"subtask": sub("move to a"), "move": 2})
        assert set(r["subtask"].tolist()) == {sub("move to a")} and set(r["move"].tolist()) == {2}
        assert {fields["plan"][i] for i in r["plan"].tolist()} <= {plans[0], plans[2]}  # never plan 1, nor <unk>
    g = torch.Generator().manual_seed(0)
    hot = model.sample_reasoning(h, 5.0, g, fixed={"subtask": sub("move to a")})
    assert {fields["plan"][i] for i in hot["plan"].tolist()} == {plans[0], plans[2]}  # both still sampled
    assert len(set(hot["move"].tolist())) > 1  # an unfixed field after the fixed one stays sampled
    # a subtask no known plan contains: only the unknown plan allows it
    r = model.sample_reasoning(h, 5.0, torch.Generator().manual_seed(0), fixed={"subtask": sub("open c")})
    assert set(r["plan"].tolist()) == {0} and set(r["subtask"].tolist()) == {sub("open c")}


def test_an_action_head_that_reads_no_text_depends_on_the_instruction_only_through_the_trace(tmp_path):
    import json

    from etts.models.chunk_head import for_policy

    s = synthetic.steps()
    img, wr, st = torch.from_numpy(s.agentview[:1]), torch.from_numpy(s.wrist[:1]), torch.from_numpy(s.state[:1])
    for scope in ("reasoning", "plan"):
        m = random_model(Vocab.from_labels(s.labels), seed=2, text_scope=scope, **synthetic.SMALL).eval()
        assert m.feature_dim == 2 * m.config.hidden
        with torch.no_grad():
            ha = m.encode(img, wr, st, ["pick up the milk"], [""])
            hb = m.encode(img, wr, st, ["put the soup in the basket"], ["The robot should pick up the soup."])
            r = m.sample_reasoning(ha, 0.0, torch.Generator().manual_seed(0))
            assert ha.shape == (1, m.feature_dim)
            assert not torch.allclose(m.head("plan", ha, r), m.head("plan", hb, r))  # the plan reads the text
            torch.testing.assert_close(m.action_logits(ha, r), m.action_logits(hb, r))  # the action does not
            later = [torch.allclose(m.head(f, ha, r), m.head(f, hb, r)) for f in ("subtask", "move", "points", "boxes")]
        assert all(later) if scope == "plan" else not any(later)  # `plan`: nothing after the plan reads it
        save_model(m, tmp_path / scope)
        assert load_model(tmp_path / scope).config.text_scope == scope
        assert for_policy(m, 4, 16, 0) is not None  # a chunk head sizes its input from the features
    meta = json.loads((tmp_path / "reasoning" / "config.json").read_text())
    meta["config"]["action_reads_text"] = meta["config"].pop("text_scope") == "all"  # the knob's first form
    (tmp_path / "reasoning" / "config.json").write_text(json.dumps(meta))
    assert load_model(tmp_path / "reasoning").config.text_scope == "reasoning"


def test_the_trainer_builds_a_text_free_action_head_when_asked(tmp_path, monkeypatch):
    from etts.train import policy as train_policy

    s = synthetic.steps(n=24)
    monkeypatch.setattr(train_policy, "load_steps", lambda *a, **k: s)
    train_policy.train(_train_args(tmp_path / "run", epochs=1, obs_bottleneck=16, text_scope="plan"))
    assert load_model(tmp_path / "run" / "model").config.text_scope == "plan"
