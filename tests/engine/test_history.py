from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from etts.engine.history import HistoryBuffer
from etts.types import JointPair, Reasoning
from tests.conftest import make_obs


@given(k=st.integers(0, 6), pushes=st.integers(0, 20))
def test_sliding_window(k, pushes):
    h = HistoryBuffer(k)
    for t in range(pushes):
        h.push(JointPair(Reasoning(f"r{t}"), np.zeros(2), 1, 0), make_obs(step=t), t)
        assert len(h) <= k
    assert [e.step for e in h.entries()] == list(range(max(0, pushes - k), pushes)) if k else h.entries() == ()


def test_negative_size_rejected():
    with pytest.raises(ValueError):
        HistoryBuffer(-1)
