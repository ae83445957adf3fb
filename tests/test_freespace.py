"""Free space from rays (issue 23): the cells a beam crossed low on its way to traversable
ground are free, against brute-force twins of the definition; a wall with a gap; every map
product and command carries the layer; clouds not seen from their sensor keep the rule of
points."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import tests.bruteforce as bf
import tt3d as tt3d_api
from tests.cli import tt3d
from tt3d import freespace
from tt3d.cloud import Cloud
from tt3d.engine.score import score_cloud
from tt3d.frame import draw_map, process_frame
from tt3d.maps import grid_of, top_down_map
from tt3d.params import MapOptions, ScoreParams


def _segments(rng, k, lo=-3.0, hi=12.0):
    return tuple(rng.uniform(lo, hi, k) for _ in range(4))


@pytest.mark.parametrize("seed", range(6))
def test_cells_crossed_equals_the_twin(seed):
    rng = np.random.default_rng(seed)
    for _ in range(40):
        rows, cols = (int(v) for v in rng.integers(1, 10, 2))
        u0, v0, u1, v1 = _segments(rng, int(rng.integers(1, 7)))
        np.testing.assert_array_equal(freespace.cells_crossed(u0, v0, u1, v1, rows, cols),
                                      bf.cells_crossed(u0, v0, u1, v1, rows, cols))


def _liang_barsky_walk(u0, v0, u1, v1, rows, cols):
    """The segments ``freespace._walk`` hands to ``_mark``, in numpy: each from its lower
    end, clipped to [0, cols] x [0, rows] (Liang-Barsky), its columns clamped, its index."""
    swap = (u1 < u0) | ((u1 == u0) & (v1 < v0))
    u0, u1 = np.where(swap, u1, u0), np.where(swap, u0, u1)
    v0, v1 = np.where(swap, v1, v0), np.where(swap, v0, v1)
    du, dv = u1 - u0, v1 - v0
    lo, hi = np.zeros(len(u0)), np.ones(len(u0))
    keep = np.ones(len(u0), bool)
    for p, q in ((-du, u0), (du, cols - u0), (-dv, v0), (dv, rows - v0)):
        parallel = p == 0
        keep &= ~(parallel & (q < 0))
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            t = q / p
        lo = np.where(~parallel & (p < 0), np.maximum(lo, t), lo)
        hi = np.where(~parallel & (p > 0), np.minimum(hi, t), hi)
    keep &= lo <= hi
    lo, hi, u0, v0, du, dv = (a[keep] for a in (lo, hi, u0, v0, du, dv))
    a0, a1 = u0 + lo * du, u0 + hi * du
    return (a0, v0 + lo * dv, a1, v0 + hi * dv,
            np.clip(np.floor(a0), 0, cols - 1).astype(np.int64),
            np.clip(np.floor(a1), 0, cols - 1).astype(np.int64), np.flatnonzero(keep))


@pytest.mark.parametrize("seed", range(4))
def test_the_walks_clip_is_numpys_liang_barsky_bit_for_bit(seed):
    rng = np.random.default_rng(seed)
    for _ in range(50):
        rows, cols = (int(v) for v in rng.integers(1, 9, 2))
        k = int(rng.integers(1, 9))
        if rng.random() < 0.5:
            u0, v0, u1, v1 = _segments(rng, k)
        else:  # quarter cells: along grid lines, on edges and corners, points
            u0, u1 = (rng.integers(-4, 4 * cols + 5, k) / 4 for _ in range(2))
            v0, v1 = (rng.integers(-4, 4 * rows + 5, k) / 4 for _ in range(2))
        got = freespace._walk(u0, v0, u1, v1, rows, cols)
        want = _liang_barsky_walk(u0, v0, u1, v1, rows, cols)
        if got is None:
            assert len(want[0]) == 0
            continue
        for a, b in zip(got, want):
            assert a.dtype == b.dtype and np.array_equal(a, b)


@pytest.mark.parametrize("seed", range(4))
def test_cells_crossed_on_lattice_ends_equals_the_twin(seed):
    """Ends on quarter cells: segments along grid lines, through cell corners, ending on
    edges; the cells are half-open, so a touch of a far edge or corner is no crossing."""
    rng = np.random.default_rng(seed)
    for _ in range(60):
        rows, cols = (int(v) for v in rng.integers(1, 8, 2))
        k = int(rng.integers(1, 5))
        u0, u1 = (rng.integers(0, 4 * cols + 1, k) / 4 for _ in range(2))
        v0, v1 = (rng.integers(0, 4 * rows + 1, k) / 4 for _ in range(2))
        np.testing.assert_array_equal(freespace.cells_crossed(u0, v0, u1, v1, rows, cols),
                                      bf.cells_crossed(u0, v0, u1, v1, rows, cols))


def test_a_touch_is_no_crossing():
    cross = freespace.cells_crossed
    # from a cell corner down to the right: the cells left of and above the corner hold
    # no point of it
    got = cross(np.array([1.0]), np.array([1.0]), np.array([2.5]), np.array([2.5]), 3, 3)
    want = np.zeros((3, 3), bool)
    want[1, 1] = want[2, 2] = True
    np.testing.assert_array_equal(got.reshape(3, 3), want)
    # through a corner, falling: the corner's own cell holds a point
    got = cross(np.array([0.5]), np.array([1.5]), np.array([1.5]), np.array([0.5]), 2, 2)
    np.testing.assert_array_equal(got.reshape(2, 2), [[False, True], [True, True]])


def test_many_long_segments_cross_what_the_twin_says():
    """300 segments up to 70 cells long over a 40 x 37 grid, many crossing its edges."""
    rng = np.random.default_rng(7)
    u0, v0, u1, v1 = _segments(rng, 300, -5, 45)
    whole = freespace.cells_crossed(u0, v0, u1, v1, 40, 37)
    np.testing.assert_array_equal(whole, bf.cells_crossed(u0, v0, u1, v1, 40, 37))
    assert whole.sum() > 300


def test_axis_parallel_and_point_segments():
    cross = freespace.cells_crossed
    # along a row, along a column, a single point, one wholly outside
    got = cross(np.array([0.5, 2.5, 1.5, -4.0]), np.array([0.5, 0.2, 2.5, -4.0]),
                np.array([3.5, 2.5, 1.5, -3.0]), np.array([0.5, 2.7, 2.5, -1.0]), 3, 4)
    want = np.zeros((3, 4), bool)
    want[0, :] = True
    want[0:3, 2] = True
    want[2, 1] = True
    np.testing.assert_array_equal(got.reshape(3, 4), want)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(*[st.floats(-2, 9, allow_nan=False)] * 4), min_size=1, max_size=5),
       st.integers(1, 7), st.integers(1, 7))
def test_segment_direction_does_not_matter(segs, rows, cols):
    u0, v0, u1, v1 = (np.array(c) for c in zip(*segs))
    np.testing.assert_array_equal(freespace.cells_crossed(u0, v0, u1, v1, rows, cols),
                                  freespace.cells_crossed(u1, v1, u0, v0, rows, cols))


def test_free_stretch_is_where_the_beam_runs_within_the_clearance():
    rng = np.random.default_rng(3)
    x = rng.uniform(-10, 10, (200, 3))
    origin, up = np.array([0.3, -0.2, 1.5]), np.array([0.0, 0.6, 0.8])
    t0 = freespace.free_stretches(x, origin, up, 0.2)
    t = np.linspace(0, 1, 2001)
    for k in range(len(x)):
        beam = origin + t[:, None] * (x[k] - origin)
        inside = np.abs((beam - x[k]) @ up) <= 0.2 + 1e-12
        assert t[inside].min() == pytest.approx(t0[k], abs=1e-3)


def _beams(azimuth_deg, elevation_deg, height):
    """(K, 3) unit beam directions on an azimuth x elevation lattice (degrees, start,
    stop, step) and the sensor ``height`` m over the origin."""
    az = np.radians(np.arange(*azimuth_deg))
    el = np.radians(np.arange(*elevation_deg))
    a, e = (v.ravel() for v in np.meshgrid(az, el))
    d = np.stack([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)], -1)
    return d, np.array([0.0, 0.0, height])


def _lidar_with_a_wall(gap=(-0.6, 0.6), wall_x=6.0, height=1.0):
    """A sensor ``height`` m over flat ground, rings 1 degree apart, and a 2 m wall at
    x = wall_x, y in [-5, 5], open over ``gap``: each beam's first return."""
    d, o = _beams((-40, 40, 0.25), (-30, -1.5, 1.0), height)
    t_ground = height / -d[:, 2]
    t_wall = wall_x / d[:, 0]
    y_wall = t_wall * d[:, 1]
    z_wall = height + t_wall * d[:, 2]
    hits_wall = (np.abs(y_wall) <= 5) & ~((y_wall > gap[0]) & (y_wall < gap[1])) \
        & (z_wall >= 0) & (t_wall < t_ground)
    t = np.where(hits_wall, t_wall, t_ground)
    xyz = o + t[:, None] * d
    far = np.linalg.norm(xyz[:, :2], axis=1) < 14
    return Cloud.from_xyz(xyz[far], origin=o), hits_wall[far]


def _lidar_with_a_ditch(x0=5.0, x1=5.6, depth=0.4, height=1.0):
    """Flat ground with a ditch across the view (x0 < x < x1, ``depth`` deep), seen by a
    sensor ``height`` m up, rings half a degree apart: each beam's first return."""
    d, o = _beams((-30, 30, 0.25), (-30, -3.5, 0.5), height)
    t = height / -d[:, 2]
    x = t * d[:, 0]
    into = (x > x0) & (x < x1)
    t_floor = (height + depth) / -d[:, 2]
    t_wall = x1 / d[:, 0]
    t = np.where(into, np.minimum(t_floor, t_wall), t)
    xyz = o + t[:, None] * d
    return Cloud.from_xyz(xyz[np.linalg.norm(xyz[:, :2], axis=1) < 10], origin=o)


def test_a_ditch_is_not_free_though_beams_pass_over_it():
    """Beams to the ground beyond a ditch run within the step limit over it; the beams that
    reach its far wall below the rim pass through where that ground was claimed, and veto
    the cells they crossed there. What stays free is the near rim's strip that no beam
    came down to below the rim (a ring gap: geometry cannot tell it from level ground).
    The map against its twin, too."""
    cloud = _lidar_with_a_ditch()
    result = score_cloud(cloud, ScoreParams())
    t = draw_map(cloud, result, MapOptions(cell=0.1))
    centre = _cell_centres(t)
    x, y = centre[..., 0], np.abs(centre[..., 1])
    far_half = (x > 5.3) & (x < 5.55) & (y < 2)
    kb = t.layers["known_by"]
    g = t.frame
    pts = cloud.xyz[result.valid]
    ground = result.label[result.valid] == 0

    def uv(p):
        d = p - t.corner
        return (d @ g.right) / t.cell, -(d @ g.forward) / t.cell

    rows, cols = t.label.shape
    t0 = freespace.free_stretches(pts[ground], cloud.origin, g.up, 0.2)
    start = cloud.origin + t0[:, None] * (pts[ground] - cloud.origin)
    crossed = freespace.cells_crossed(*uv(start), *uv(pts[ground]), rows, cols)
    crossed = crossed.reshape(rows, cols) & (t.label == -1) | (kb == 2)
    assert crossed[far_half].mean() > 0.9  # without the veto: nearly all free
    assert (kb[far_half] == 2).mean() < 0.3
    before = (x > 3) & (x < 4.8) & (y < 1.5)
    assert (t.label[before] == 0).all() and (kb[before] == 2).any()
    # the twin, on a share of the points and a coarse grid
    keep = np.random.default_rng(1).random(cloud.size) < 0.2
    sub, score = cloud.xyz[keep], result.score[keep]
    m = top_down_map(sub, score, np.ones(len(sub), bool), cloud.origin, result.threshold,
                     0.25, result.up, rays=freespace.Rays(cloud.origin, 0.2))
    r2, c2 = m.label.shape
    want = bf.free_by_ray(sub, score, result.threshold, cloud.origin, m.frame.up, 0.2,
                          m.corner, m.frame.right, m.frame.forward, m.cell, r2, c2)
    assert want.sum() > 20
    np.testing.assert_array_equal(m.layers["known_by"] == 2, want)


@pytest.fixture(scope="module")
def wall_scan():
    cloud, on_wall = _lidar_with_a_wall()
    result = score_cloud(cloud, ScoreParams())
    topdown = draw_map(cloud, result, MapOptions(cell=0.25))
    return cloud, on_wall, result, topdown


def _cell_centres(t):
    rows, cols = t.label.shape
    r, c = np.mgrid[:rows, :cols]
    return (t.corner + (c[..., None] + 0.5) * t.cell * t.frame.right
            - (r[..., None] + 0.5) * t.cell * t.frame.forward)


def test_a_wall_with_a_gap_frees_the_gap_and_leaves_its_shadow_unknown(wall_scan):
    cloud, on_wall, result, t = wall_scan
    assert (result.label[on_wall] == 1).mean() > 0.9  # the wall is an obstacle
    centre = _cell_centres(t)
    x, y = centre[..., 0], centre[..., 1]
    kb = t.layers["known_by"]
    # behind the wall, in its shadow (the line of sight from the sensor meets the wall
    # outside the gap): unknown, every cell
    y_at_wall = y * 6.0 / np.maximum(x, 1e-9)
    shadow = (x > 6.6) & (np.abs(y_at_wall) < 4.5) & (np.abs(y_at_wall) > 0.9) & (x < 12)
    assert shadow.sum() > 100
    assert (t.label[shadow] == -1).all()
    # through the gap: the ground beyond is known, and the gaps between its rings (under
    # 1 m, the reach a return vouches for, up to 7.5 m) are free by ray
    corridor = (x > 6.6) & (x < 7.5) & (np.abs(y_at_wall) < 0.3)
    assert corridor.sum() >= 5 and (t.label[corridor] == 0).all()
    assert (kb[corridor] == 2).any()
    # the ground before the wall: every cell known, the gaps between its rings by ray
    before = (x > 2.5) & (x < 5.4) & (np.abs(y) < 2)
    assert (t.label[before] == 0).all() and (kb[before] == 2).sum() > 20
    assert (draw_map(cloud, result, MapOptions(cell=0.25, free_space="points")).label[before]
            == -1).sum() == (kb[before] == 2).sum()


def test_no_cell_holding_an_obstacle_point_is_free(wall_scan):
    cloud, on_wall, result, t = wall_scan
    g = grid_of(cloud.xyz, result.valid, cloud.origin, t.cell, t.frame.up)
    obstacle_cells = np.unique(g.flat[result.label[result.valid] == 1])
    assert len(obstacle_cells) > 20
    assert (t.label.ravel()[obstacle_cells] == 1).all()
    assert (t.layers["known_by"].ravel()[obstacle_cells] == 1).all()


def test_the_map_equals_the_twin(wall_scan):
    """Every cell the map calls free by ray, and no other, by the definition, cell by cell
    (a coarse grid keeps the twin's loops short)."""
    cloud, on_wall, result, _ = wall_scan
    keep = np.random.default_rng(0).random(cloud.size) < 0.15
    sub = Cloud.from_xyz(cloud.xyz[keep], origin=cloud.origin)
    score = result.score[keep]
    t = top_down_map(sub.xyz, score, np.ones(len(score), bool), sub.origin,
                     result.threshold, 0.5, result.up, rays=freespace.Rays(sub.origin, 0.2))
    rows, cols = t.label.shape
    want = bf.free_by_ray(sub.xyz, score, result.threshold, sub.origin, t.frame.up, 0.2,
                          t.corner, t.frame.right, t.frame.forward, t.cell, rows, cols)
    assert want.sum() > 20
    np.testing.assert_array_equal(t.layers["known_by"] == 2, want)
    np.testing.assert_array_equal(t.label[want], 0)


def test_free_space_points_keeps_the_rule_of_points(wall_scan):
    cloud, _, result, rays = wall_scan
    points = draw_map(cloud, result, MapOptions(cell=0.25, free_space="points"))
    np.testing.assert_array_equal(points.score, rays.score)
    assert set(np.unique(points.layers["known_by"])) <= {0, 1}
    np.testing.assert_array_equal(points.label[rays.layers["known_by"] != 2],
                                  rays.label[rays.layers["known_by"] != 2])
    np.testing.assert_array_equal(points.label[rays.layers["known_by"] == 2], -1)


def test_free_space_is_checked():
    with pytest.raises(Exception, match="free_space must be one of"):
        MapOptions(free_space="beams").validate()
    r = tt3d("score", "x.npy", "--free-space", "beams")
    assert r.returncode == 2 and "--free-space" in r.stderr


def test_a_georeferenced_cloud_gets_no_rays():
    cloud, _ = _lidar_with_a_wall()
    far = Cloud.from_xyz(cloud.xyz + [500000.0, 5400000.0, 0.0], origin=np.zeros(3))
    products = process_frame(far, ScoreParams(), MapOptions(cell=0.25))
    assert set(np.unique(products.topdown.layers["known_by"])) <= {0, 1}
    named = Cloud.from_xyz(cloud.xyz, origin=cloud.origin, crs="EPSG:32632")
    products = process_frame(named, ScoreParams(), MapOptions(cell=0.25))
    assert set(np.unique(products.topdown.layers["known_by"])) <= {0, 1}


def test_every_map_product_holds_the_free_cells(wall_scan, tmp_path):
    cloud, _, result, t = wall_scan
    tt3d_api.write(tmp_path / "scan.npz", cloud)
    for name in ("m.npz", "m.tif", "m.yaml", "m.png"):
        r = tt3d("score", tmp_path / "scan.npz", "-o", tmp_path / "s.npz", "--force",
                 "--cell", "0.25", "--map", tmp_path / name)
        assert r.returncode == 0, r.stderr
    free = t.layers["known_by"] == 2
    with np.load(tmp_path / "m.npz") as z:
        np.testing.assert_array_equal(z["known_by"], t.layers["known_by"])
        np.testing.assert_array_equal(z["label"], t.label)
    rasterio = pytest.importorskip("rasterio")
    with rasterio.open(tmp_path / "m.tif") as src:
        names = list(src.descriptions)
        np.testing.assert_array_equal(src.read(names.index("known_by") + 1), t.layers["known_by"])
        np.testing.assert_array_equal(src.read(names.index("label") + 1)[free], 0)
    raw = (tmp_path / "m.pgm").read_bytes().split(b"\n", 4)
    pixels = np.frombuffer(raw[4], np.uint8).reshape(t.label.shape)
    np.testing.assert_array_equal(pixels[free], 254)
    side = json.loads((tmp_path / "m.json").read_text())
    assert side["free_by_ray"] == int(free.sum()) > 0


def test_batch_per_frame_and_report_maps_write_any_product(wall_scan, tmp_path):
    cloud, *_ = wall_scan
    for k in range(2):
        tt3d_api.write(tmp_path / f"f{k}.npz", Cloud.from_xyz(cloud.xyz + [k * 0.01, 0, 0],
                                                       origin=cloud.origin))
    r = tt3d("batch", tmp_path / "f*.npz", "-o", tmp_path / "run.h5", "--per-frame",
             tmp_path / "frames", "--map-format", "npz", "--cell", "0.25", "-q")
    assert r.returncode == 0, r.stderr
    r = tt3d("report", tmp_path / "run.h5", "--maps", tmp_path / "maps", "--map-format", "npz",
             "-q")
    assert r.returncode == 0, r.stderr
    for k in range(2):
        with np.load(tmp_path / "frames" / f"f{k}.tt3d.map.npz") as a, \
                np.load(tmp_path / "maps" / f"f{k}.tt3d.map.npz") as b:
            for band in ("max_score", "label", "known_by", "count", "mean_score",
                         "obstacle_fraction", "min_height", "max_height"):
                np.testing.assert_array_equal(a[band], b[band], err_msg=band)
            assert (a["known_by"] == 2).sum() > 0
    r = tt3d("report", tmp_path / "run.h5", "--maps", tmp_path / "maps2", "--map-format", "gif")
    assert r.returncode == 2 and "--map-format" in r.stderr


def test_free_space_takes_the_scores_own_ground_rules():
    """The rise a metre and the reach of free space are the terrain score's (one number
    each: freespace may not import the engine, so they are checked equal here)."""
    from tt3d.engine import terrain
    from tt3d.frame import sensor_rays

    assert freespace.RISE == pytest.approx(np.tan(np.radians(terrain.GROUND_SLOPE)))
    cloud, _ = _lidar_with_a_wall()
    rays = sensor_rays(cloud, score_cloud(cloud, ScoreParams(step_limit=0.3)))
    assert rays.reach == terrain.REACH == freespace.Rays(np.zeros(3), 0.2).reach
    assert rays.rise == freespace.RISE == freespace.Rays(np.zeros(3), 0.2).rise
    assert rays.clearance == 0.3 and (rays.origin == cloud.origin).all()


def test_the_record_counts_the_cells_free_and_holes_by_ray():
    cloud = _lidar_with_a_ditch()
    products = process_frame(cloud, ScoreParams(), MapOptions(cell=0.1))
    kb = products.topdown.layers["known_by"]
    rec = products.record()["map"]
    assert rec["free_by_ray"] == int((kb == 2).sum()) > 0
    assert rec["holes_by_ray"] == int((kb == 3).sum()) > 0


def test_a_return_right_below_the_sensor_warns_nothing():
    import warnings

    points = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 1.0, 0.05]])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        m = top_down_map(points, np.zeros(4), np.ones(4, bool), np.array([0.0, 0.0, 1.0]),
                         1.0, 0.25, np.array([0.0, 0.0, 1.0]),
                         rays=freespace.Rays(np.array([0.0, 0.0, 1.0]), 0.2))
    assert (m.layers["known_by"] == 2).any()
