"""Visible ground (tt3d.engine.visible): a return seen through measured ground is not the
ground. The rule against its brute-force twin, and on scenes a sensor could have seen:
multipath returns under a sidewalk, ground under a canopy, the floor of a narrow pit."""

import math

import numpy as np
import pytest

from tests import bruteforce as bf
from tests.scenes import ditch, rough_ground
from tt3d.cloud import Cloud
from tt3d.engine import terrain, visible
from tt3d.engine.score import score_cloud
from tt3d.engine.terrain import ground_axes, ground_envelope
from tt3d.params import ScoreParams

RISE = math.tan(math.radians(10))
UP = np.array([0.0, 0.0, 1.0])


def flat_ground(x0=3.0, x1=7.0, half=2.0, spacing=0.1, seed=0):
    """(N, 3) a lidar's flat ground, jittered grid with 5 mm noise, x0..x1 by -half..half."""
    rng = np.random.default_rng(seed)
    x, y = np.meshgrid(np.arange(x0, x1, spacing), np.arange(-half, half, spacing))
    xy = np.c_[x.ravel(), y.ravel()] + rng.uniform(-0.02, 0.02, (x.size, 2))
    return np.c_[xy, 0.005 * rng.normal(size=len(xy))]


#: four multipath returns 0.5-0.6 m under the ground, within 0.2 m of each other (issue 39's
#: urban scan: beside a pole, remission 0)
STRAYS = np.array([[5.0, 0.0, -0.55], [5.1, 0.05, -0.5], [5.05, -0.1, -0.6],
                   [5.15, 0.12, -0.52]])
SENSOR = np.array([0.0, 0.0, 1.7])


def with_strays():
    return np.concatenate([flat_ground(), STRAYS])


def under_canopy():
    """Ground, and a plate 1.2 m up over x 4.5..5.5 whose underside the sensor's rays pass
    below on their way to the ground under it."""
    rng = np.random.default_rng(2)
    plate = np.c_[rng.uniform(4.5, 5.5, 400), rng.uniform(-0.5, 0.5, 400), np.full(400, 1.2)]
    return np.concatenate([flat_ground(), plate])


def narrow_pit():
    """Ground with a pit 0.6 m wide and 0.3 m deep across y at x 5.0..5.6, seen from 3 m
    up: its floor is lower than all of the ring around it, but seen over its near rim."""
    pts = flat_ground()
    inside = (pts[:, 0] > 5.0) & (pts[:, 0] < 5.6)
    pts[inside, 2] -= 0.3
    return pts


SCENES = {
    "strays": (with_strays, SENSOR),
    "canopy": (under_canopy, SENSOR),
    "pit": (narrow_pit, np.array([0.0, 0.0, 3.0])),
    "ditch": (lambda: ditch(600, seed=5), np.array([0.3, -3.0, 2.5])),
    "rough": (lambda: np.concatenate([rough_ground(500, size=3.0, seed=8),
                                      [[0.2, 0.1, -0.6], [-0.4, 0.3, -0.3]]]),
              np.array([-3.0, 0.5, 1.2])),
    # a lone low (8 m under the ground: terrain.lone_lows) beside a stray 0.6 m down
    "lone": (lambda: np.concatenate([rough_ground(500, size=3.0, seed=6),
                                     [[0.3, 0.2, -8.0], [0.32, 0.21, -0.6], [0.5, 0.2, -0.6]]]),
             np.array([-3.0, 0.0, 1.5])),
}


def _seen(pts, sensor, monkeypatch, grid="dense"):
    """The engine's seen-through mask for ``pts`` seen from ``sensor``, and its envelope."""
    if grid == "sorted":
        monkeypatch.setattr(terrain, "DENSE_CELLS_PER_POINT", -(2**40))
    got = {}
    real = visible.seen_through

    def record(*args):
        got["seen"] = real(*args)
        return got["seen"]

    monkeypatch.setattr(visible, "seen_through", record)
    env = ground_envelope(pts, UP, 0.2, 1.0, RISE, sensor=sensor)
    return got["seen"], env


@pytest.mark.parametrize("grid", ["dense", "sorted"])
@pytest.mark.parametrize("name", sorted(SCENES))
def test_seen_through_matches_brute_force(name, grid, monkeypatch):
    """The compiled rule and its envelope equal the twin's loops over every cell, on both
    grids (dense, and a survey's sorted keys), for a tilted up too."""
    make, sensor = SCENES[name]
    pts = make()
    seen, env = _seen(pts, sensor, monkeypatch, grid)
    e1, e2 = ground_axes(UP)
    np.testing.assert_array_equal(seen, bf.seen_through(pts, UP, e1, e2, 0.2, 1.0, RISE,
                                                        sensor))
    np.testing.assert_allclose(env.step, bf.step_height(pts, UP, e1, e2, 0.2, 1.0, RISE,
                                                        sensor), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(env.hollow, bf.hollow(pts, UP, e1, e2, 0.2, 1.0, RISE,
                                                        sensor))
    assert seen.any() == (name in ("strays", "rough", "lone"))


def test_seen_through_matches_brute_force_for_a_tilted_up():
    up = np.array([0.1, -0.2, 1.0]) / np.linalg.norm([0.1, -0.2, 1.0])
    pts = with_strays()
    e1, e2 = ground_axes(up)
    env = ground_envelope(pts, up, 0.2, 1.0, RISE, sensor=SENSOR)
    np.testing.assert_allclose(env.step, bf.step_height(pts, up, e1, e2, 0.2, 1.0, RISE,
                                                        SENSOR), rtol=0, atol=1e-12)


def test_the_strays_are_dropped_and_the_ground_around_them_is_ground(monkeypatch):
    """The four multipath returns are seen through the ground; without the rule they sink
    the envelope, and the sidewalk within a metre of them stands 'above' it."""
    pts = with_strays()
    seen, env = _seen(pts, SENSOR, monkeypatch)
    assert seen[-4:].all() and not seen[:-4].any()
    near = np.linalg.norm(pts[:-4, :2] - STRAYS[:, :2].mean(axis=0), axis=1) < 1.0
    assert np.abs(env.step[:-4][near]).max() < 0.05
    assert (env.step[-4:] < -0.4).all()  # the strays stay below the ground
    blind = ground_envelope(pts, UP, 0.2, 1.0, RISE)  # no sensor: no rule
    assert (blind.step[:-4][near] > 0.2).mean() > 0.3


def test_ground_under_a_canopy_and_a_pit_floor_seen_over_its_rim_are_kept(monkeypatch):
    for make, sensor in (SCENES["canopy"], SCENES["pit"]):
        seen, _ = _seen(make(), sensor, monkeypatch)
        assert not seen.any()


def test_the_default_score_applies_it_from_the_clouds_origin_and_not_in_a_world_frame():
    """score_cloud takes the sensor from the cloud's origin; a georeferenced cloud (a
    coordinate system named) has no sensor, and the strays' disc is then obstacle."""
    pts = with_strays()
    near = np.linalg.norm(pts[:, :2] - STRAYS[:, :2].mean(axis=0), axis=1) < 1.0
    near[-4:] = False
    params = ScoreParams(up=(0.0, 0.0, 1.0), threads=1)
    seen_from = score_cloud(Cloud.from_xyz(pts, origin=SENSOR), params)
    assert (seen_from.label[near] == 1).mean() < 0.02
    world = score_cloud(Cloud.from_xyz(pts, origin=SENSOR, crs="EPSG:32632"), params)
    assert (world.label[near] == 1).mean() > 0.3
    far = score_cloud(Cloud.from_xyz(pts, origin=SENSOR + [2e4, 0, 0]), params)
    np.testing.assert_array_equal(far.label, world.label)  # an origin 20 km off: no sensor


def test_ring_offsets_are_the_cells_04_to_1_m_away():
    du, dv, dist = visible.ring_offsets(0.2)
    assert dist.min() == pytest.approx(0.4) and dist.max() == pytest.approx(1.0)
    want = {(a, b) for a in range(-5, 6) for b in range(-5, 6)
            if 0.4 - 1e-9 <= 0.2 * math.hypot(a, b) <= 1.0 + 1e-9}
    assert set(zip(du.tolist(), dv.tolist())) == want
