"""The terrain score's support (tt3d.engine.support): blended cubes against their
brute-force twin at every rung, the reach a tile's halo relies on, and compiled kernels
that equal their Python code."""

import numpy as np
import pytest

from tests import bruteforce as bf
from tests.scenes import box_on_ground, rough_ground
from tt3d.engine import cells, support


def _clouds():
    box, _ = box_on_ground(300, 150, seed=3)
    lattice = np.round(rough_ground(300, seed=4) * 50) / 50  # 2 cm lattice: ties
    blob = np.random.default_rng(5).normal(size=(400, 3)) * [0.3, 0.3, 0.05]
    return {"box": box, "lattice": lattice, "blob": blob}


def _rung_cubes(pts, r0, k, corner):
    """The engine's cubes of rung k, built as grown_support builds them."""
    cubes = cells.finest_cubes(pts, support.EDGE * r0 * support.GROWTH ** (k % 2), corner)
    for _ in range(k // 2):
        cubes = cells.coarser_cubes(cubes)
    return cubes


@pytest.mark.parametrize("name", ["box", "lattice", "blob"])
@pytest.mark.parametrize("k", [0, 1, 2, 5])
def test_blended_moments_match_the_definition(name, k):
    pts = _clouds()[name]
    corner = pts.min(axis=0)
    rows = np.arange(0, len(pts), 4)
    got = support.blended_moments(pts, rows, _rung_cubes(pts, 0.1, k, corner), corner)
    for t, i in enumerate(rows):
        w = bf.support_weights(pts, i, 0.1, k, corner)
        mean = (w[:, None] * pts).sum(axis=0) / w.sum()
        d = pts - mean
        cov = (w[:, None] * d).T @ d / w.sum()
        np.testing.assert_allclose(got[t, 0], w.sum(), rtol=1e-12, atol=0)
        np.testing.assert_allclose(got[t, 1:4], mean, rtol=0, atol=1e-9)
        np.testing.assert_allclose(got[t, 4:], cov[[0, 0, 0, 1, 1, 2], [0, 1, 2, 1, 2, 2]],
                                   rtol=0, atol=1e-9)


@pytest.mark.parametrize("k", [0, 3, 6])
def test_a_support_reaches_no_farther_than_the_tiles_halo_allows(k):
    """Every point with weight lies within 2 cube edges of the point along each axis, so
    within REACH_FACTOR x the rung's radius in 3D (tt3d.tiles.grid.reach); and the
    support always holds the point's own cube whole."""
    pts = _clouds()["blob"]
    corner = pts.min(axis=0)
    r = 0.1 * support.GROWTH ** k
    edge = bf.cube_keys(pts, 0.1, k, corner)[1]
    key = bf.cube_keys(pts, 0.1, k, corner)[0]
    for i in range(0, len(pts), 7):
        w = bf.support_weights(pts, i, 0.1, k, corner)
        d = np.abs(pts[w > 0] - pts[i])
        assert (d < 2 * edge).all()
        assert (np.linalg.norm(pts[w > 0] - pts[i], axis=1)
                < support.REACH_FACTOR * r * (1 + 1e-12)).all()
        own = (key == key[i]).all(axis=1)
        assert (w[own] == 1.0).all()


def test_a_point_moving_across_its_cube_shifts_weight_smoothly():
    """Between two neighbouring cubes the weights change continuously: a point just
    below a cube face and one just above it get supports that nearly agree."""
    rng = np.random.default_rng(2)
    pts = np.c_[rng.uniform(0, 1, (3000, 2)), 0.01 * rng.normal(size=3000)]
    corner = np.zeros(3) - 1e-3
    edge = 0.6 * 0.1
    face = corner[0] + 5 * edge
    probe = np.array([[face - 1e-7, 0.5, 0.0], [face + 1e-7, 0.5, 0.0]])
    both = np.concatenate([pts, probe])
    got = support.blended_moments(both, np.array([3000, 3001]),
                                  cells.finest_cubes(both, edge, corner), corner)
    np.testing.assert_allclose(got[0], got[1], rtol=1e-4, atol=1e-6)


def test_compiled_support_kernels_equal_their_python_code_bit_for_bit():
    pts = _clouds()["box"][:200]
    corner = pts.min(axis=0)
    cubes = _rung_cubes(pts, 0.1, 2, corner)
    rows = np.arange(len(pts))
    own = cubes.cube_of[rows]
    around = cells.neighbour_cubes(cubes, np.arange(len(cubes.flat)))
    outs = [np.empty((len(rows), 10)) for _ in range(2)]
    for kernel, out in zip((support._blend_rows, support._blend_rows.py_func), outs):
        kernel(0, len(rows), rows, pts, corner, cubes.edge, cubes.key, own, own, around,
               cubes.packed, out)
    np.testing.assert_array_equal(*outs)
    states = []
    for kernel in (support._climb, support._climb.py_func):
        level = np.where(np.arange(len(rows)) % 3 == 0, 1, -1)
        chosen, wider = support.Support.empty(len(rows)), support.Support.empty(len(rows))
        keep = np.empty(len(rows), np.bool_)
        kernel(0, len(rows), rows, outs[0], level, 2, 0.3, 10.0, 0.05, *chosen, *wider,
               keep)
        states.append((level, *chosen, *wider, keep))
    for a, b in zip(*states):
        np.testing.assert_array_equal(a, b)


def test_the_spread_test_by_bounds_answers_as_the_eigenvalues_do():
    """``_qualifying`` decides most supports from the trace and the 2 x 2 minors; on
    covariances of every shape, and with the middle eigenvalue within 1e-7 of the spread
    limit, its answer is the eigenvalues' (``eigenvalues3``), compiled and in Python."""
    from numba import njit

    from tt3d.engine.normals import eigenvalues3

    @njit
    def decide(packed, min_count, spread):
        out = np.empty(packed.shape[0], np.bool_)
        for i in range(packed.shape[0]):
            out[i] = support._qualifying(packed, i, min_count, spread)
        return out

    rng = np.random.default_rng(7)
    n = 6000
    big = rng.uniform(0.01, 4.0, n)
    ratio = np.where(np.arange(n) % 2 == 0, rng.uniform(0, 1, n),  # any shape
                     support.SPREAD * (1 + rng.uniform(-1e-7, 1e-7, n)))  # at the limit
    mid = ratio * big
    small = rng.uniform(0, 1, n) * mid
    packed = np.zeros((n, 10))
    packed[:, 0] = np.where(np.arange(n) % 7 == 0, 5.0, 20.0)  # some too light
    for i in range(n):
        rot, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        c = rot @ np.diag([small[i], mid[i], big[i]]) @ rot.T
        packed[i, 4:] = c[[0, 0, 0, 1, 1, 2], [0, 1, 2, 1, 2, 2]]
    packed[:3, 4:] = 0.0  # a support of coincident points
    want = np.empty(n, bool)
    for i in range(n):
        _, m, b = eigenvalues3(*packed[i, 4:])
        want[i] = packed[i, 0] >= 10 and b > 0 and m >= support.SPREAD * b
    got = decide(packed, 10.0, support.SPREAD)
    np.testing.assert_array_equal(got, want)
    assert 0.2 < want.mean() < 0.8
    py = np.array([support._qualifying.py_func(packed, i, 10.0, support.SPREAD)
                   for i in range(n)])
    np.testing.assert_array_equal(py, want)


def test_the_cubes_a_rung_uses_are_numpys_mask_and_ranks():
    rng = np.random.default_rng(9)
    for c, r in ((50, 200), (50, 3), (1, 4), (30, 0)):
        own = rng.integers(0, c, r)
        used = np.zeros(c, bool)
        used[own] = True
        for kernel in (support._used_cubes, support._used_cubes.py_func):
            need, slot = kernel(own, c)
            np.testing.assert_array_equal(need, np.flatnonzero(used))
            np.testing.assert_array_equal(slot, (np.cumsum(used) - 1)[own])
