"""The engine against its brute-force twin, and the laws the score must obey."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests import bruteforce as bf
from tests.scenes import box_on_ground, rough_ground
from tests.ulps import FEW_ULPS, assert_within_ulps
from tt3d.cloud import Cloud
from tt3d.engine import kdtree
from tt3d.engine.score import score_cloud
from tt3d.params import ScoreParams

ORIGIN = np.array([0.3, -0.2, 1.5])


@pytest.mark.parametrize("lattice", [False, True])
def test_tree_partitions_points_and_boxes_hold_them(lattice):
    pts = rough_ground(1000, seed=1)
    if lattice:  # many equal coordinates: the partition's ties
        pts = np.round(pts * 10) / 10
    tree = kdtree.build_tree(pts, leaf_size=8)
    assert sorted(tree.perm) == list(range(1000))
    assert np.array_equal(tree.points, pts[tree.perm])
    for node in range(len(tree.start)):
        p = tree.points[tree.start[node]:tree.end[node]]
        assert len(p) > 0
        lo, hi = tree.box[node, 0::2], tree.box[node, 1::2]
        assert (p.min(axis=0) == lo).all() and (p.max(axis=0) == hi).all()
        if tree.right[node] >= 0:
            a, b = tree.left[node], tree.right[node]
            assert tree.start[a] == tree.start[node] and tree.end[b] == tree.end[node]
            assert tree.end[a] == tree.start[b]
            dim = int(np.argmax(hi - lo))  # split on the widest axis, left below right
            assert (tree.points[tree.start[a]:tree.end[a], dim].max()
                    <= tree.points[tree.start[b]:tree.end[b], dim].min())
        else:
            assert len(p) <= 8


@pytest.mark.parametrize("radius", [0.05, 0.3, 1.0, 10.0])
def test_ball_moments_match_brute_force(radius):
    rng = np.random.default_rng(2)
    pts = rough_ground(600, seed=2)
    vals = rng.normal(size=(600, 3))
    w = (rng.uniform(size=600) > 0.2).astype(float)
    tree = kdtree.build_tree(pts)
    v, wt = vals[tree.perm], w[tree.perm]
    got = kdtree.ball_moments(tree, v, wt, radius)
    diag = kdtree.ball_moments(tree, v, wt, radius, full=False)
    assert np.array_equal(diag.comoment[:, [0, 3, 5]], got.comoment[:, [0, 3, 5]],
                          equal_nan=True)
    assert np.isnan(diag.comoment[:, [1, 2, 4]]).all()
    for k in range(600):
        mask = bf.in_ball(tree.points, k, radius) & (wt > 0)
        assert got.count[k] == mask.sum()
        if mask.sum():
            nb = v[mask]
            assert np.allclose(got.mean[k], nb.mean(axis=0), rtol=0, atol=1e-12)
            cov = np.cov(nb.T, bias=True).reshape(3, 3)
            assert np.allclose(got.comoment[k], cov[[0, 0, 0, 1, 1, 2], [0, 1, 2, 1, 2, 2]],
                               rtol=0, atol=1e-12)


@pytest.mark.parametrize("normals", ["scale", "base"])
@pytest.mark.parametrize("radii", [(0.15, 3.0), (0.3, 0.8), (0.1, 0.25)])
def test_score_matches_brute_force(normals, radii):
    pts, _ = box_on_ground(350, 150, seed=3)
    got = score_cloud(Cloud.from_xyz(pts, origin=ORIGIN),
                      ScoreParams(method="paper", radii=radii, normals=normals, normal_k=10))
    want, want_tau, want_n = bf.score(pts, ORIGIN, radii, normals, k=10)
    assert np.isfinite(want).mean() > 0.7
    assert np.array_equal(np.isnan(got.score), np.isnan(want))
    np.testing.assert_allclose(got.score, want, rtol=0, atol=1e-9)
    np.testing.assert_allclose(got.tau, want_tau, rtol=0, atol=1e-9)
    np.testing.assert_allclose(got.normals, want_n, rtol=0, atol=1e-9)


def test_base_normals_from_a_radius_match_brute_force():
    pts = rough_ground(300, seed=4)
    p = ScoreParams(method="paper", radii=(0.3, 2.0), normals="base", normal_radius=0.2)
    got = score_cloud(Cloud.from_xyz(pts, origin=ORIGIN), p)
    n = bf.radius_normals(pts, 0.2, ORIGIN)
    taus = [bf.ball_std(pts, n, r) for r in p.radii]
    want = np.abs(taus[0] - taus[1]).std(axis=1)
    np.testing.assert_allclose(got.score, want, rtol=0, atol=1e-9)


def test_radius_rule_uses_frame_size():
    frame = np.zeros((204, 204, 3))
    frame[..., 0] = np.linspace(-1, 1, 204)[None, :]
    frame[..., 1] = np.linspace(-1, 1, 204)[:, None]
    frame[..., 2] = 2.0
    frame[:10] = np.nan  # invalid pixels still count in m x n
    r = score_cloud(Cloud.from_xyz(frame), ScoreParams(method="slope", scales=(6, 12)))
    assert r.radii == pytest.approx((64 / 204, 4096 / 204), rel=1e-15)


def test_plane_scores_zero_everywhere():
    rng = np.random.default_rng(5)
    pts = np.c_[rng.uniform(-1, 1, (500, 2)), np.zeros(500)]
    for normals in ("scale", "base"):
        r = score_cloud(Cloud.from_xyz(pts, origin=[0, 0, 1]),
                        ScoreParams(method="slope", radii=(0.3, 5.0), normals=normals))
        assert np.isfinite(r.score).all()
        assert np.max(r.score) < 1e-12
        assert np.allclose(r.normals, [0, 0, 1], atol=1e-12)


def test_box_on_plane_is_flagged_at_the_box_not_the_open_ground():
    pts, is_box = box_on_ground(1500, 600, size=3.0, box=0.5, seed=6)
    r = score_cloud(Cloud.from_xyz(pts, origin=[0, -3, 2]),
                    ScoreParams(method="slope", radii=(0.2, 10.0), normals="scale"))
    far = np.max(np.abs(pts[:, :2]), axis=1) > 0.25 + 0.2 + 0.05  # ground beyond one radius
    obstacle = r.label == 1
    assert obstacle[is_box].mean() > 0.5
    assert obstacle[far & ~is_box].mean() < 0.05
    assert np.nanmedian(r.score[is_box]) > 5 * np.nanmedian(r.score[far])


def test_invalid_points_are_scored_nan_and_left_out():
    pts = rough_ground(300, seed=7)
    bad = pts.copy()
    bad[::7] = np.nan
    bad[3] = [np.inf, 0, 0]
    bad[[5, 6]] = 0.0  # two exactly at the sensor origin: zero range, empty beams
    keep = np.isfinite(bad).all(axis=1) & (bad != 0).any(axis=1)
    p = ScoreParams(method="slope", radii=(0.3, 2.0))
    full = score_cloud(Cloud.from_xyz(bad), p)
    sub = score_cloud(Cloud.from_xyz(bad[keep]), p)
    assert np.isnan(full.score[~keep]).all() and (full.label[~keep] == -1).all()
    np.testing.assert_allclose(full.score[keep], sub.score, rtol=0, atol=1e-12)


def test_organized_shape_is_kept():
    pts = rough_ground(12 * 15, seed=8).reshape(12, 15, 3)
    pts[0, 0] = np.nan
    r = score_cloud(Cloud.from_xyz(pts), ScoreParams(method="paper", radii=(0.4, 3.0)))
    assert r.score.shape == r.label.shape == (12, 15)
    assert r.normals.shape == (12, 15, 3) and r.tau.shape == (2, 12, 15, 3)
    assert np.isnan(r.score[0, 0]) and r.label[0, 0] == -1


@pytest.mark.parametrize("pts", [np.zeros((0, 3)), np.ones((1, 3)), np.ones((2, 3)),
                                 np.ones((50, 3)), np.c_[np.arange(50.0), np.zeros((50, 2))]])
def test_degenerate_clouds_give_nan_without_warnings(pts):
    r = score_cloud(Cloud.from_xyz(pts, origin=[0, 0, -1]),
                    ScoreParams(method="slope", radii=(0.5, 100.0)))
    assert r.score.shape == (len(pts),)
    assert np.isnan(r.score).all() and (r.label == -1).all()


def test_workers_give_bit_identical_results():
    pts, _ = box_on_ground(2000, 500, seed=9)
    c = Cloud.from_xyz(pts, origin=ORIGIN)
    a = score_cloud(c, ScoreParams(method="slope", radii=(0.2, 5.0), threads=1))
    b = score_cloud(c, ScoreParams(method="slope", radii=(0.2, 5.0), threads=2))
    assert np.array_equal(a.score, b.score, equal_nan=True)
    assert np.array_equal(a.tau, b.tau, equal_nan=True)


def test_input_cloud_is_not_modified():
    pts = rough_ground(200, seed=10)
    before = pts.copy()
    score_cloud(Cloud.from_xyz(pts), ScoreParams(method="slope", radii=(0.3, 2.0)))
    assert np.array_equal(pts, before)


_SETTINGS = settings(max_examples=15, deadline=None,
                     suppress_health_check=[HealthCheck.too_slow])


@_SETTINGS
@given(seed=st.integers(0, 2**32 - 1), normals=st.sampled_from(["scale", "base"]))
def test_point_order_does_not_matter(seed, normals):
    pts, _ = box_on_ground(250, 100, seed=seed % 1000)
    perm = np.random.default_rng(seed).permutation(len(pts))
    p = ScoreParams(method="slope", radii=(0.25, 4.0), normals=normals, normal_k=8)
    a = score_cloud(Cloud.from_xyz(pts, origin=ORIGIN), p)
    b = score_cloud(Cloud.from_xyz(pts[perm], origin=ORIGIN), p)
    np.testing.assert_allclose(a.score[perm], b.score, rtol=0, atol=1e-9)


@_SETTINGS
@given(seed=st.integers(0, 1000), offset=st.sampled_from([1e3, 1e6, -4e6]))
def test_translation_does_not_matter(seed, offset):
    pts, _ = box_on_ground(250, 100, seed=seed)
    shift = np.array([offset, -offset / 2, offset / 10])
    for method, tol in (("paper", 1e-6), ("slope", 1e-4)):  # slope: degrees
        p = ScoreParams(method=method, radii=(0.25, 4.0))
        a = score_cloud(Cloud.from_xyz(pts, origin=ORIGIN), p)
        b = score_cloud(Cloud.from_xyz(pts + shift, origin=ORIGIN + shift), p)
        np.testing.assert_allclose(a.score, b.score, rtol=0, atol=tol)


@pytest.mark.parametrize("shape", ["plane", "round", "line", "blob"])
def test_pca_normals_match_lapack(shape):
    """Closed form (well-separated eigenvalues) and Jacobi (close ones) against numpy's eigh."""
    from tt3d.engine.normals import normals_from_cov

    rng = np.random.default_rng(11)
    scale = {"plane": [1.0, 0.5, 0.01], "round": [1.0, 1.0, 0.99995], "line": [1.0, 0.0, 0.0],
             "blob": [1.0, 0.3, 0.2]}[shape]
    covs, want = [], []
    for _ in range(200):
        rot, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        c = rot @ np.diag(np.square(scale)) @ rot.T
        covs.append(c[[0, 0, 0, 1, 1, 2], [0, 1, 2, 1, 2, 2]])
        w, v = np.linalg.eigh(c)
        want.append(v[:, 0] if w[1] > 1e-12 * w[2] else np.full(3, np.nan))
    far = np.tile([[0.0], [0.0], [0.0]], (1, 200))
    got = normals_from_cov(np.array(covs), np.full(200, 10.0), far, np.array([5.0, 7, 9]),
                           3.0)
    want = np.array(want)
    if shape == "line":
        assert np.isnan(got).all()
        return
    sign = np.sign(np.einsum("ij,ij->i", got, want))
    tol = 1e-9 if shape == "round" else 1e-12  # Jacobi branch: gap 1e-4, ill-conditioned
    np.testing.assert_allclose(got * sign[:, None], want, rtol=0, atol=tol)
    assert (np.einsum("ij,j->i", got, [5.0, 7, 9]) > 0).all()  # toward the origin given


@pytest.mark.parametrize("shape", ["plane", "round", "line", "blob"])
def test_normals_and_slopes_are_lapacks_normal_and_the_smaller_angle_to_up(shape):
    """``normals_and_slopes``: the normals of ``normals_from_cov`` bit for bit, and the
    smaller angle to ``up`` of eigh's smallest eigenvectors of the two covariances,
    folded to 0..90 degrees; NaN only where neither has a normal; compiled = Python."""
    from tt3d.engine.normals import _normals_and_slopes, normals_and_slopes, normals_from_cov

    rng = np.random.default_rng(12)
    scale = {"plane": [1.0, 0.5, 0.01], "round": [1.0, 1.0, 0.99995], "line": [1.0, 0.0, 0.0],
             "blob": [1.0, 0.3, 0.2]}[shape]
    up = np.array([0.3, -0.2, 0.9]) / np.linalg.norm([0.3, -0.2, 0.9])

    def covariances(n):
        covs, angle = [], []
        for _ in range(n):
            rot, _ = np.linalg.qr(rng.normal(size=(3, 3)))
            c = rot @ np.diag(np.square(scale)) @ rot.T
            covs.append(c[[0, 0, 0, 1, 1, 2], [0, 1, 2, 1, 2, 2]])
            w, v = np.linalg.eigh(c)
            angle.append(np.degrees(np.arccos(min(abs(v[:, 0] @ up), 1.0)))
                         if w[1] > 1e-12 * w[2] else np.nan)
        return np.array(covs), np.array(angle)

    (cov, own), (wide_cov, wide) = covariances(300), covariances(300)
    count, wide_count = np.full(300, 10.0), np.full(300, 10.0)
    count[::7] = 2.0  # too few points: no normal of its own
    wide_count[::5] = 0.0
    own[::7] = np.nan
    wide[::5] = np.nan
    xyz = rng.normal(size=(3, 300))
    origin = np.array([5.0, 7, 9])
    normals, slope = normals_and_slopes(cov, count, xyz, origin, wide_cov, wide_count, up, 3.0)
    np.testing.assert_array_equal(normals, normals_from_cov(cov, count, xyz, origin, 3.0))
    want = np.fmin(own, wide)
    np.testing.assert_array_equal(np.isnan(slope), np.isnan(want))
    if shape == "line":
        assert np.isnan(slope).all()
        return
    tol = 1e-6 if shape == "round" else 1e-9  # degrees; Jacobi branch ill-conditioned
    np.testing.assert_allclose(slope, want, rtol=0, atol=tol)
    twin_n, twin_s = np.empty((300, 3)), np.empty(300)
    _normals_and_slopes.py_func(0, 2, cov, count, xyz, origin, wide_cov, wide_count, up, 3.0,
                                twin_n, twin_s)
    # compiled = Python within a few ulp, not bit for bit: the eigenvalues' acos and cos are
    # the C library's in the kernel and numpy's (SIMD on AVX-512) in its twin. An eigenvalue
    # moved by k ulp of the largest moves the normal by k ulp x largest / gap (the analytic
    # branch; Jacobi's is arithmetic alone), and the slope by that / sin(slope) radians.
    w = np.sort(np.square(scale))[::-1]
    cond = w[0] / (w[1] - w[2])  # the largest eigenvalue over the smallest two's gap
    normal_ulps = FEW_ULPS * cond
    assert_within_ulps(twin_n, normals, normal_ulps, scale=1.0)
    sin = np.sin(np.radians(np.nan_to_num(slope)))
    tol = (np.degrees(normal_ulps * np.spacing(1.0) / np.maximum(sin, 1e-3))
           + FEW_ULPS * np.spacing(np.abs(np.nan_to_num(slope))))
    np.testing.assert_array_equal(np.isnan(twin_s), np.isnan(slope))
    assert (np.abs(np.nan_to_num(twin_s - slope)) <= tol).all()


def test_assemble_places_values_given_in_another_order_where_rows_say():
    """``assemble`` with ``rows`` (the flat places of a permutation of the valid points)
    gives the result of the values in the valid points' own order."""
    from tt3d.engine.score import assemble
    from tt3d.engine.whole import WholeCloud

    rng = np.random.default_rng(3)
    valid = rng.random((9, 7)) < 0.7
    m = int(valid.sum())
    score, normals = rng.normal(size=m), rng.normal(size=(m, 3))
    part = {"slope_deg": rng.normal(size=m)}
    order = rng.permutation(m)
    whole = WholeCloud(np.zeros(3), valid.size)
    params = ScoreParams(method="terrain")
    plain = assemble(valid, params, whole, 0.1, score, normals, parts=part)
    moved = assemble(valid, params, whole, 0.1, score[order], normals[order],
                     parts={"slope_deg": part["slope_deg"][order]},
                     rows=np.flatnonzero(valid)[order])
    for a, b in ((plain.score, moved.score), (plain.label, moved.label),
                 (plain.normals, moved.normals), (plain.tau, moved.tau),
                 (plain.parts["slope_deg"], moved.parts["slope_deg"])):
        np.testing.assert_array_equal(a, b)
    assert np.isnan(moved.score[~valid]).all() and (moved.label[~valid] == -1).all()


@pytest.mark.parametrize("method", ["don", "slope", "unevenness"])
def test_other_methods_match_brute_force(method):
    pts, is_box = box_on_ground(350, 150, seed=12)
    radii = (0.2, 3.0)
    got = score_cloud(Cloud.from_xyz(pts, origin=ORIGIN),
                      ScoreParams(method=method, radii=radii, normal_k=10))
    if method == "unevenness":
        n = bf.knn_normals(pts, 10, ORIGIN)
        has = np.isfinite(n).all(axis=1)
        want = np.array([1 - np.linalg.norm(n[bf.in_ball(pts, i, radii[0]) & has].mean(axis=0))
                         for i in range(len(pts))])
    else:
        nf = bf.radius_normals(pts, radii[0], ORIGIN)
        nc = bf.radius_normals(pts, radii[1], ORIGIN)
        want = np.linalg.norm(nf - nc, axis=1) / 2
        if method == "slope":
            want = np.degrees(2 * np.arcsin(np.minimum(want, 1)))
    tol = 1e-7 if method == "slope" else 1e-9  # arcsin near 0 amplifies rounding
    np.testing.assert_allclose(got.score, want, rtol=0, atol=tol)
    assert np.nanmedian(got.score[is_box]) > 3 * np.nanmedian(got.score[~is_box])


def test_the_first_compile_is_told_and_a_cached_engine_is_not(tmp_path, monkeypatch):
    import importlib
    import sys

    from tt3d.engine import compiled

    (tmp_path / "fresh_kernel.py").write_text(
        "import numba\n\n@numba.njit(cache=True)\ndef twice(x):\n    return 2 * x\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    fresh = importlib.import_module("fresh_kernel")
    try:
        assert compiled.nothing_cached([fresh.twice])
        fresh.twice(2)  # compiled and cached now
        importlib.reload(fresh)
        assert not compiled.nothing_cached([fresh.twice])
    finally:
        sys.modules.pop("fresh_kernel", None)
    score_cloud(Cloud.from_xyz(rough_ground(300, seed=1)), ScoreParams())  # the engine's
    assert not compiled.nothing_cached(compiled.kernels())
