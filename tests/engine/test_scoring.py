from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from etts.engine.scoring import NORMALIZERS, minmax, normalize, rank, sigmoid, softmax

arrays = st.lists(st.floats(-50, 50), min_size=1, max_size=20).map(np.array)


@given(arrays)
def test_normalizers_are_monotone_and_bounded(x):
    for name in NORMALIZERS:
        y = normalize(name, x)
        assert y.shape == x.shape and np.all(y >= 0) and np.all(y <= 1 + 1e-12)
        order = np.argsort(x, kind="stable")
        assert np.all(np.diff(y[order]) >= -1e-12), name


def test_normalizer_values():
    np.testing.assert_allclose(sigmoid(np.array([0.0, 800.0, -800.0])), [0.5, 1.0, 0.0])
    np.testing.assert_allclose(softmax(np.array([0.0, 0.0])), [0.5, 0.5])
    np.testing.assert_allclose(minmax(np.array([1.0, 3.0, 2.0])), [0.0, 1.0, 0.5])
    np.testing.assert_allclose(minmax(np.array([2.0, 2.0])), [1.0, 1.0])
    np.testing.assert_allclose(rank(np.array([10.0, 30.0, 20.0, 20.0])), [0.0, 1.0, 0.5, 0.5])


def test_unknown_normalizer_lists_allowed():
    with pytest.raises(ValueError, match="allowed: sigmoid, softmax, minmax, rank"):
        normalize("zscore", np.zeros(2))


failing = st.lists(st.one_of(st.floats(-50, 50), st.just(-np.inf)), min_size=1, max_size=20).map(np.array)


@given(failing)
def test_a_failed_score_maps_to_zero_and_leaves_the_rest_of_the_batch_alone(x):
    """A failed action score (-inf) is 0 under every normaliser; the others are normalised as if
    it were not in the batch (one failure never turns a batch into NaN)."""
    ok = np.isfinite(x)
    for name in NORMALIZERS:
        y = normalize(name, x)
        assert np.all(np.isfinite(y)) and np.all(y[~ok] == 0.0), name
        if ok.any() and name != "sigmoid":
            np.testing.assert_allclose(y[ok], normalize(name, x[ok]), err_msg=name)


def test_minmax_batch_with_one_failure_keeps_its_best():
    np.testing.assert_allclose(minmax(np.array([1.0, -np.inf, 3.0, 2.0])), [0.0, 0.0, 1.0, 0.5])
    np.testing.assert_allclose(minmax(np.array([-np.inf, -np.inf])), [0.0, 0.0])
    np.testing.assert_allclose(softmax(np.array([-np.inf, 0.0, 0.0])), [0.0, 0.5, 0.5])
    np.testing.assert_allclose(rank(np.array([-np.inf, -np.inf, 5.0])), [0.0, 0.0, 1.0])
