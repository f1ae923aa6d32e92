"""The 3D scene (posforce.recording.world): strips converted at once are Rerun's own."""

from __future__ import annotations

import numpy as np
import rerun as rr
from hypothesis import given, settings
from hypothesis import strategies as st

from posforce.recording.world import strips_array


@settings(max_examples=30, deadline=None)
@given(m=st.integers(1, 6), lengths=st.lists(st.integers(1, 7), min_size=1, max_size=5),
       seed=st.integers(0, 2**31 - 1))
def test_strips_converted_at_once_equal_rerun_converting_them_one_by_one(m, lengths, seed):
    rng = np.random.default_rng(seed)
    groups = [rng.normal(size=(m, k, 3)) for k in lengths]
    one_by_one = [g[i] for i in range(m) for g in groups]
    assert strips_array(*groups).equals(rr.components.LineStrip3DBatch(one_by_one).pa_array)


def test_strips_of_a_different_order_are_not_equal():
    rng = np.random.default_rng(1)
    a, b = rng.normal(size=(2, 3, 3)), rng.normal(size=(2, 2, 3))
    swapped = [s for i in range(2) for s in (b[i], a[i])]
    assert not strips_array(a, b).equals(rr.components.LineStrip3DBatch(swapped).pa_array)
