"""Map products robots and GIS load (issue 12): ROS map_server PGM + YAML, GeoTIFF in the
tile's coordinate system, a multi-layer NPZ grid; the map frame of world clouds and of 360
degree scans."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml

from tests.cli import tt3d
from tests.test_clients import _survey_las
from tt3d import io
from tt3d.engine.score import score_cloud
from tt3d.maps import ground_frame, top_down_map
from tt3d.params import MapOptions, ScoreParams

BOX = (512017.0, 512023.0, 5403017.0, 5403023.0)  # the tile's 6 m box (easting, northing)


@pytest.fixture(scope="module")
def tile(tmp_path_factory):
    folder = tmp_path_factory.mktemp("tile")
    _survey_las(folder / "tile.las", n=20000)
    return folder / "tile.las"


def _score(tile, tmp_path, map_name, *extra):
    run = tt3d("score", tile, "-o", tmp_path / "s.las", "--map", tmp_path / map_name, *extra)
    assert run.returncode == 0, run.stderr
    return tmp_path / map_name


def _in_box(e, n, margin):
    return (BOX[0] - margin <= e <= BOX[1] + margin) and (BOX[2] - margin <= n <= BOX[3] + margin)


def test_a_georeferenced_tile_gives_a_geotiff_in_its_own_coordinates(tile, tmp_path):
    rasterio = pytest.importorskip("rasterio")
    path = _score(tile, tmp_path, "m.tif", "--cell", "1")
    with rasterio.open(path) as src:
        assert src.crs.to_epsg() == 32632
        assert src.descriptions == ("max_score", "label", "mean_score", "obstacle_fraction",
                                    "count", "min_height", "max_height", "known_by")
        assert src.res == (1.0, 1.0)
        west, south, east, north = src.bounds
        assert west <= 512000.01 and east >= 512039.99 and south <= 5403000.01
        assert north >= 5403039.99 and west == np.floor(west)  # on whole cells of the grid
        label = src.read(2)
        count = src.read(5)
        rows, cols = np.nonzero(label == 1)
        assert len(rows)
        for r, c in zip(rows, cols):
            e, n = src.xy(r, c)  # the pixel's centre, in easting and northing
            assert _in_box(e, n, 1.5), (e, n)
        assert np.nansum(count) == 20000
        zmax = src.read(7)
    assert np.nanmax(zmax) == pytest.approx(100 + 0.05 * 23 + 2.0, abs=0.2)  # the box top


def test_a_map_server_map_places_obstacles_where_they_are(tile, tmp_path):
    path = _score(tile, tmp_path, "m.yaml", "--cell", "0.5")
    meta = yaml.safe_load(path.read_text())
    assert set(meta) == {"image", "resolution", "origin", "negate", "occupied_thresh",
                         "free_thresh", "mode"}
    assert meta["resolution"] == 0.5 and meta["negate"] == 0 and len(meta["origin"]) == 3
    raw = (tmp_path / meta["image"]).read_bytes()
    head = raw.split(b"\n", 4)
    assert head[0] == b"P5" and head[3] == b"255"
    cols, rows = map(int, head[2].split())
    pixels = np.frombuffer(head[4], np.uint8).reshape(rows, cols)
    assert set(np.unique(pixels)) <= {0, 205, 254}
    occ = (255 - pixels.astype(float)) / 255  # map_server, negate 0
    occupied = occ > meta["occupied_thresh"]
    free = occ < meta["free_thresh"]
    assert occupied.any() and free.sum() > occupied.sum()
    x0, y0, _ = meta["origin"]  # the lower-left pixel's corner
    for r, c in zip(*np.nonzero(occupied)):
        e = x0 + (c + 0.5) * meta["resolution"]
        n = y0 + (rows - 1 - r + 0.5) * meta["resolution"]
        assert _in_box(e, n, 1.0), (e, n)


def test_the_npz_layers_equal_a_brute_force_grid(tmp_path):
    rng = np.random.default_rng(2)
    xyz = np.c_[rng.uniform(0, 6, (900, 2)), rng.normal(0, 0.02, 900)]
    xyz[:40, 2] += 0.8
    xyz[5] = np.nan
    from tt3d.cloud import Cloud

    cloud = Cloud.from_xyz(xyz, origin=[3, 3, 1.5])
    result = score_cloud(cloud, ScoreParams(method="slope"))
    t = top_down_map(cloud.xyz, result.score, result.valid, cloud.origin, result.threshold,
                     0.5, np.array([0.0, 0.0, 1.0]))
    from tt3d.io.mapfiles import write_map

    write_map(tmp_path / "m.npz", t)
    z = np.load(tmp_path / "m.npz")
    rows, cols = z["max_score"].shape
    # the definition, point by point: which cell holds each valid point
    a = xyz @ t.frame.right
    b = xyz @ t.frame.forward
    west, north = z["west_north"]
    want = {k: np.full((rows, cols), np.nan) for k in ("max", "mean", "frac", "lo", "hi")}
    count = np.zeros((rows, cols), int)
    cells = {}
    for k in np.flatnonzero(result.valid):
        c = min(int((a[k] - west) / t.cell), cols - 1)
        r = min(int((north - b[k]) / t.cell), rows - 1)
        cells.setdefault((r, c), []).append(k)
    for (r, c), ks in cells.items():
        count[r, c] = len(ks)
        s = result.score[ks]
        s = s[np.isfinite(s)]
        h = xyz[ks] @ t.frame.up
        want["lo"][r, c], want["hi"][r, c] = h.min(), h.max()
        if len(s):
            want["max"][r, c], want["mean"][r, c] = s.max(), s.mean()
            want["frac"][r, c] = (s > result.threshold).mean()
    np.testing.assert_array_equal(z["count"], count)
    for key, name in (("max", "max_score"), ("mean", "mean_score"),
                      ("frac", "obstacle_fraction"), ("lo", "min_height"),
                      ("hi", "max_height")):
        np.testing.assert_allclose(z[name], want[key], rtol=1e-6, atol=1e-6, equal_nan=True,
                                   err_msg=name)
    assert json.loads(str(z["sidecar"]))["cell_m"] == 0.5


def test_a_world_cloud_is_mapped_gravity_aligned_and_a_sensor_cloud_in_its_ground(tile):
    cloud = io.load(tile)
    result = score_cloud(cloud, ScoreParams())
    from tt3d.frame import draw_map

    t = draw_map(cloud, result, MapOptions(cell=1.0))
    np.testing.assert_array_equal(t.frame.up, [0, 0, 1])
    np.testing.assert_array_equal(t.frame.right, [1, 0, 0])
    assert t.crs is not None and "32632" in t.crs
    given = draw_map(cloud, result, MapOptions(cell=1.0, up=(0.0, 0.1, 1.0)))
    assert given.frame.method == "given (--up)"


@pytest.mark.parametrize("tilt_deg", [-0.1, 0.0, 0.1, 2.0])
def test_a_360_degree_scan_keeps_its_map_axes_when_tilted(tilt_deg):
    """The sensor's forward axis (+x) stays the map's forward: a small tilt of the scan
    never turns the map by 90 degrees (it did, choosing the world axis nearest the ground)."""
    rng = np.random.default_rng(4)
    ang = rng.uniform(0, 2 * np.pi, 4000)
    rad = rng.uniform(3, 20, 4000)
    pts = np.c_[rad * np.cos(ang), rad * np.sin(ang), np.full(4000, -1.7)]
    t = np.radians(tilt_deg)
    for rot in (np.array([[1, 0, 0], [0, np.cos(t), -np.sin(t)], [0, np.sin(t), np.cos(t)]]),
                np.array([[np.cos(t), 0, np.sin(t)], [0, 1, 0], [-np.sin(t), 0, np.cos(t)]])):
        frame = ground_frame(pts @ rot.T, np.zeros(3), None)
        assert frame.forward @ [1, 0, 0] > 0.99, frame.forward
        assert abs(frame.up @ [0, 0, 1]) > 0.99


def test_a_map_suffix_no_product_has_is_refused_before_any_work(tile, tmp_path):
    run = tt3d("score", tile, "-o", tmp_path / "s.las", "--map", tmp_path / "m.jpg")
    assert run.returncode == 1
    assert "m.jpg: a map path ends in .png" in run.stderr and len(
        run.stderr.strip().splitlines()) == 1
    assert list(tmp_path.iterdir()) == []


def test_the_map_goes_beside_the_scored_cloud(tile, tmp_path):
    (tmp_path / "out").mkdir()
    run = tt3d("score", tile, "-o", tmp_path / "out" / "s.las")
    assert run.returncode == 0, run.stderr
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == [
        "s.las", "s.map.json", "s.map.npy", "s.map.png"]


def test_a_spinning_lidar_scan_gives_a_map_server_map(tmp_path):
    """KITTI's HDL-64E scan, defaults: the map's origin and size hold every scored point,
    and the cells the PNG grid calls obstacles are the PGM's occupied pixels."""
    from tests.conftest import shared_file

    scan = shared_file("kitti/kitti_seq00_000000_patchworkpp.bin")
    run = tt3d("score", scan, "-o", tmp_path / "s.ply", "--map", tmp_path / "m.yaml")
    assert run.returncode == 0, run.stderr
    again = tt3d("score", scan, "-o", tmp_path / "s2.ply", "--map", tmp_path / "m.png")
    assert again.returncode == 0, again.stderr
    meta = yaml.safe_load((tmp_path / "m.yaml").read_text())
    raw = (tmp_path / meta["image"]).read_bytes().split(b"\n", 4)
    cols, rows = map(int, raw[2].split())
    pixels = np.frombuffer(raw[4], np.uint8).reshape(rows, cols)
    grid = np.load(tmp_path / "m.npy")
    side = json.loads((tmp_path / "m.json").read_text())
    assert grid.shape == (rows, cols) and meta["resolution"] == side["cell_m"]
    occupied = grid > side["threshold"]
    np.testing.assert_array_equal(pixels == 0, occupied)
    # the PNG's grid keeps scores only: the cells free by ray are NaN there, free in the PGM
    assert side["free_by_ray"] > 0
    np.testing.assert_array_equal(pixels == 205, np.isnan(grid) & (pixels != 254))
    assert int((np.isnan(grid) & (pixels == 254)).sum()) == side["free_by_ray"]
    right = np.array(side["col_axis"])
    forward = -np.array(side["row_axis"])
    corner = np.array(side["corner"])
    assert meta["origin"][0] == pytest.approx(corner @ right)
    assert meta["origin"][1] == pytest.approx(corner @ forward - rows * side["cell_m"])


@pytest.mark.parametrize("tilt_deg", [0.0, 6.0])
def test_a_map_server_map_in_the_sensor_frame(tmp_path, tilt_deg):
    """--map-server-frame sensor: each pixel's centre, placed by the YAML's origin and yaw
    as map_server places it, lands on its cell's centre in the scan's own x-y (exact for
    a level ground; within cos(tilt) of the distances on a tilted one)."""
    from tests.test_freespace import _lidar_with_a_wall
    from tt3d.cloud import Cloud
    from tt3d.frame import draw_map

    cloud, _ = _lidar_with_a_wall()
    t = np.radians(tilt_deg)
    pitch = np.array([[np.cos(t), 0, np.sin(t)], [0, 1, 0], [-np.sin(t), 0, np.cos(t)]])
    cloud = Cloud.from_xyz((cloud.xyz - cloud.origin) @ pitch.T, origin=np.zeros(3))
    result = score_cloud(cloud, ScoreParams())
    m = draw_map(cloud, result, MapOptions(cell=0.25, map_server_frame="sensor"))
    from tt3d.io import rosmap

    rosmap.write(tmp_path / "m.yaml", m)
    meta = yaml.safe_load((tmp_path / "m.yaml").read_text())
    x0, y0, yaw = meta["origin"]
    assert abs(yaw + np.pi / 2) < 0.02  # columns run along the map's right: -y
    rows, cols = m.label.shape
    rot = np.array([[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]])
    for r, c in ((0, 0), (rows - 1, cols - 1), (rows // 2, 3)):
        i, j = c, rows - 1 - r  # map_server's pixel (i, j) from the lower left
        at = np.array([x0, y0]) + rot @ (np.array([i + 0.5, j + 0.5]) * meta["resolution"])
        centre = m.corner + (c + 0.5) * m.cell * m.frame.right - (r + 0.5) * m.cell * \
            m.frame.forward
        reach = np.linalg.norm(centre[:2] - np.array([x0, y0]))
        assert np.linalg.norm(at - centre[:2]) <= 1e-9 + reach * (1 - np.cos(t)) * 1.01
    ground = draw_map(cloud, result, MapOptions(cell=0.25))
    rosmap.write(tmp_path / "g.yaml", ground)
    assert yaml.safe_load((tmp_path / "g.yaml").read_text())["origin"][2] == 0.0
