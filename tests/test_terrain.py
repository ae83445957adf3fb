"""The default score, method "terrain": each part against its brute-force twin, and the laws
it must obey (point order, translation, thinning, NaN points, obstacles that cannot tilt the
ground)."""

import json
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests import bruteforce as bf
from tests.scenes import box_on_ground, ditch, rough_ground
from tt3d.cloud import Cloud
from tt3d.engine import terrain
from tt3d.engine.ground import estimate_up
from tt3d.engine.score import score_cloud
from tt3d.engine.terrain import (
    ground_axes,
    ground_envelope,
    grown_support,
    normals_and_slope,
    slope_degrees,
    step_height,
    support_normals,
    terrain_parts,
    terrain_parts_in_cube_order,
)
from tt3d.params import ScoreParams

UP = np.array([0.0, 0.0, 1.0])


def _clouds():
    pts, _ = box_on_ground(300, 150, seed=3)
    lattice = np.round(rough_ground(300, seed=4) * 50) / 50  # 2 cm lattice: ties in distance
    sparse = rough_ground(120, size=4.0, seed=5)  # balls must grow
    multipath = np.concatenate([rough_ground(300, seed=6),  # returns far under the ground
                                [[0.3, 0.2, -8.0], [0.31, 0.2, -0.2], [-0.5, 0.4, -3.0]]])
    return {"box": pts, "lattice": lattice, "sparse": sparse, "multipath": multipath,
            "ditch": ditch(600, seed=5)}


@pytest.mark.parametrize("name", ["box", "lattice", "sparse"])
def test_grown_support_matches_brute_force(name):
    pts = _clouds()[name]
    chosen, wider = grown_support(pts, 0.1, 1.6, 10, 0.05)
    radius, cov, wide, weight = bf.grown_support(pts, 0.1, 1.6, 10, 0.05)
    np.testing.assert_array_equal(chosen.radius, radius)
    ok = np.isfinite(radius)
    assert ok.mean() > 0.5
    if name == "sparse":  # its supports must grow
        assert (radius[ok] > 0.1).mean() > 0.5
    packed = lambda c: c[:, [0, 0, 0, 1, 1, 2], [0, 1, 2, 1, 2, 2]]  # noqa: E731
    np.testing.assert_allclose(chosen.cov[ok], packed(cov[ok]), rtol=0, atol=1e-9)
    np.testing.assert_allclose(wider.cov[ok], packed(wide[ok]), rtol=0, atol=1e-9)
    np.testing.assert_allclose(chosen.count[ok], weight[ok], rtol=1e-12, atol=0)


@pytest.mark.parametrize("name", ["box", "lattice"])
def test_slope_is_the_smaller_of_two_balls_folded_to_90(name):
    pts = _clouds()[name]
    parts = terrain_parts(pts, UP, r0=0.1, r_max=1.6, min_count=10, slope_limit=30.0,
                          step_limit=0.2)
    _, cov, wide, _ = bf.grown_support(pts, 0.1, 1.6, 10, 0.05)
    want = np.array([np.fmin(bf.slope_of(a, UP), bf.slope_of(b, UP))
                     for a, b in zip(cov, wide)])
    np.testing.assert_allclose(parts.slope, want, rtol=0, atol=1e-7)
    assert np.nanmax(parts.slope) <= 90.0 and np.nanmin(parts.slope) >= 0.0


@pytest.mark.parametrize("grid", ["dense", "sorted"])
@pytest.mark.parametrize("name", ["box", "lattice", "sparse", "multipath", "ditch"])
def test_step_and_hollows_match_brute_force(name, grid, monkeypatch):
    """Both envelope kernels: a dense grid of cells, and sorted cell keys (a survey's)."""


    if grid == "sorted":
        monkeypatch.setattr(terrain, "DENSE_CELLS_PER_POINT", -(2**40))
    pts = _clouds()[name]
    up = np.array([0.1, -0.2, 1.0]) / np.linalg.norm([0.1, -0.2, 1.0])
    e1, e2 = ground_axes(up)
    rise = math.tan(math.radians(10))
    got = ground_envelope(pts, up, 0.2, 1.0, rise)
    np.testing.assert_allclose(got.step, bf.step_height(pts, up, e1, e2, 0.2, 1.0, rise),
                               rtol=0, atol=1e-12)
    np.testing.assert_array_equal(got.step, step_height(pts, up, 0.2, 1.0, rise))
    below = got.step < 0  # only the lone lows lie below the ground
    assert below.sum() == (2 if name == "multipath" else 0)
    np.testing.assert_array_equal(got.hollow, bf.hollow(pts, up, e1, e2, 0.2, 1.0, rise))
    if name in ("box", "ditch"):  # a box's foot is open on one side; a ditch is a hollow
        assert got.hollow.any() == (name == "ditch")


def test_the_foot_of_a_ditch_wall_whose_floor_is_hidden_is_an_obstacle():
    """A sensor looking over a ditch's near rim sees no floor: the lowest returns are on
    the far wall, 0.25 m under the banks. Before the hollow rule the gate called that
    foot ground ("the lowest points are the ground"): 17 % of the wall, 38 % of its lower
    0.1 m, was traversable. A hollow's lowest points are its own wall. The banks stay
    traversable."""
    pts = ditch(8000, seed=3, hidden_floor=True)
    r = score_cloud(Cloud.from_xyz(pts, origin=[-3.0, 0.0, 1.0]), ScoreParams(up=(0, 0, 1)))
    wall = (pts[:, 0] == 0.25) & (pts[:, 2] < -0.03)
    assert wall.sum() > 1000
    assert (r.label[wall] == 1).mean() > 0.97
    bank = (np.abs(pts[:, 0]) > 1.4) & (np.abs(pts[:, 1]) < 1.6)
    assert bank.sum() > 500
    assert (r.label[bank] == 0).all()


def test_a_return_far_below_the_road_is_not_the_ground():
    """KITTI's multipath: one return 9 m under a flat road. Before, every road point
    within a metre of it got a 9 m step and was an obstacle; now the road is traversable and
    the stray return lies below the ground (a negative step), not on it."""
    rng = np.random.default_rng(7)
    road = np.c_[rng.uniform(-3, 3, (4000, 2)), 0.005 * rng.normal(size=4000)]
    pts = np.concatenate([road, [[1.0, 0.5, -9.0]]])
    r = score_cloud(Cloud.from_xyz(pts, origin=[0, 0, 1.7]), ScoreParams(up=(0, 0, 1)))
    near = np.hypot(road[:, 0] - 1.0, road[:, 1] - 0.5) < 1.0
    assert near.sum() > 200
    assert (r.label[:-1][near] == 0).all()
    assert r.parts["step_m"][-1] < -8.5
    assert r.parts["step_m"][:-1].max() < 0.05


def test_a_ditch_floor_keeps_its_ground():
    """A 0.4 m deep, 0.5 m wide ditch is many cells: no lone low, the floor is the
    ground and the far wall stands above it (negative obstacles are not set aside)."""
    rng = np.random.default_rng(8)
    xy = rng.uniform(-2, 2, (6000, 2))
    z = np.where(np.abs(xy[:, 0]) < 0.25, -0.4, 0.0) + 0.003 * rng.normal(size=6000)
    step = step_height(np.c_[xy, z], UP, 0.2, 1.0, math.tan(math.radians(10)))
    assert (step >= 0).all()
    rim = (np.abs(xy[:, 0]) > 0.3) & (np.abs(xy[:, 0]) < 0.4)
    assert (step[rim] > 0.2).all()


def test_the_ground_at_an_obstacles_foot_is_traversable():
    """A 0.5 m box on flat ground seen from 2 m: the ground within a ball of the box's
    faces has tilted balls (they hold part of the face) but lies on the ground; before
    the slope gate 30-40 % of that strip was an obstacle. The box stays an obstacle."""
    pts, is_box = box_on_ground(6000, 3000, size=3.0, box=0.5, seed=9)
    r = score_cloud(Cloud.from_xyz(pts, origin=[2.0, 0.0, 1.0]), ScoreParams(up=(0, 0, 1)))
    foot = ~is_box & (np.abs(pts[:, :2]).max(axis=1) < 0.25 + 0.15)
    assert foot.sum() > 100
    assert (r.label[foot] == 1).mean() < 0.02
    assert (r.label[is_box & (pts[:, 2] > 0.05)] == 1).mean() > 0.97


def test_a_plane_has_no_slope_and_no_step_whatever_its_normals_orientation():
    rng = np.random.default_rng(0)
    xy = rng.uniform(-1, 1, (500, 2))
    tilt = math.radians(8.0)  # ground rising 8 degrees: below both limits
    pts = np.c_[xy, xy[:, 0] * math.tan(tilt)]
    for origin in ([0, 0, 1.0], [0, 0, -1.0]):  # seen from above and from below
        r = score_cloud(Cloud.from_xyz(pts, origin=origin), ScoreParams(up=(0, 0, 1)))
        np.testing.assert_allclose(r.parts["slope_deg"], 8.0, atol=1e-6)
        assert (r.label == 0).all()
        assert r.parts["step_m"].max() < 0.2 * math.tan(tilt) * 1.5 + 1e-9


def test_box_on_ground_flags_the_box_and_not_the_open_ground():
    pts, is_box = box_on_ground(1500, 600, size=3.0, box=0.5, seed=1)
    r = score_cloud(Cloud.from_xyz(pts, origin=[2.0, 0.0, 1.0]))
    far_ground = ~is_box & (np.abs(pts[:, :2]).max(axis=1) > 0.6)
    assert (r.label[far_ground] == 0).mean() > 0.99
    assert (r.label[is_box] == 1).mean() > 0.9
    assert r.up_from.startswith("ground plane")


def test_obstacles_cannot_tilt_the_ground_reference():
    """Ground tilted 12 degrees, a wall and a tall box holding 40 % of the points: the up
    found is the ground's within 1 degree, in a lidar frame (+z) and a camera frame (-y)."""
    rng = np.random.default_rng(2)
    xy = rng.uniform(-5, 5, (3000, 2))
    ground = np.c_[xy, 0.003 * rng.normal(size=3000)]
    wall = np.c_[np.full(1200, 3.0), rng.uniform(-5, 5, 1200), rng.uniform(0, 3, 1200)]
    box = np.c_[rng.uniform(-1, 0, 800), np.full(800, 1.0), rng.uniform(0, 2, 800)]
    pts = np.concatenate([ground, wall, box])
    a = math.radians(12.0)
    tilt = np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])
    true_up = tilt @ UP
    to_camera = np.array([[0, -1, 0], [0, 0, -1], [1, 0, 0.0]])  # x fwd -> z, z up -> -y
    sensor = np.array([-4.5, 0.0, 1.0])
    for frame in (np.eye(3), to_camera):
        p = (frame @ tilt @ (pts - sensor).T).T
        up, how = estimate_up(p, np.zeros(3))
        angle = math.degrees(math.acos(min(1.0, up @ (frame @ true_up))))
        assert angle < 1.0, (angle, how)


def test_georeferenced_tiles_use_z_and_translation_with_the_sensor_changes_nothing():
    pts = rough_ground(500, size=20.0, seed=6)
    up, how = estimate_up(pts + [5e5, 5e6, 300.0], np.zeros(3))
    assert up.tolist() == [0.0, 0.0, 1.0] and "georeferenced" in how
    a, _ = estimate_up(pts, np.array([0, 0, 2.0]))
    b, _ = estimate_up(pts + [5e5, 5e6, 300.0], np.array([5e5, 5e6, 302.0]))
    np.testing.assert_allclose(a, b, atol=1e-9)


def test_a_single_ring_is_unknown_not_an_obstacle():
    """Points on one circle (one lidar ring far away): no ball spreads in two directions."""
    t = np.linspace(0, 2 * np.pi, 400, endpoint=False)
    ring = np.c_[20 * np.cos(t), 20 * np.sin(t), np.full(400, -1.7)]
    r = score_cloud(Cloud.from_xyz(ring), ScoreParams(up=(0, 0, 1)))
    assert (r.label == -1).all() and np.isnan(r.score).all()


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31), offset=st.tuples(*[st.floats(-1e6, 1e6)] * 3))
def test_point_order_and_translation_do_not_change_the_labels(seed, offset):
    pts, _ = box_on_ground(400, 200, seed=seed % 7)
    origin = np.array([2.0, 0.5, 1.0])
    base = score_cloud(Cloud.from_xyz(pts, origin=origin))
    perm = np.random.default_rng(seed).permutation(len(pts))
    shuffled = score_cloud(Cloud.from_xyz(pts[perm], origin=origin))
    np.testing.assert_array_equal(shuffled.label, base.label[perm])
    np.testing.assert_allclose(shuffled.score, base.score[perm], rtol=0, atol=1e-9)
    off = np.array(offset)
    moved = score_cloud(Cloud.from_xyz(pts + off, origin=origin + off))
    same = moved.label == base.label
    assert same.mean() >= 0.995  # a point on a cell edge may move by one rounding
    np.testing.assert_allclose(moved.score[same], base.score[same], rtol=0, atol=1e-6)


def test_nan_points_thinning_and_order_change_at_most_one_percent(demo_cloud):
    """The bundled CamCube frame: dropping its NaN points, shuffling, and a 1 cm voxel
    downsample (one point per occupied voxel) change at most 1 % of the labels."""
    base = score_cloud(demo_cloud)
    valid = demo_cloud.valid
    pts = demo_cloud.xyz[valid]
    flat = score_cloud(Cloud.from_xyz(pts, origin=demo_cloud.origin))
    assert (flat.label != base.label[valid]).mean() <= 0.01
    key = np.floor(pts / 0.01).astype(np.int64)
    _, first = np.unique(key, axis=0, return_index=True)
    thin = score_cloud(Cloud.from_xyz(pts[first], origin=demo_cloud.origin))
    assert len(first) < 0.95 * len(pts)
    assert (thin.label != base.label[valid][first]).mean() <= 0.01


def test_support_normals_point_up():
    pts = rough_ground(400, seed=8)
    chosen, _ = grown_support(pts, 0.2, 0.8, 10, 0.05)
    n = support_normals(pts, chosen, UP)
    ok = np.isfinite(n).all(axis=1)
    assert ok.mean() > 0.9 and (n[ok] @ UP > 0).all()


def test_the_normals_and_slope_are_the_support_normals_and_the_smaller_slope():
    """``normals_and_slope``: the chosen supports' oriented normals exactly, and the
    smaller of the chosen and wider normals' slopes (np.fmin: NaN only where both are)."""
    pts, _ = box_on_ground(300, 120, seed=9)
    pts = np.r_[pts, [[40.0, 40.0, 0.0]]]  # a lone return: no support
    chosen, wider = grown_support(pts, 0.15, 1.2, 10, 0.05)
    normals, slope = normals_and_slope(pts, chosen, wider, UP)
    want = support_normals(pts, chosen, UP)
    np.testing.assert_array_equal(normals, want)
    both = np.fmin(slope_degrees(want, UP), slope_degrees(support_normals(pts, wider, UP), UP))
    np.testing.assert_array_equal(np.isnan(slope), np.isnan(both))
    assert np.isnan(slope).any() and np.isfinite(slope).mean() > 0.8
    np.testing.assert_allclose(slope, both, rtol=0, atol=1e-9)
    lone = chosen._replace(count=np.where(np.arange(len(pts)) % 2 == 0, 0.0, chosen.count))
    _, half = normals_and_slope(pts, lone, wider, UP)  # no chosen normal: the wider's slope
    wide = slope_degrees(support_normals(pts, wider, UP), UP)
    np.testing.assert_allclose(half[::2], wide[::2], rtol=0, atol=1e-9)


def test_the_parts_in_cube_order_are_the_parts_of_the_points_in_that_order():
    pts, _ = box_on_ground(300, 120, seed=10)
    kw = dict(r0=0.1, r_max=1.6, min_count=10, slope_limit=30.0, step_limit=0.2)
    parts, order = terrain_parts_in_cube_order(pts, UP, **kw)
    plain = terrain_parts(pts, UP, **kw)
    assert np.array_equal(np.sort(order), np.arange(len(pts)))
    for got, want in zip(parts, plain):
        np.testing.assert_array_equal(got, want[order])


@pytest.mark.parametrize("kwargs, message", [
    ({"slope_limit": 0.0}, "slope_limit must be in"),
    ({"step_limit": -1.0}, "step_limit must be in"),
    ({"support_radius": 1.0, "max_support_radius": 0.5}, "max_support_radius"),
    ({"support_points": 2}, "support_points must be in"),
    ({"up": (0, 0, 0)}, "up must be three finite numbers"),
    ({"radii": (0.2, 5.0)}, "scales and radii are the paper's radius rule"),
])
def test_bad_terrain_parameters_are_refused(kwargs, message):
    from tt3d.errors import ParameterError

    with pytest.raises(ParameterError, match=message):
        ScoreParams(**kwargs).validate()


def test_cli_limits_and_up_take_effect(tmp_path):
    """--slope-limit, --step-limit, --clearance and --up reach the score; --radii without a
    radius-rule method is refused with one line and exit 2, before anything is written."""
    from typer.testing import CliRunner

    from tt3d.cli import app

    pts, _ = box_on_ground(1500, 600, size=3.0, box=0.5, seed=1)
    src = tmp_path / "box.npy"
    np.save(src, pts)
    runner = CliRunner()

    def fraction(*opts):
        r = runner.invoke(app, ["score", str(src), "-o", str(tmp_path / "s.npz"), "--no-map",
                                "--json", "--force", *opts])
        assert r.exit_code == 0, r.output
        rec = json.loads(r.stdout)
        return rec["obstacle_fraction"], rec["params"]

    base, params = fraction()
    assert params["slope_limit"] == 30.0 and params["step_limit"] == 0.2
    assert params["clearance"] == 1.5
    lenient, params = fraction("--slope-limit", "89", "--step-limit", "5")
    assert params["slope_limit"] == 89.0 and params["step_limit"] == 5.0
    strict, _ = fraction("--step-limit", "0.01")
    assert lenient < base < strict
    _, params = fraction("--clearance", "0.3")
    assert params["clearance"] == 0.3
    _, params = fraction("--up", "0,0,1")
    assert params["up_used"] == [0.0, 0.0, 1.0] and params["up_from"] == "given"
    bad = runner.invoke(app, ["score", str(src), "-o", str(tmp_path / "r.npz"), "--radii",
                              "0.2,5"])
    assert bad.exit_code == 2 and "radius rule" in bad.stderr
    assert bad.stderr.count("\n") == 1 and not (tmp_path / "r.npz").exists()


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from([None, 0.5, 0.01]))
def test_the_ground_fit_samples_points_in_lexicographic_order(seed, lattice):
    """Its one-key shortcut gives np.lexsort's order, with ties in x (lattice) and without."""
    from tt3d.engine.ground import _coordinate_order

    rng = np.random.default_rng(seed)
    pts = rng.uniform(-3, 3, (500, 3))
    if lattice is not None:
        pts = np.round(pts / lattice) * lattice
    np.testing.assert_array_equal(pts[_coordinate_order(pts)],
                                  pts[np.lexsort((pts[:, 2], pts[:, 1], pts[:, 0]))])


def test_a_return_far_out_in_all_three_axes_is_unknown_and_changes_nothing_else():
    """One return 300 km away along x, y and z: 10^19 support cubes between it and the
    rest, more than one int64 key holds. The cubes' keys are packed, the rest scores as
    without it, the stray return has no surface."""
    rng = np.random.default_rng(0)
    pts = rng.uniform(-5, 5, (3000, 3)) * [1, 1, 0.01]
    alone = score_cloud(Cloud.from_xyz(pts, origin=[0, 0, 1.5]))
    stray = score_cloud(Cloud.from_xyz(np.r_[pts, [[3e5, 3e5, 3e5]]], origin=[0, 0, 1.5]))
    np.testing.assert_array_equal(stray.label[:-1], alone.label)
    np.testing.assert_array_equal(stray.score[:-1], alone.score)
    assert stray.label[-1] == -1


def test_coordinates_along_an_axis_are_numpys_three_products_bit_for_bit():
    """``terrain.along``: (x a0 + y a1) + z a2 row by row, the same bits as numpy's
    column expression, on a C-ordered array and on a strided view of one."""
    rng = np.random.default_rng(13)
    pts = rng.normal(size=(1000, 3)) * 1e3
    axis = np.array([0.3, -0.5, 0.81]) / np.linalg.norm([0.3, -0.5, 0.81])
    for p in (pts, pts[::3], np.asfortranarray(pts)):
        want = p[:, 0] * axis[0] + p[:, 1] * axis[1] + p[:, 2] * axis[2]
        np.testing.assert_array_equal(terrain.along(p, axis), want)
    assert terrain.along(np.zeros((0, 3)), axis).shape == (0,)


@pytest.mark.parametrize("grid", ["dense", "sorted"])
@pytest.mark.parametrize("name", ["box", "lattice", "ditch"])
def test_near_tall_matches_brute_force(name, grid, monkeypatch):
    """``near_tall`` on both grids against the twin's loop over pairs of points."""
    if grid == "sorted":
        monkeypatch.setattr(terrain, "DENSE_CELLS_PER_POINT", -(2**40))
    pts = _clouds()[name]
    e1, e2 = ground_axes(UP)
    env = ground_envelope(pts, UP, 0.2, 1.0, math.tan(math.radians(10)))
    for limit in (0.05, 0.2, 0.3):
        got = terrain.near_tall(env, env.step, limit, 0.2)
        np.testing.assert_array_equal(got, bf.near_tall(pts, UP, e1, e2, 0.2, env.step, limit))
    if name == "box":  # its 0.5 m box stands over the 0.2 m limit
        assert terrain.near_tall(env, env.step, 0.2, 0.2).any()


def _curb(height, n=6000, seed=3):
    """Flat ground 4 x 4 m with a straight curb of ``height`` m at x = 0 (a 45 degree face
    1 cm wide a centimetre of height: steep), dense returns on the face."""
    rng = np.random.default_rng(seed)
    xy = rng.uniform(-2, 2, (n, 2))
    z = np.where(xy[:, 0] > 0, height, 0.0) + 0.002 * rng.normal(size=n)
    face = np.c_[rng.uniform(-0.02, 0.02, n // 6), rng.uniform(-2, 2, n // 6),
                 rng.uniform(0.0, height, n // 6)]
    return np.concatenate([np.c_[xy, z], face])


@pytest.mark.parametrize("height,obstacle", [(0.12, False), (0.35, True)])
def test_a_steep_face_is_an_obstacle_only_as_part_of_something_taller(height, obstacle):
    """A curb lower than the step limit is rough ground: its steep face is traversable. A
    0.35 m curb's face is an obstacle down to its foot (points within 0.3 m stand over the
    step limit)."""
    pts = _curb(height)
    parts = terrain_parts(pts, UP, r0=0.1, r_max=1.6, min_count=10, slope_limit=30.0,
                          step_limit=0.2)
    face = (np.abs(pts[:, 0]) < 0.03) & (pts[:, 2] > 0.02) & (pts[:, 2] < height - 0.02)
    steep = face & (parts.slope > 30)
    assert steep.sum() > 50  # the face is steep either way
    called = parts.score[steep] > 1
    assert called.mean() > 0.95 if obstacle else called.mean() < 0.05


def _canopy(top=2.5, seed=4):
    """Flat ground 6 x 6 m seen from 1.5 m up, and a plate 1 x 6 m at ``top`` m over x 1..2
    with the ground under it seen too (a canopy over a trail)."""
    rng = np.random.default_rng(seed)
    ground = np.c_[rng.uniform(-3, 3, (6000, 2)), 0.003 * rng.normal(size=6000)]
    plate = np.c_[rng.uniform(1, 2, 1500), rng.uniform(-3, 3, 1500), np.full(1500, top)]
    return np.concatenate([ground, plate]), np.r_[np.zeros(6000, bool), np.ones(1500, bool)]


def test_points_over_the_clearance_are_overhead_and_the_map_draws_the_ground_under_them():
    """A canopy 2.5 m up is overhead for a 1.5 m robot: its points keep their obstacle label,
    tt3d_overhead says so, and the map's cells under it are traversable (the ground there
    decides); for a 3 m robot it is not overhead, and those cells are obstacles."""
    import tt3d

    pts, plate = _canopy()
    cloud = Cloud.from_xyz(pts, origin=[0.0, 0.0, 1.5])
    for clearance, over in ((1.5, True), (3.0, False)):
        r = tt3d.score(cloud, up=(0.0, 0.0, 1.0), clearance=clearance, threads=1)
        ov = r.parts["overhead"]
        assert ((ov[plate] == 1).mean() > 0.95) == over
        assert (ov[~plate] == 0).mean() > 0.99
        assert (r.label[plate] == 1).mean() > 0.95  # the canopy is still what it is
        grid = tt3d.top_down_map(cloud, r, cell=0.5)
        obstacle_cells = int((grid.label == 1).sum())  # the plate covers 24 cells of 0.5 m
        assert obstacle_cells <= 2 if over else obstacle_cells >= 20


def test_nothing_is_overhead_in_a_survey_seen_from_above():
    """A flat roof 4 m up in a georeferenced tile: from above its edge and an overhang look
    alike (its edge cells hold the ground beside the wall), so without a sensor nothing is
    overhead, and the roof stays an obstacle in the map too."""
    rng = np.random.default_rng(5)
    ground = np.c_[rng.uniform(-8, 8, (8000, 2)), np.zeros(8000)]
    ground = ground[(np.abs(ground[:, 0]) > 3) | (np.abs(ground[:, 1]) > 3)]
    roof = np.c_[rng.uniform(-3, 3, (3000, 2)), np.full(3000, 4.0)]
    r = score_cloud(Cloud.from_xyz(np.concatenate([ground, roof]), crs="EPSG:32632"),
                    ScoreParams(threads=1))
    assert (r.parts["overhead"][len(ground):] == 0).all()
    assert (r.label[len(ground):] == 1).mean() > 0.99
