"""Exactness on lattice data: coordinates that are integers times a scale (LAS files) or
heights rounded to centimetres put many points exactly on a ball's surface. The engine
centres the coordinates before building its tree; the centring must not move any point
across a surface, so ball membership and ``--method paper`` equal the definition computed
on the file's own coordinates."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests import bruteforce as bf
from tt3d.cloud import Cloud
from tt3d.engine import kdtree
from tt3d.engine.score import score_cloud
from tt3d.engine.whole import exact_centre
from tt3d.params import ScoreParams

#: (offset, scale): a UTM tile in a LAS file, a local map in cm, sensor frames in cm and mm
#: (coordinates near 0 span many binades: there plain mean centring rounds)
LATTICES = [((512345.67, 5401234.5, 123.4), 0.01), ((10.0, -20.0, 0.3), 0.01),
            ((-0.2, -0.2, 0.0), 0.01), ((0.0, 0.0, 0.0), 0.001)]


def lattice_cloud(seed: int, offset, scale: float, n: int = 500) -> np.ndarray:
    """(n, 3) points on a lattice: offset + integer * scale, as a LAS reader computes them;
    a gently rising ground with steps, so balls hold many equidistant neighbours."""
    rng = np.random.default_rng(seed)
    ij = rng.integers(0, 40, (n, 2))
    k = (ij[:, 0] // 8 + rng.integers(0, 2, n))  # a few cm of rise and steps
    ints = np.c_[ij, k]
    return np.asarray(offset, np.float64) + ints * scale


def ball_counts(pts: np.ndarray, r: float) -> np.ndarray:
    """Engine ball counts per point (input order) after the engine's own centring."""
    tree = kdtree.build_tree(pts - exact_centre(pts))
    ones = np.ones(len(pts))
    got = np.empty(len(pts), np.int64)
    got[tree.perm] = kdtree.ball_moments(tree, np.zeros((len(pts), 3)), ones, r).count
    return got


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("offset,scale", LATTICES)
def test_lattice_ball_membership_is_the_definition_on_file_coordinates(seed, offset, scale):
    pts = lattice_cloud(seed, offset, scale)
    for r in (2 * scale, 3 * scale, 5 * scale):  # radii that lattice distances hit exactly
        want = np.array([bf.in_ball(pts, i, r).sum() for i in range(len(pts))])
        np.testing.assert_array_equal(ball_counts(pts, r), want)


def test_mean_centring_would_break_ties():
    """The test above can fail: centring on the plain mean moves points across surfaces on
    these clouds (the bug this replaces)."""
    broken = 0
    for seed in range(6):
        pts = lattice_cloud(seed, *LATTICES[2])
        r = 3 * LATTICES[2][1]
        centred = pts - pts.mean(axis=0)
        want = [bf.in_ball(pts, i, r).sum() for i in range(len(pts))]
        got = [bf.in_ball(centred, i, r).sum() for i in range(len(pts))]
        broken += want != got
    assert broken >= 5


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("lattice", [0, 2])
def test_paper_method_on_a_lattice_matches_the_definition(seed, lattice):
    pts = lattice_cloud(seed, *LATTICES[lattice], n=350)
    origin = pts.mean(axis=0) + [0.0, 0.0, 2.0]
    radii = (0.05, 0.3)
    got = score_cloud(Cloud.from_xyz(pts, origin=origin),
                      ScoreParams(method="paper", radii=radii, threads=1))
    want, want_tau, _ = bf.score(pts, origin, radii)
    assert np.array_equal(np.isnan(got.score), np.isnan(want))
    np.testing.assert_allclose(got.tau, want_tau, rtol=0, atol=1e-9)
    np.testing.assert_allclose(got.score, want, rtol=0, atol=1e-9)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(*[st.floats(-1e7, 1e7, allow_nan=False)] * 3), min_size=2,
                max_size=40))
def test_centred_differences_equal_the_files_bit_for_bit(rows):
    pts = np.array(rows, np.float64)
    c = exact_centre(pts)
    centred = pts - c
    np.testing.assert_array_equal(centred + c, pts)  # nothing was rounded away
    d_file = pts[:, None, :] - pts[None, :, :]
    d_engine = centred[:, None, :] - centred[None, :, :]
    np.testing.assert_array_equal(d_engine, d_file)
