"""The bare earth at survey scale (tt3d/engine/bare.py) against its definition, and the
support ladder's top from the point spacing (tt3d/engine/whole.py), on survey-like clouds:
a city block with truth and a sparse tile, untiled and tiled alike (issue 22)."""

from __future__ import annotations

import math

import numpy as np
import pytest

import tt3d
from tt3d.cloud import Cloud
from tt3d.engine import bare
from tt3d.engine.terrain import ground_axes
from tt3d.engine.whole import CloudStats, WholeCloud, cube_counts, support_top, typical_spacing
from tt3d.params import ScoreParams
from tt3d.tiles.run import TilesConfig, run_tiles
from tt3d.tiles.score import score_tiled

RISE = math.tan(math.radians(10.0))


# --- the filters against brute force --------------------------------------------------------
@pytest.mark.parametrize("lo,hi", [(-2, 2), (-3, -1), (1, 4), (0, 0), (-9, 9), (-1, 5)])
def test_window_min_is_the_minimum_over_the_window(lo, hi):
    a = np.random.default_rng(abs(lo * 7 + hi)).normal(size=(3, 11))
    want = np.array([[min([row[j] for j in range(i + lo, i + hi + 1) if 0 <= j < len(row)],
                          default=np.inf) for i in range(len(row))] for row in a])
    np.testing.assert_array_equal(bare.window_min(a, lo, hi, 1), want)
    np.testing.assert_array_equal(bare.window_min(a.T, lo, hi, 0), want.T)


def _sparse_heights(seed, shape=(13, 11), empty=0.3):
    rng = np.random.default_rng(seed)
    low = rng.normal(size=shape)
    low[rng.random(shape) < empty] = np.inf
    return low


def _near(shape, i, j, w, rows=None, cols=None):
    rows = rows or (i - w, i + w)
    cols = cols or (j - w, j + w)
    return [(a, b) for a in range(max(0, rows[0]), min(shape[0], rows[1] + 1))
            for b in range(max(0, cols[0]), min(shape[1], cols[1] + 1))]


def _opening_brute(low, w):
    occ = np.isfinite(low)
    ero = np.full(low.shape, np.inf)
    for i, j in zip(*np.nonzero(occ)):
        ero[i, j] = min(low[a, b] for a, b in _near(low.shape, i, j, w) if occ[a, b])
    out = np.full(low.shape, np.inf)
    for i, j in zip(*np.nonzero(occ)):
        out[i, j] = max(ero[a, b] for a, b in _near(low.shape, i, j, w) if occ[a, b])
    return out


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("w", [1, 2, 4])
def test_opening_is_the_occupied_cells_opening(seed, w):
    low = _sparse_heights(seed)
    got = bare.opening(low, w)
    np.testing.assert_array_equal(got, _opening_brute(low, w))
    assert (got[np.isfinite(low)] <= low[np.isfinite(low)]).all()  # anti-extensive


def _raised_brute(low, cell, rise):
    raised = np.zeros(low.shape, bool)
    earth = np.full(low.shape, np.nan)
    occ = np.isfinite(low)
    for w in bare.HALF_WIDTHS:
        opened = _opening_brute(low, w)
        for i, j in zip(*np.nonzero(occ & ~raised)):
            limit = low[i, j] - (bare.TOLERANCE + rise * w * cell)

            def lower(rows, cols, i=i, j=j, w=w, limit=limit):
                return any(low[a, b] < limit for a, b in _near(low.shape, i, j, w, rows, cols))

            sides_u = lower((i - w, i - 1), None) and lower((i + 1, i + w), None)
            sides_v = lower(None, (j - w, j - 1)) and lower(None, (j + 1, j + w))
            if opened[i, j] < limit and (sides_u or sides_v):
                raised[i, j], earth[i, j] = True, opened[i, j]
    return raised, earth


@pytest.mark.parametrize("seed", [3, 4])
def test_raised_cells_follow_the_definition(seed):
    low = 0.05 * _sparse_heights(seed, (40, 36), 0.2)
    low[np.isfinite(low)] += 0.1 * np.arange(40)[:, None].repeat(36, 1)[np.isfinite(low)]
    low[5:12, 6:20] += 6.0  # a roof
    low[20:23, 25:28] += 2.0  # a small one
    low[30, 3] -= 9.0  # a lone low
    raised, earth = bare.raised_cells(low, 1.0, RISE)
    want_raised, want_earth = _raised_brute(low, 1.0, RISE)
    np.testing.assert_array_equal(raised, want_raised)
    np.testing.assert_array_equal(earth, want_earth)
    occupied = np.isfinite(low)
    assert raised[5:12, 6:20][occupied[5:12, 6:20]].all()
    assert raised[20:23, 25:28][occupied[20:23, 25:28]].any()
    assert not raised[30, 3] and not raised[25:, :].any()  # a slope and its lone low


def test_grid_cells_and_lowest_follow_the_floor_rule():
    rng = np.random.default_rng(5)
    pts = rng.uniform([-20, -10, -1], [30, 15, 4], (2000, 3))
    up = np.array([0.0, 0.0, 1.0])
    grid = bare.BareGrid.of(pts.min(axis=0), pts.max(axis=0), up, len(pts))
    assert grid.cell == bare.CELL
    iu, iv = grid.cells(pts)
    for k, e in enumerate(ground_axes(up)):
        want = np.floor((pts @ e - grid.origin[k]) / grid.cell)
        np.testing.assert_array_equal((iu, iv)[k], want)
        assert want.min() == 0 and want.max() == grid.shape[k] - 1
    low = bare.lowest(grid, pts)
    for k in range(0, 2000, 97):
        here = (iu == iu[k]) & (iv == iv[k])
        assert low[iu[k], iv[k]] == pts[here, 2].min()
    chunked = np.full(grid.shape, np.inf)
    for part in np.array_split(pts, 5):
        bare.lowest(grid, part, chunked)
    np.testing.assert_array_equal(chunked, low)


def test_a_crop_gives_the_same_heights():
    pts = city_block()[0]
    pts = pts - pts.mean(axis=0)
    grid = bare.BareGrid.of(pts.min(axis=0), pts.max(axis=0), np.array([0.0, 0, 1]),
                            len(pts))
    earth = bare.BareEarth.of(grid, bare.lowest(grid, pts), RISE)
    part = pts[(pts[:, 0] > 5) & (pts[:, 0] < 30) & (pts[:, 1] < 0)]
    crop = earth.crop(part)
    assert crop.raised.size < earth.raised.size / 4
    np.testing.assert_array_equal(crop.height_above(part), earth.height_above(part))
    back = bare.BareEarth.from_arrays(crop.arrays())
    np.testing.assert_array_equal(back.height_above(part), earth.height_above(part))


# --- the support's top ----------------------------------------------------------------------
def test_typical_spacing_of_a_lattice_and_its_chunks(monkeypatch):
    g = np.arange(0.0, 40.0, 2.0)
    pts = np.c_[np.repeat(g, len(g)), np.tile(g, len(g)), np.zeros(len(g) ** 2)] + 0.5
    assert typical_spacing(cube_counts(pts)) == pytest.approx(2.0)
    monkeypatch.setattr("tt3d.engine.whole.CUBE_ROWS", 30)  # merged along the way too
    stats = CloudStats()
    for part in np.array_split(pts[::-1], 7):
        stats.add(part)
    np.testing.assert_array_equal(np.sort(stats.cube_counts), np.sort(cube_counts(pts)))
    p = ScoreParams()
    assert support_top(p, 2.0) == pytest.approx(2.0 * math.sqrt(50 / 1.2**2))  # 50 points
    assert support_top(p, 0.1) == p.max_support_radius


# --- survey clouds with truth -------------------------------------------------------------
OFFSET = np.array([512_000.0, 5_403_000.0, 300.0])
BUILDINGS = [  # centre x, y, half sides, height (m); the last a ring around a courtyard
    (15.0, 15.0, 3.0, 3.0, 4.0), (45.0, 15.0, 6.0, 4.0, 7.0), (80.0, 20.0, 10.0, 8.0, 9.0),
    (25.0, 60.0, 15.0, 12.0, 6.0), (75.0, 70.0, 15.0, 15.0, 8.0)]
COURTYARD = (75.0, 70.0, 6.0)  # centre, half side: open ground inside the last building


def city_block(density=4.0, seed=0, size=110.0):
    """A city block on a 4 degree slope: flat roofs 6-30 m wide (airborne: roofs and
    ground, no walls), one a ring around a 12 m courtyard. Points (N, 3) in UTM, truth (N,)
    bool (on a roof)."""
    rng = np.random.default_rng(seed)
    n = int(density * size * size)
    xy = rng.uniform(0, size, (n, 2))
    z = math.tan(math.radians(4.0)) * xy[:, 0] + 0.03 * rng.normal(size=n)
    roof = np.zeros(n, bool)
    cx, cy, ch = COURTYARD
    yard = (np.abs(xy[:, 0] - cx) < ch) & (np.abs(xy[:, 1] - cy) < ch)
    for x, y, hx, hy, h in BUILDINGS:
        on = (np.abs(xy[:, 0] - x) < hx) & (np.abs(xy[:, 1] - y) < hy) & ~yard
        z[on] = math.tan(math.radians(4.0)) * x + h + 0.03 * rng.normal(size=on.sum())
        roof |= on
    return np.c_[xy, z] + OFFSET, roof, yard


def _away_from_edges(xy, margin=1.5):
    """Ground points farther than ``margin`` from every building's edge."""
    far = np.ones(len(xy), bool)
    for x, y, hx, hy, _ in BUILDINGS:
        far &= ~((np.abs(xy[:, 0] - x) < hx + margin) & (np.abs(xy[:, 1] - y) < hy + margin))
    cx, cy, ch = COURTYARD
    inside = (np.abs(xy[:, 0] - cx) < ch - margin) & (np.abs(xy[:, 1] - cy) < ch - margin)
    return far | inside


@pytest.fixture(scope="module")
def block():
    pts, roof, yard = city_block()
    return Cloud.from_xyz(pts), roof, yard, tt3d.score(Cloud.from_xyz(pts))


def test_city_block_roofs_are_obstacles_and_the_ground_is_not(block):
    cloud, roof, yard, r = block
    assert (r.label[roof] == 1).mean() >= 0.99
    ground = ~roof & _away_from_edges(cloud.xyz[:, :2] - OFFSET[:2])
    assert (r.label[ground] == 0).mean() >= 0.99
    assert (r.label[yard & ground] == 0).mean() >= 0.99  # the courtyard is open ground


def test_city_block_tiled_equals_untiled(block, tmp_path):
    cloud, _, _, want = block
    got = score_tiled(cloud, tile_m=30.0)
    assert got.timings["tiles"] >= 9
    np.testing.assert_array_equal(got.label, want.label)
    np.testing.assert_array_equal(got.parts["step_m"], want.parts["step_m"])
    path = tmp_path / "block.npy"
    np.save(path, cloud.xyz)
    rec = run_tiles(TilesConfig(inputs=(path,), out_dir=tmp_path / "out", tile_m=30.0,
                                chunk=5000, workers=1))
    out = tt3d.read(rec["written"][0])
    np.testing.assert_array_equal(out.fields["tt3d_label"], want.label)


def test_a_sparse_tile_is_scored_and_tiles_the_same():
    """1.5 m spacing, as the ISPRS samples: the ladder reaches as far as it must."""
    pts, roof, _ = city_block(density=1 / 1.5**2, seed=1)
    cloud = Cloud.from_xyz(pts)
    whole = WholeCloud.of(pts, cloud.origin, len(pts), ScoreParams())
    assert whole.support_top > 2 * ScoreParams().max_support_radius
    r = tt3d.score(cloud)
    assert (r.label < 0).mean() <= 0.05
    assert (r.label[roof] == 1).mean() >= 0.95
    got = score_tiled(cloud, tile_m=40.0)
    np.testing.assert_array_equal(got.label, r.label)


def test_a_far_return_coarsens_the_grid_instead_of_filling_memory():
    """A 4,000-point scan with one return 3 km away: no 9-million-cell grid."""
    rng = np.random.default_rng(2)
    pts = np.r_[np.c_[rng.uniform(-20, 20, (4000, 2)), np.zeros(4000)], [[3000.0, 3000, 0]]]
    grid = bare.BareGrid.of(pts.min(axis=0), pts.max(axis=0), np.array([0.0, 0, 1]),
                            len(pts))
    assert grid.shape[0] * grid.shape[1] <= bare.max_cells(len(pts)) * 1.01
    assert grid.cell > bare.CELL
    r = tt3d.score(Cloud.from_xyz(pts, origin=[0, 0, 1.5]))
    assert (r.label[:-1] == 0).mean() > 0.99  # the flat ground stays traversable
