import numpy as np
import pytest

from etts.data.pairs import (
    PreferenceData,
    candidates_around,
    load_preferences,
    make_pairs,
    normalized_rmse,
    synthesize_preferences,
)

LOW, HIGH = np.array([-1.0, 0.0]), np.array([1.0, 4.0])


def test_normalized_rmse():
    e = normalized_rmse(np.array([[0.0, 2.0], [1.0, 2.0], [1.0, 4.0]]), np.array([0.0, 2.0]), LOW, HIGH)
    np.testing.assert_allclose(e, [0.0, np.sqrt(0.25 / 2), np.sqrt((0.25 + 0.25) / 2)])


def test_candidates_respect_bounds_and_seed():
    a = candidates_around(np.array([0.9, 3.9]), 50, np.random.default_rng(0), LOW, HIGH)
    assert a.shape == (50, 2) and np.all(a >= LOW) and np.all(a <= HIGH)
    np.testing.assert_array_equal(a, candidates_around(np.array([0.9, 3.9]), 50, np.random.default_rng(0), LOW, HIGH))


def test_pairs_prefer_lower_error_with_a_gap():
    errors = np.array([0.5, 0.1, 0.3, 0.305])
    pairs = make_pairs(errors, np.random.default_rng(0), min_gap=0.01, max_pairs=100)
    assert len(pairs) == 5  # 6 pairs minus the one closer than the gap
    assert np.all(errors[pairs[:, 0]] < errors[pairs[:, 1]])
    assert len(make_pairs(errors, np.random.default_rng(0), max_pairs=2)) == 2


def _data(seed=0, s=6):
    rng = np.random.default_rng(seed)
    imgs = rng.integers(0, 256, (s, 16, 16, 3), dtype=np.uint8)
    return synthesize_preferences(imgs, np.array(["a", "b"] * (s // 2)), rng.uniform(LOW, HIGH, (s, 2)), rng, LOW, HIGH, 5)


def test_synthesis_is_seeded_and_consistent():
    d = _data()
    assert d.candidates.shape == (6, 5, 2) and d.errors.shape == (6, 5) and d.pairs.shape[1] == 3
    s, w, lo = d.pairs.T
    assert np.all(d.errors[s, w] < d.errors[s, lo])
    np.testing.assert_array_equal(d.pairs, _data().pairs)


def test_custom_sampler_is_used():
    calls = []

    def sampler(i, n, rng):
        calls.append(i)
        return np.tile([0.0, 2.0], (n, 1)) + rng.normal(size=(n, 2)) * 0.1

    rng = np.random.default_rng(0)
    d = synthesize_preferences(np.zeros((2, 4, 4, 3), np.uint8), np.array(["a", "b"]), np.zeros((2, 2)), rng, LOW, HIGH, 4, sampler)
    assert calls == [0, 1] and np.allclose(d.candidates[..., 1], 2.0, atol=0.5)


def test_save_load_and_demo_files(tmp_path):
    d = _data()
    back = PreferenceData.load(d.save(tmp_path / "prefs.npz"))
    np.testing.assert_array_equal(back.pairs, d.pairs)
    assert list(back.instructions) == list(d.instructions)
    demo = tmp_path / "demo.npz"
    np.savez(demo, images=d.images, instructions=d.instructions, actions=d.experts)
    syn = load_preferences(demo, np.random.default_rng(0), LOW, HIGH, n_candidates=4)
    assert syn.candidates.shape == (6, 4, 2) and len(syn.pairs) > 0
    np.savez(tmp_path / "bad.npz", images=d.images)
    with pytest.raises(ValueError, match="missing"):
        load_preferences(tmp_path / "bad.npz", np.random.default_rng(0))


def test_split_holds_out_whole_observations():
    d = _data(s=10)
    tr, va = d.split(0.3, np.random.default_rng(0))
    assert len(tr) + len(va) == len(d.pairs) and len(va) > 0
    assert not set(d.pairs[tr, 0]) & set(d.pairs[va, 0])


def _prefs(n: int, episodes: list[int], seed: int) -> PreferenceData:
    rng = np.random.default_rng(seed)
    return PreferenceData(
        images=rng.integers(0, 256, (n, 8, 8, 3), dtype=np.uint8), instructions=np.array(["x"] * n),
        experts=rng.uniform(-1, 1, (n, 3)), candidates=rng.uniform(-1, 1, (n, 4, 3)), errors=rng.uniform(0, 1, (n, 4)),
        pairs=np.array([[i, 0, 1] for i in range(n)]), low=-np.ones(3), high=np.ones(3), episodes=np.array(episodes),
    )


def test_concat_offsets_pair_indices_and_keeps_episodes_apart():
    a, b = _prefs(3, [5, 5, 9], 0), _prefs(2, [5, 7], 1)
    c = PreferenceData.concat([a, b])
    assert len(c.images) == 5 and c.pairs[:, 0].tolist() == [0, 1, 2, 3, 4]
    np.testing.assert_array_equal(c.candidates[3], b.candidates[0])
    assert c.episodes.tolist() == [0, 0, 1, 2, 3]  # b's episode 5 is not a's episode 5
    b.sources = np.ones((2, 4), np.int64)
    mixed = PreferenceData.concat([a, b])  # a's unknown sources count as policy samples, as they do alone
    assert mixed.sources.tolist() == [[0] * 4] * 3 + [[1] * 4] * 2 and mixed.reasoning is None
    # the rest of the observation is kept only when every part has it
    b.wrist, b.states = np.ones((2, 4, 4, 3), np.uint8), np.ones((2, 8), np.float32)
    assert PreferenceData.concat([a, b]).wrist is None
    a.wrist, a.states = np.zeros((3, 4, 4, 3), np.uint8), np.zeros((3, 8), np.float32)
    both = PreferenceData.concat([a, b])
    assert both.wrist.shape == (5, 4, 4, 3) and both.states[3:].tolist() == [[1.0] * 8] * 2
    with pytest.raises(ValueError, match="no empty part"):
        PreferenceData.concat([])
    wide = _prefs(2, [0, 1], 2)
    wide.high = 2 * np.ones(3)
    with pytest.raises(ValueError, match="part 1: action bounds"):
        PreferenceData.concat([a, wide])


def test_subset_renumbers_pairs_and_keeps_every_per_sample_array():
    d = _prefs(5, [0, 0, 1, 2, 2], 3)
    d.sources = np.tile(np.array([0, 0, 1, 1]), (5, 1))
    d.wrist = np.arange(5 * 48, dtype=np.uint8).reshape(5, 4, 4, 3)
    d.pairs = np.array([[0, 0, 1], [2, 1, 3], [4, 0, 2], [4, 3, 1]])
    sub = d.subset(np.array([4, 2]))
    assert sub.pairs.tolist() == [[0, 1, 3], [1, 0, 2], [1, 3, 1]]  # samples 2 and 4 are now 0 and 1
    np.testing.assert_array_equal(sub.candidates, d.candidates[[2, 4]])
    np.testing.assert_array_equal(sub.wrist, d.wrist[[2, 4]])
    assert sub.episodes.tolist() == [1, 2] and sub.states is None and sub.reasoning is None


def test_pair_accuracy_counts_ties_half_and_reports_policy_pairs_apart():
    d = _prefs(2, [0, 1], 4)
    d.pairs = np.array([[0, 0, 1], [0, 2, 3], [1, 0, 2], [1, 1, 0]])
    scores = np.array([[2.0, 1.0, 0.0, 0.0], [0.0, 1.0, 0.5, 0.0]])  # right, tie, wrong, right
    assert d.pair_accuracy(scores) == (0.625, 0.625)  # no sources: every pair counts as a policy pair
    d.sources = np.tile(np.array([0, 0, 1, 1]), (2, 1))  # pairs 0 and 3 are between two policy samples
    assert d.pair_accuracy(scores) == (0.625, 1.0)
