"""The cloud container's helpers (tt3d/cloud.py) against numpy's own definitions."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from tt3d.cloud import where_valid


@settings(max_examples=60, deadline=None)
@given(st.lists(st.integers(0, 5), min_size=1, max_size=3), st.integers(0, 2),
       st.integers(0, 2**32 - 1))
def test_where_valid_is_numpys_boolean_index(shape, tail, seed):
    rng = np.random.default_rng(seed)
    shape = tuple(shape)
    a = rng.normal(size=shape + (3,) * tail)
    a[rng.random(a.shape) < 0.1] = np.nan
    valid = rng.random(shape) < 0.6
    got = where_valid(a, valid)
    want = a[valid]
    assert got.shape == want.shape and got.dtype == want.dtype
    assert np.array_equal(got, want, equal_nan=True)
    strided = a[..., ::-1] if tail else a[::-1]  # not contiguous: reshape copies it
    assert np.array_equal(where_valid(strided, valid), strided[valid], equal_nan=True)
