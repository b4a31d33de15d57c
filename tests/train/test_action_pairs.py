import json

import numpy as np
import pytest

from etts.data.pairs import PreferenceData, load_preferences
from etts.data.steps import step_observation as observation
from etts.models.checkpoint import random_model, save_model
from etts.models.vocab import Vocab
from etts.policies.embedded import EmbeddedECoTConfig
from etts.train import action_pairs
from etts.train.action_pairs import EXPERT, POLICY, build_action_pairs, pick_states
from etts.train.action_verifier import TrainConfig, best_of_n, train_reward_model
from tests.models import synthetic

SAMPLES, NEAR = 6, 2


@pytest.fixture(scope="module")
def steps():
    return synthetic.steps(n=24, episodes=3)


@pytest.fixture(scope="module")
def policy(steps, tmp_path_factory):
    path = tmp_path_factory.mktemp("embedded") / "model"
    save_model(random_model(Vocab.from_labels(steps.labels), seed=1, **synthetic.SMALL), path)
    return EmbeddedECoTConfig(checkpoint=str(path)).build()


@pytest.fixture(scope="module")
def data(steps, policy):
    return build_action_pairs(steps, policy, np.random.default_rng(0), steps_per_episode=3, samples=SAMPLES,
                              expert_samples=NEAR, per_trace=2, max_pairs=100)


def test_states_are_spread_over_every_episode(steps):
    idx = pick_states(steps.episode, 3, np.random.default_rng(0))
    assert len(idx) == 9 and sorted(np.unique(steps.episode[idx])) == [0, 1, 2]
    for e in range(3):
        assert len(set(idx[steps.episode[idx] == e])) == 3
    obs = observation(steps, int(idx[4]))
    assert set(obs.images) == {"agentview", "wrist"} and obs.privileged == {}
    assert obs.step == idx[4] - np.flatnonzero(steps.episode == steps.episode[idx[4]])[0]


def test_errors_are_the_normalised_rmse_to_the_expert(data, steps):
    assert data.candidates.shape == (9, SAMPLES + NEAR, 7)
    span = data.high - data.low
    want = np.sqrt((((data.candidates - data.experts[:, None]) / span) ** 2).mean(-1))
    np.testing.assert_allclose(data.errors, want)
    np.testing.assert_array_equal(data.low, -np.ones(7))
    # the expert actions and images are the demo's at the chosen states
    rows = [int(np.flatnonzero((steps.agentview == im).all(axis=(1, 2, 3)))[0]) for im in data.images]
    np.testing.assert_allclose(data.experts, steps.actions[rows])
    np.testing.assert_array_equal(data.episodes, steps.episode[rows])


def test_candidates_are_policy_samples_then_near_expert(data):
    assert (data.sources[:, :SAMPLES] == POLICY).all() and (data.sources[:, SAMPLES:] == EXPERT).all()
    assert all(len(t) > 0 for t in data.reasoning[:, :SAMPLES].ravel())
    assert (data.reasoning[:, SAMPLES:] == "").all()
    # the whole observation is kept, so a verifier that reads the wrist image and proprio can be scored offline
    assert data.wrist.shape == data.images.shape and data.states.shape == (len(data.images), 8)
    # policy samples are not the expert (random model); near-expert ones are closer on average
    assert data.errors[:, SAMPLES:].mean() < data.errors[:, :SAMPLES].mean()
    assert len({tuple(np.round(c, 6)) for c in data.candidates[0, :SAMPLES]}) > 1


def test_pairs_put_the_lower_error_first(data):
    s, w, lo = data.pairs.T
    assert (data.errors[s, w] < data.errors[s, lo] - 0.01).all()
    assert set(s) == set(range(len(data.images)))


def test_file_roundtrips_through_load_preferences_and_splits_by_episode(data, tmp_path):
    path = data.save(tmp_path / "pairs.npz")
    back = load_preferences(path, np.random.default_rng(0))
    for k in PreferenceData.__dataclass_fields__:
        np.testing.assert_array_equal(getattr(back, k), getattr(data, k))
    tr, va = back.split(0.34, np.random.default_rng(0))
    held = set(back.episodes[back.pairs[va, 0]])
    assert len(held) == 1 and held.isdisjoint(back.episodes[back.pairs[tr, 0]])


def test_trains_by_observation_batches_and_reports_best_of_n(data):
    cfg = TrainConfig(backbone="tiny:32", epochs=1, lr=5e-3, finetune="full", batch_samples=3, val_fraction=0.0)
    net, res = train_reward_model(data, cfg)
    assert len(res.losses) == 3 and np.isfinite(res.losses).all()
    out = best_of_n(net, data, np.arange(len(data.images)), ns=(4,))
    assert out["n4_oracle"] <= out["n4_verifier"] and out["n4_oracle"] <= out["n4_random"]
    assert "n8_random" not in out  # only 6 policy samples per state


def test_cli_writes_a_preference_file(steps, policy, tmp_path, capsys, monkeypatch):
    monkeypatch.setattr("etts.data.steps.load_steps", lambda *a, **k: steps)
    ckpt = policy.config.checkpoint
    out = tmp_path / "p.npz"
    assert action_pairs.main(["--demos", "unused", "--policy", ckpt, "--out", str(out), "--steps-per-episode", "2",
                              "--samples", "4", "--expert-samples", "1"]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["states"] == 6 and summary["episodes"] == 3
    assert PreferenceData.load(out).candidates.shape == (6, 5, 7)


def test_observation_batches_score_each_candidate_as_scoring_does(data):
    from etts.train.action_verifier import pair_rewards
    from etts.verifiers.reward_net import RewardNet

    net = RewardNet.create("tiny:32", data.low, data.high).eval()
    idx = np.flatnonzero(np.isin(data.pairs[:, 0], [0, 1]))
    r, e = pair_rewards(net, data, idx)
    s, w, lo = data.pairs[idx].T
    scores = {k: net.score(data.images[k], str(data.instructions[k]), data.candidates[k]) for k in (0, 1)}
    want = np.stack([[scores[a][b], scores[a][c]] for a, b, c in zip(s, w, lo, strict=True)])
    np.testing.assert_allclose(r.detach().numpy(), want, atol=1e-4)
    np.testing.assert_allclose(e.numpy(), np.stack([data.errors[s, w], data.errors[s, lo]], 1))


@pytest.mark.sim
def test_rollout_pairs_grade_the_policys_own_states_against_the_expert():
    from etts.envs.libero import LiberoConfig
    from etts.envs.libero.labels import expert_now
    from etts.train.action_pairs import rollout_action_pairs

    env = LiberoConfig(suite="libero_object", init="random", max_steps=10).build()
    policy = EmbeddedECoTConfig(checkpoint="etts:weights/policy").build()
    try:
        data, stats = rollout_action_pairs(env, policy, ["libero_object/3"], 1, 5, np.random.default_rng(0), every=4,
                                           samples=4, expert_samples=2)
        first = env.reset("libero_object/3", 0, 5)
    finally:
        env.close()
    assert stats == {"episodes": 1, "successes": 0, "steps": 10}
    assert data.candidates.shape == (3, 6, 7) and data.images.shape == (3, 128, 128, 3)  # steps 0, 4, 8
    np.testing.assert_allclose(data.experts[0], expert_now(first)["action"])  # the label at the reset state
    np.testing.assert_array_equal(data.images[0], first.images["agentview"])
    np.testing.assert_array_equal(data.wrist[0], first.images["wrist"])
    np.testing.assert_allclose(data.states[0], np.asarray(first.state, np.float32)[:8])
    assert (data.sources[:, :4] == POLICY).all() and (data.sources[:, 4:] == EXPERT).all()
    w, lo = data.pairs[:, 1], data.pairs[:, 2]
    rows = data.pairs[:, 0]
    assert (data.errors[rows, w] < data.errors[rows, lo]).all()
    assert set(data.episodes.tolist()) == {3 * 10000}  # task index 3 of the suite, episode 0


@pytest.mark.parametrize(("extra", "message"), [
    (["--suite", "libero_10"], "one pick-and-place"),
    (["--suite", "libero_object", "--every", "0"], "at least 1"),
    (["--suite", "libero_object", "--tasks", "one,two"], "comma-separated task indices"),
])
def test_cli_refuses_closed_loop_runs_it_cannot_label(extra, message, tmp_path):
    out = tmp_path / "p.npz"
    with pytest.raises(SystemExit, match=message):
        action_pairs.main([*extra, "--policy", "etts:weights/policy", "--out", str(out)])
    assert not out.exists()
