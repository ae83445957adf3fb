"""The ground's up direction (tt3d.engine.ground): the plane that carries the scene."""

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from tt3d.engine.ground import estimate_up


def test_an_indoor_camera_finds_the_table_it_stands_on_not_a_plane_through_the_walls():
    """A camera 10 cm above a table (camera frame: up is -y), looking at two walls that
    hold 85 % of the points, as the Azure Kinect frame: the up found is the table's within
    2 degrees (before: a plane through the walls' feet, 20-30 degrees off)."""
    rng = np.random.default_rng(3)
    n_t, n_w = 3000, 17000
    z = 0.2 + 1.3 * rng.uniform(0, 1, n_t) ** 2  # grazing: dense near the camera
    table = np.c_[rng.uniform(-0.6, 0.6, n_t) * z, np.full(n_t, 0.1), z]
    table[:, 1] += 0.002 * rng.normal(size=n_t)
    back = np.c_[rng.uniform(-1.5, 1.5, n_w // 2), rng.uniform(-1.6, 0.1, n_w // 2),
                 np.full(n_w // 2, 1.6)]
    side = np.c_[np.full(n_w // 2, 0.7), rng.uniform(-1.6, 0.1, n_w // 2),
                 rng.uniform(0.3, 1.6, n_w // 2)]
    pts = np.concatenate([table, back, side])
    a = math.radians(8.0)  # the camera rolled 8 degrees
    roll = np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])
    up, how = estimate_up(pts @ roll.T, np.zeros(3))
    angle = math.degrees(math.acos(min(1.0, up @ (roll @ np.array([0, -1.0, 0])))))
    assert angle < 2.0, (angle, how)


def test_the_coordinate_order_is_lexsorts_with_and_without_ties():
    """The points in the order given equal them in np.lexsort's, value for value (only
    identical points may change places), and the order is a permutation."""
    from tt3d.engine.ground import _coordinate_order

    rng = np.random.default_rng(5)
    for trial in range(200):
        n = int(rng.integers(1, 300))
        scale = rng.choice([1.0, 3.0, 100.0])
        pts = np.round(rng.normal(size=(n, 3)) * scale) / rng.choice([1.0, 2.0, 10.0])
        want = np.lexsort((pts[:, 2], pts[:, 1], pts[:, 0]))
        got = _coordinate_order(pts)
        assert np.array_equal(np.sort(got), np.arange(n)), trial
        assert np.array_equal(pts[got], pts[want]), trial


@settings(max_examples=30, deadline=None)
@given(p=st.integers(1, 300), h=st.integers(1, 40), seed=st.integers(0, 2**31),
       tol=st.floats(0.0, 2.0), threads=st.sampled_from([1, 2]))
def test_plane_counts_are_numpys_counts(p, h, seed, tol, threads):
    """The fused kernel against the plain numpy of its definition, on heights with ties
    at +-tol: coordinates and normals on a lattice of quarter steps, so that every height
    is exact whatever the order of its sums."""
    from tt3d.engine.ground import plane_counts
    from tt3d.engine.threads import engine_threads

    rng = np.random.default_rng(seed)
    probe = np.round(rng.normal(size=(p, 3)) * 4) / 4
    normals = np.round(rng.normal(size=(h, 3)) * 4) / 4  # not unit: the counts don't care
    offset = np.round(rng.normal(size=h) * 4) / 4
    with engine_threads(threads):
        inside, below = plane_counts(probe, normals, offset, tol)
    height = probe @ normals.T - offset
    np.testing.assert_array_equal(inside, (np.abs(height) < tol).sum(axis=0))
    np.testing.assert_array_equal(below, (height < -tol).sum(axis=0))


def test_the_refit_inliers_and_their_moments_are_numpys():
    """``_inlier_moments`` (one compiled pass for the refits) against plain numpy: the
    points within tol of the plane, their mean and np.cov; and its compiled code equals
    its Python code bit for bit."""
    from tt3d.engine.ground import _inlier_moments

    rng = np.random.default_rng(11)
    pts = np.c_[rng.uniform(-3, 3, (4000, 2)), 0.05 * rng.normal(size=4000)]
    pts[::7, 2] += rng.uniform(0.2, 1.0, len(pts[::7]))  # clutter off the plane
    up = np.array([0.02, -0.03, 1.0]) / np.linalg.norm([0.02, -0.03, 1.0])
    inside, centre, cov = _inlier_moments(pts, up, 0.01, 0.08)
    h = (pts[:, 0] * up[0] + pts[:, 1] * up[1]) + pts[:, 2] * up[2] - 0.01
    np.testing.assert_array_equal(inside, np.abs(h) < 0.08)
    assert 2000 < inside.sum() < len(pts)
    np.testing.assert_allclose(centre, pts[inside].mean(axis=0), rtol=0, atol=1e-12)
    np.testing.assert_allclose(cov, np.cov(pts[inside].T), rtol=0, atol=1e-12)
    for a, b in zip((inside, centre, cov), _inlier_moments.py_func(pts, up, 0.01, 0.08)):
        np.testing.assert_array_equal(a, b)


def test_the_refits_heights_are_the_inliers_distances_to_the_plane():
    """``_abs_heights`` against numpy: the inliers' |height|, in their order (to 1e-15:
    numpy's product may fuse its multiply-adds); compiled = Python code."""
    from tt3d.engine.ground import _abs_heights

    rng = np.random.default_rng(5)
    pts = rng.normal(size=(3000, 3))
    up = np.array([0.1, -0.2, 0.97]) / np.linalg.norm([0.1, -0.2, 0.97])
    inside = rng.random(3000) < 0.6
    got = _abs_heights(pts, inside, up, 0.3)
    np.testing.assert_allclose(got, np.abs(pts[inside] @ up - 0.3), rtol=0, atol=1e-15)
    np.testing.assert_array_equal(got, _abs_heights.py_func(pts, inside, up, 0.3))
    assert _abs_heights(pts, np.zeros(3000, bool), up, 0.3).shape == (0,)


def test_the_local_planes_neighbours_are_the_nearest_points_ties_to_the_lower_index():
    """``nearest_in_x_order`` against a stable argsort of all distances (ties to the lower
    index), on continuous points and on a lattice full of ties; compiled = Python code."""
    import pytest

    from tt3d.engine.ground import _coordinate_order, _nearest_rows, nearest_in_x_order

    rng = np.random.default_rng(4)
    for pts in (rng.normal(size=(500, 3)),
                np.round(rng.uniform(0, 1, (500, 3)) * 5) / 5):  # 6^3 lattice: ties
        pts = pts[_coordinate_order(pts)]
        seeds = rng.integers(0, len(pts), 40)
        got = nearest_in_x_order(pts, seeds, 24)
        for s, row in zip(seeds, got):
            d = (((pts[:, 0] - pts[s, 0]) ** 2 + (pts[:, 1] - pts[s, 1]) ** 2)
                 + (pts[:, 2] - pts[s, 2]) ** 2)
            np.testing.assert_array_equal(row, np.argsort(d, kind="stable")[:24])
        slow = np.empty_like(got)
        _nearest_rows.py_func(0, len(seeds), pts, seeds, slow)
        np.testing.assert_array_equal(got, slow)
    with pytest.raises(ValueError, match="sorted by x"):
        nearest_in_x_order(np.array([[1.0, 0, 0], [0.0, 0, 0]]), np.array([0]), 1)


def test_the_local_planes_moments_are_numpys_mean_and_scatter():
    """``_local_moments``: each seed's neighbours' mean and scatter matrix about it, as
    numpy's mean and einsum give them (to 1e-12), symmetric; compiled = Python code."""
    from tt3d.engine.ground import _local_moments

    rng = np.random.default_rng(8)
    pts = rng.normal(size=(500, 3)) * [2.0, 1.0, 0.1]
    idx = rng.integers(0, 500, (40, 24))
    centres, scatter = _local_moments(pts, idx)
    local = pts[idx]
    np.testing.assert_allclose(centres, local.mean(axis=1), rtol=0, atol=1e-12)
    d = local - local.mean(axis=1)[:, None]
    np.testing.assert_allclose(scatter, np.einsum("hki,hkj->hij", d, d), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(scatter, np.swapaxes(scatter, 1, 2))
    for a, b in zip((centres, scatter), _local_moments.py_func(pts, idx)):
        np.testing.assert_array_equal(a, b)


def test_whether_the_median_is_above_a_level_is_numpys_answer():
    """``median_above`` against ``np.median(v) > level``: odd and even lengths, ties at
    the level, the two middle values straddling it."""
    from tt3d.engine.ground import median_above

    rng = np.random.default_rng(10)
    for _ in range(3000):
        n = int(rng.integers(1, 12))
        v = np.round(rng.uniform(0, 1, n) * 4) / 4  # quarter steps: ties at 0.5
        for level in (0.5, 0.25, 0.6):
            assert median_above(v, level) == (np.median(v) > level), (v, level)
    assert median_above(np.array([0.5, 0.75]), 0.6) == (np.median([0.5, 0.75]) > 0.6)
