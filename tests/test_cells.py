"""The support's grid cubes (tt3d.engine.cells) against plain numpy: the cubes and their
moments, the coarser grids merged from finer ones, the 27 neighbours of a cube."""

import numpy as np
import pytest

from tests import bruteforce as bf
from tests.scenes import box_on_ground, rough_ground
from tt3d.engine import cells, kdtree


def _clouds():
    box, _ = box_on_ground(300, 150, seed=3)
    lattice = np.round(rough_ground(300, seed=4) * 50) / 50  # 2 cm lattice: ties
    blob = np.random.default_rng(5).normal(size=(400, 3)) * [1.0, 1.0, 0.1]
    return {"box": box, "lattice": lattice, "blob": blob}


def _check_cubes(got: cells.Cubes, pts: np.ndarray, key: np.ndarray) -> None:
    """``got`` holds the cubes of the points grouped by ``key`` (N, 3), with their moments."""
    keys, cube = np.unique(key, axis=0, return_inverse=True)
    cube = cube.reshape(-1)
    assert len(got.packed) == len(keys)
    np.testing.assert_array_equal(got.key[got.cube_of], key)  # each point in its cube
    assert (np.diff(got.flat) > 0).all()  # sorted, one key a cube
    for c in range(len(keys)):
        members = pts[cube == c]
        mine = got.cube_of[cube == c][0]
        d = members - members.mean(axis=0)
        co = d.T @ d
        assert got.packed[mine, kdtree.COUNT] == len(members)
        np.testing.assert_allclose(got.packed[mine, kdtree.MEAN], members.mean(axis=0),
                                   rtol=0, atol=1e-12)
        np.testing.assert_allclose(got.packed[mine, kdtree.COMOMENT],
                                   co[[0, 0, 0, 1, 1, 2], [0, 1, 2, 1, 2, 2]],
                                   rtol=0, atol=1e-12)


@pytest.mark.parametrize("name", ["box", "lattice", "blob"])
def test_cubes_and_the_coarser_cubes_are_the_grid_with_their_moments(name):
    pts = _clouds()[name]
    corner = pts.min(axis=0) - 0.013
    got = cells.finest_cubes(pts, 0.07, corner)
    key = np.floor((pts - corner) / 0.07).astype(np.int64)
    _check_cubes(got, pts, key)
    for level in (1, 2, 3):  # each the union of 8 finer cubes: the key halved
        got = cells.coarser_cubes(got)
        assert got.edge == 0.07 * 2**level
        _check_cubes(got, pts, key // 2**level)


@pytest.mark.parametrize("name", ["box", "blob"])
def test_the_27_neighbours_of_a_cube_are_the_occupied_cubes_around_it(name):
    pts = _clouds()[name]
    cubes = cells.coarser_cubes(cells.finest_cubes(pts, 0.05, pts.min(axis=0)))
    where = {tuple(k): c for c, k in enumerate(cubes.key.tolist())}
    which = np.arange(0, len(cubes.key), 3)
    got = cells.neighbour_cubes(cubes, which)
    offsets = [(a, b, c) for a in (-1, 0, 1) for b in (-1, 0, 1) for c in (-1, 0, 1)]
    for row, c in zip(got, which):
        k = cubes.key[c]
        want = [where.get((k[0] + a, k[1] + b, k[2] + e), -1) for a, b, e in offsets]
        assert row.tolist() == want
    assert (got[:, 13] == which).all()  # the middle one is the cube itself


def test_a_cloud_wider_than_one_key_packs_its_keys_with_the_same_cubes_and_neighbours():
    """A far outlier in all three axes (10^30 cubes of 0.1 mm between them): each axis's
    keys are packed (consecutive values stay consecutive, a wider gap becomes 2), so the
    cubes, their order and their neighbours are those the plain keys give."""
    rng = np.random.default_rng(1)
    near = rng.uniform(0, 2e-3, (300, 3))
    far = np.r_[near, [[1e6, 1e6, 1e6]], near[:5] + 1e6]
    corner = far.min(axis=0)
    got = cells.finest_cubes(far, 1e-4, corner)
    want = cells.finest_cubes(near, 1e-4, corner)
    np.testing.assert_array_equal(got.key[:len(want.key)], want.key)  # the near cubes first
    np.testing.assert_array_equal(got.packed[:len(want.key)], want.packed)
    np.testing.assert_array_equal(got.cube_of[:300], want.cube_of)
    which = np.arange(len(want.key))
    np.testing.assert_array_equal(cells.neighbour_cubes(got, which),
                                  cells.neighbour_cubes(want, which))
    assert len(got.key) == len(want.key) + len(np.unique(got.key[got.cube_of[300:]], axis=0))


def test_a_cloud_with_too_many_distinct_places_is_refused_in_one_line(monkeypatch):
    from tt3d.errors import GeometryError

    pts = np.random.default_rng(2).uniform(0, 100, (50, 3))
    monkeypatch.setattr(cells, "_KEY_LIMIT", 1000.0)  # as if 10^6 places a side
    with pytest.raises(GeometryError, match="too far apart for the support's grid"):
        cells.finest_cubes(pts, 1.0, pts.min(axis=0))


def test_compiled_cell_kernels_equal_their_python_code_bit_for_bit():
    pts = _clouds()["box"][:150]
    corner = pts.min(axis=0)
    key = cells._cube_keys(pts, corner, 0.04)
    np.testing.assert_array_equal(key, cells._cube_keys.py_func(pts, corner, 0.04))
    lo, hi = cells._key_range(key)
    for got, want in zip((lo, hi), cells._key_range.py_func(key)):
        np.testing.assert_array_equal(got, want)
    flat, span = cells._flatten(key)
    np.testing.assert_array_equal(flat, cells._flat_keys.py_func(key, lo - 1, span))
    order = np.argsort(flat, kind="stable")
    for got, want in zip(cells._cell_moments(pts, order, key),
                         cells._cell_moments.py_func(pts, order, key)):
        np.testing.assert_array_equal(got, want)
    fine = cells.finest_cubes(pts, 0.04, corner)
    half = fine.key // 2
    hflat, _ = cells._flatten(half)
    horder = np.argsort(hflat, kind="stable")
    for got, want in zip(cells._merge_cubes(fine.packed, horder, hflat),
                         cells._merge_cubes.py_func(fine.packed, horder, hflat)):
        np.testing.assert_array_equal(got, want)
    for got, want in zip(cells._keys_of_cubes(fine.cube_of, flat, key, len(fine.flat)),
                         cells._keys_of_cubes.py_func(fine.cube_of, flat, key,
                                                      len(fine.flat))):
        np.testing.assert_array_equal(got, want)
    which = np.arange(len(fine.flat))
    a = np.full((len(which), 27), -2, np.int64)
    b = a.copy()
    cells._neighbours(0, len(which), fine.flat, which, fine.span, a)
    cells._neighbours.py_func(0, len(which), fine.flat, which, fine.span, b)
    np.testing.assert_array_equal(a, b)
    assert (a >= -1).all()  # every entry written
    half = a.copy()  # rows shared out at any boundary give the same rows
    cells._neighbours(0, len(which) // 3, fine.flat, which, fine.span, half)
    cells._neighbours(len(which) // 3, len(which), fine.flat, which, fine.span, half)
    np.testing.assert_array_equal(half, a)


def test_cube_keys_of_the_twin_are_the_engines():
    pts = _clouds()["lattice"]
    corner = pts.min(axis=0)
    cubes = cells.finest_cubes(pts, 0.6 * 0.1, corner)
    for k in (0, 2, 4):
        key, edge = bf.cube_keys(pts, 0.1, k, corner)
        np.testing.assert_array_equal(cubes.key[cubes.cube_of], key)
        assert cubes.edge == edge
        cubes = cells.coarser_cubes(cubes)


def test_the_order_of_cube_keys_is_a_stable_sort_sorted_or_not():
    rng = np.random.default_rng(6)
    runs = np.concatenate([np.sort(rng.integers(0, 50, 100)) for _ in range(4)])
    for flat in (np.sort(rng.integers(0, 50, 400)), rng.integers(0, 50, 400), runs,
                 np.zeros(5, np.int64), np.arange(1), np.arange(7)[::-1].copy()):
        np.testing.assert_array_equal(cells._sorted_by(flat), np.argsort(flat, kind="stable"))
