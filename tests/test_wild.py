"""Files from the wild (issue 25): other projects' test files (``tests/data/wild``, their
origin in its README) read as their reference reader reads them, written back without a
point or a dimension lost; points at (0, 0, 0) are points unless the format says they are
not; x, y, z in any case; bare ROS 2 storage files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import tt3d as api
from tests.cli import tt3d

WILD = Path(__file__).parent / "data" / "wild"
LAS = sorted(p for p in WILD.iterdir() if p.suffix in (".las", ".laz"))
#: files the reference reader refuses too, and the words of tt3d's one line
REFUSED = {"pdal_simple-laszip-compressor-version-1.2r0.laz": "LAZ decoder (lazrs) failed"}


def _laspy(path):
    import laspy

    return laspy.read(path)


def _dims(las) -> dict:
    return {d: np.asarray(las[d]) for d in las.point_format.dimension_names
            if d not in ("X", "Y", "Z")}


@pytest.mark.parametrize("path", [p for p in LAS if p.name not in REFUSED], ids=lambda p: p.name)
def test_las_is_read_as_laspy_reads_it(path):
    ref = _laspy(path)
    cloud = api.read(path)
    assert cloud.shape == (len(ref.points),)
    assert np.array_equal(cloud.xyz, np.c_[ref.x, ref.y, ref.z])
    assert cloud.valid.all()  # a point at (0, 0, 0) is a point in LAS
    for name, values in _dims(ref).items():
        assert np.array_equal(np.asarray(cloud.fields[name]), values,
                              equal_nan=values.dtype.kind == "f"), name


@pytest.mark.parametrize("path", [p for p in LAS if p.name not in REFUSED], ids=lambda p: p.name)
def test_convert_of_las_keeps_every_point_and_dimension(path, tmp_path):
    out = tmp_path / f"c{path.suffix}"
    run = tt3d("convert", path, out, "-q")
    assert run.returncode == 0, run.stderr
    ref, got = _laspy(path), _laspy(out)
    assert len(got.points) == len(ref.points)
    assert np.array_equal(np.c_[got.x, got.y, got.z], np.c_[ref.x, ref.y, ref.z])
    mine = _dims(got)
    for name, values in _dims(ref).items():
        assert name in mine and mine[name].shape == values.shape, name
        assert np.array_equal(mine[name], values, equal_nan=values.dtype.kind == "f"), name
    assert not any(v.user_id == "copc" for v in [*got.vlrs, *(got.evlrs or [])])


@pytest.mark.parametrize("path", [p for p in LAS if p.name not in REFUSED], ids=lambda p: p.name)
def test_las_scored_and_written_as_las_keeps_its_points(path, tmp_path):
    out = tmp_path / f"s{path.suffix}"
    run = tt3d("score", path, "-o", out, "--no-map", "-q")
    assert run.returncode == 0, run.stderr
    got = _laspy(out)
    assert len(got.points) == len(_laspy(path).points)
    assert "tt3d_label" in got.point_format.dimension_names


def test_las_1_0_is_written_as_the_nearest_version_with_a_note(tmp_path):
    run = tt3d("convert", WILD / "pdal_1.0_0.las", tmp_path / "c.las")
    assert run.returncode == 0, run.stderr
    assert "LAS 1.0 written as LAS 1.1" in run.stderr
    assert str(_laspy(tmp_path / "c.las").header.version) == "1.1"


@pytest.mark.parametrize("name", sorted(REFUSED))
@pytest.mark.parametrize("command", ["info", "score", "convert", "tiles"])
def test_a_file_its_codec_cannot_read_is_one_line(name, command, tmp_path, capfd):
    args = {"info": [], "score": ["-o", tmp_path / "s.ply"], "convert": [tmp_path / "c.las"],
            "tiles": ["-o", tmp_path / "t", "--workers", "1"]}[command]
    run = tt3d(command, WILD / name, *args)
    err = run.stderr + capfd.readouterr().err  # what Rust prints goes to the real stderr
    assert run.returncode == 1
    assert err.count("\n") == 1 and REFUSED[name] in err and "panicked" not in err, err
    assert not [p for p in tmp_path.rglob("*") if p.is_file()]


@pytest.mark.parametrize("name", ["pdal_utm17_space.pcd", "pdal_utm17_comma.pcd"])
def test_pcd_with_upper_case_fields_or_commas_is_read(name):
    import pypcd4

    cloud = api.read(WILD / name)
    space = pypcd4.PointCloud.from_path(WILD / "pdal_utm17_space.pcd")
    ref = np.c_[space.pc_data["X"], space.pc_data["Y"], space.pc_data["Z"]].astype(np.float64)
    assert np.array_equal(cloud.xyz, ref)
    assert set(cloud.fields) == set()  # X, Y, Z are the coordinates, not fields


def test_upper_case_coordinates_are_read_in_every_format_that_names_fields(tmp_path):
    rng = np.random.default_rng(0)
    pts = rng.uniform(0, 1, (20, 3))
    table = np.zeros(20, [("X", "<f8"), ("Y", "<f8"), ("Z", "<f8"), ("Intensity", "<f4")])
    table["X"], table["Y"], table["Z"] = pts.T
    table["Intensity"] = np.arange(20)
    np.save(tmp_path / "s.npy", table)
    from plyfile import PlyData, PlyElement

    PlyData([PlyElement.describe(table, "vertex")]).write(str(tmp_path / "s.ply"))
    for name in ("s.npy", "s.ply"):
        cloud = api.read(tmp_path / name)
        assert np.array_equal(cloud.xyz, pts), name
        assert np.array_equal(cloud.fields["Intensity"], np.arange(20)), name  # as written


def test_a_field_set_naming_an_axis_twice_in_two_cases_is_refused(tmp_path):
    table = np.zeros(5, [("x", "<f8"), ("X", "<f8"), ("y", "<f8"), ("Z", "<f8")])
    np.save(tmp_path / "t.npy", table)
    with pytest.raises(api.InputError, match="no x, y, z"):
        api.read(tmp_path / "t.npy")


# --- points at the origin ----------------------------------------------------------------
@pytest.mark.parametrize("suffix", [".ply", ".pcd", ".npy", ".las", ".npz"])
def test_a_point_at_the_origin_is_a_point_in_a_point_set(suffix, tmp_path):
    pts = np.r_[np.zeros((1, 3)), np.random.default_rng(1).uniform(1, 2, (9, 3))]
    api.write(tmp_path / f"p{suffix}", pts)
    cloud = api.read(tmp_path / f"p{suffix}")
    assert cloud.valid.all() and np.allclose(cloud.xyz, pts, atol=1e-6)  # float32 in PLY, PCD
    run = tt3d("convert", tmp_path / f"p{suffix}", tmp_path / f"c{suffix}", "-q")
    assert run.returncode == 0
    assert api.read(tmp_path / f"c{suffix}").size == 10


def test_the_origin_means_no_return_in_organized_frames_and_kitti_scans(tmp_path):
    frame = np.random.default_rng(2).uniform(1, 2, (4, 5, 3))
    frame[1, 2] = 0.0
    assert api.as_cloud(frame).valid.sum() == 19  # a depth or range frame's empty pixel
    scan = np.c_[np.random.default_rng(3).uniform(1, 2, (8, 3)), np.ones(8)].astype("<f4")
    scan[3, :3] = 0.0
    scan.tofile(tmp_path / "s.bin")
    assert api.read(tmp_path / "s.bin").valid.sum() == 7  # KITTI: zeros are no return
    assert api.as_cloud(frame.reshape(-1, 3)).valid.all()  # the same points as a set


# --- bare ROS 2 storage files ------------------------------------------------------------
@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_a_bare_ros2_storage_file_is_read_without_its_metadata(storage, tmp_path):
    from rosbags.rosbag2 import StoragePlugin, Writer

    from tests.rosbags_util import TS, cloud_msg

    xyzi = np.random.default_rng(4).uniform(1, 2, (3, 4, 4)).astype(np.float32)
    plugin = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}[storage]
    with Writer(tmp_path / "bag", version=8, storage_plugin=plugin) as w:
        c = w.add_connection("/points", "sensor_msgs/msg/PointCloud2", typestore=TS)
        w.write(c, 1000, TS.serialize_cdr(cloud_msg(xyzi), "sensor_msgs/msg/PointCloud2"))
    (stored,) = [p for p in (tmp_path / "bag").iterdir() if p.suffix in (".mcap", ".db3")]
    bare = tmp_path / f"alone{stored.suffix}"
    stored.rename(bare)
    cloud = api.read(f"{bare}:/points")
    assert cloud.shape == (3, 4) and np.allclose(cloud.xyz, xyzi[..., :3])
    run = tt3d("info", bare)
    assert run.returncode == 0 and "/points" in run.stdout
