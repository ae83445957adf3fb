"""Comparing a compiled kernel with its Python twin where a math-library call is involved.

Compiled code (numba, calling the C library's ``acos``, ``cos``, ...) and Python (numpy,
which on AVX-512 CPUs dispatches to its own SIMD kernels for the same functions) need not
round a transcendental function alike, and neither need two CPUs: they may differ in the last
bit or two. So a kernel is compared with its twin within a few units in the last place (ulp),
never more, while arithmetic alone (+, -, x, /, sqrt, floor: correctly rounded by IEEE 754)
stays bit for bit. Bit identity is for reruns and thread counts on one machine
(docs/reliability.md).
"""

import numpy as np

#: how many ulp a libm call may move a result by, as compared here: the two libraries'
#: ``acos``/``cos`` were seen 1 ulp apart (issue 40), and the few operations after the call
#: (a product with 180/pi, an addition) may each carry that on by one more
FEW_ULPS = 4


def assert_within_ulps(actual, desired, ulps: float = FEW_ULPS, scale=None):
    """Assert two float arrays are equal within ``ulps`` units in the last place: NaN where
    the other is NaN, and elsewhere ``|actual - desired| <= ulps x spacing(scale)``, where
    ``scale`` is each element's larger magnitude, or a given magnitude (a unit normal's
    component is measured against 1, its length: a component near 0 has no ulp of its own
    that a rounding of the vector could respect)."""
    actual, desired = np.asarray(actual, np.float64), np.asarray(desired, np.float64)
    assert actual.shape == desired.shape, (actual.shape, desired.shape)
    np.testing.assert_array_equal(np.isnan(actual), np.isnan(desired))
    both = ~np.isnan(actual)
    a, d = actual[both], desired[both]
    size = np.maximum(np.abs(a), np.abs(d)) if scale is None else np.full(a.shape, scale)
    off = np.abs(a - d) / np.spacing(size)
    assert off.size == 0 or off.max() <= ulps, (
        f"{int((off > ulps).sum())} of {off.size} values differ by more than {ulps} ulp "
        f"(at most {off.max():.1f})")
