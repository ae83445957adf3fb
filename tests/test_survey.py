"""Simulated survey tiles (issue 14's test data at scale): a function of the world and the
seed, never of the tiling; written as LAS/LAZ that laspy reads with its coordinate system."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tests.cli import tt3d
from tt3d.survey import BUILDING, GROUND, SurveySpec, obstacles_near, terrain, tile


def _kinds(obs):
    return sorted(zip(map(tuple, np.round(obs.centre, 9)), obs.kind.tolist()))


def test_the_world_does_not_depend_on_the_tiling():
    big = SurveySpec(seed=3, tile_m=100.0, density=2.0)
    small = SurveySpec(seed=3, tile_m=50.0, density=2.0)
    x, y = np.meshgrid(np.linspace(0, 100, 21), np.linspace(0, 100, 21))
    np.testing.assert_array_equal(terrain(big, x, y), terrain(small, x, y))
    whole = obstacles_near(big, 0, 0, 100, 100)
    parts = [obstacles_near(small, i * 50, j * 50, i * 50 + 50, j * 50 + 50)
             for i in (0, 1) for j in (0, 1)]
    assert len(whole.kind) > 0
    assert set(_kinds(whole)) == {o for p in parts for o in _kinds(p)}  # same objects


def test_a_building_across_a_tile_border_has_one_roof():
    spec = SurveySpec(seed=1, tile_m=40.0, density=4.0, buildings=3.0, rocks=0.0)
    a_xyz, a_kind = tile(spec, 0, 0)
    b_xyz, b_kind = tile(spec, 1, 0)
    obs = obstacles_near(spec, 0, 0, 80, 40)
    crossing = [k for k in range(len(obs.kind)) if obs.kind[k] == BUILDING
                and obs.centre[k, 0] - obs.half[k, 0] < 40 < obs.centre[k, 0] + obs.half[k, 0]
                and 0 < obs.centre[k, 1] < 40]
    if not crossing:
        pytest.skip("no building on the border with this seed")
    k = crossing[0]
    (cx, cy), (hx, hy) = obs.centre[k], obs.half[k]

    def roof(xyz, kind):
        on = (np.abs(xyz[:, 0] - cx) < hx) & (np.abs(xyz[:, 1] - cy) < hy)
        assert (kind[on] == BUILDING).all() and on.any()
        return xyz[on, 2]

    ra, rb = roof(a_xyz, a_kind), roof(b_xyz, b_kind)
    assert abs(ra.mean() - rb.mean()) < 4 * spec.noise_m
    assert ra.mean() > terrain(spec, np.array(cx), np.array(cy)) + 2.9


def test_tiles_are_laz_with_their_crs_truth_and_returns(tmp_path):
    laspy = pytest.importorskip("laspy")
    run = tt3d("simulate-survey", tmp_path / "s", "--tiles", "2x1", "--tile-m", "40",
               "--density", "5", "--json")
    assert run.returncode == 0, run.stderr
    rec = json.loads(run.stdout)
    assert rec["points"] == 2 * 40 * 40 * 5 and len(rec["outputs"]) == 2
    las = laspy.read(rec["outputs"][1])  # tile (1, 0)
    assert las.header.point_count == 8000
    assert las.header.parse_crs is not None
    wkt = next(v for v in las.header.vlrs if v.record_id == 2112)
    assert "32632" in bytes(wkt.record_data_bytes()).decode(errors="replace")
    assert set(np.unique(las.classification)) <= {2, 6, 64}
    np.testing.assert_array_equal(np.asarray(las.label), np.asarray(las.classification) != 2)
    assert (np.asarray(las.return_number) == 1).all()
    x = np.asarray(las.x) - 500000.0
    assert 40 <= x.min() and x.max() < 80  # the tile's own square, in UTM eastings
    from tt3d import io

    c = io.load(rec["outputs"][1])
    assert c.crs is not None and "32632" in c.crs


def test_the_same_seed_gives_the_same_bytes_and_another_seed_others(tmp_path):
    for name, seed in (("a", 0), ("b", 0), ("c", 1)):
        run = tt3d("simulate-survey", tmp_path / name, "--tiles", "1x1", "--tile-m", "20",
                   "--density", "4", "--seed", str(seed), "--to", "las", "-q")
        assert run.returncode == 0 and run.stdout == ""
    a, b, c = ((tmp_path / n / "tile_000_000.las").read_bytes() for n in "abc")
    assert a == b and a != c


def test_ground_points_lie_on_the_terrain(tmp_path):
    spec = SurveySpec(seed=2, tile_m=30.0, density=3.0, noise_m=0.0)
    xyz, kind = tile(spec, -1, 2)
    g = kind == GROUND
    np.testing.assert_allclose(xyz[g, 2], terrain(spec, xyz[g, 0], xyz[g, 1]), atol=0.15)
    assert (-30 <= xyz[:, 0]).all() and (xyz[:, 0] < 0).all()


@pytest.mark.parametrize(("args", "says"), [
    (["--tiles", "3"], "--tiles must be NXxNY"), (["--density", "0"], "--density"),
    (["--to", "ply"], "--to must be las or laz")])
def test_bad_survey_options_are_one_line(tmp_path, args, says):
    run = tt3d("simulate-survey", tmp_path / "s", *args)
    assert run.returncode == 2 and says in run.stderr
    assert len(run.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "s").exists()
