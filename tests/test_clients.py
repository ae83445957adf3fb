"""tt3d's files as the field's own tools read them (issue 12): Open3D (legacy and tensor
readers), PCL's command-line tools, CloudCompare's command line, plyfile, pypcd4, laspy.
Each test skips cleanly where its client is absent."""

from __future__ import annotations

import os
import shutil
import subprocess

import numpy as np
import pytest

from tt3d import io
from tt3d.cloud import Cloud
from tt3d.engine.score import score_cloud
from tt3d.params import ScoreParams

CC = shutil.which("CloudCompare")
PCL = shutil.which("pcl_convert_pcd_ascii_binary")


def _frame(shape=(5, 8), far=0.0):
    """A scored cloud with invalid points and input fields of several types, among them a
    semantic ``label`` (as RELLIS-3D's) that tt3d's own label must not overwrite."""
    rng = np.random.default_rng(3)
    n = int(np.prod(shape))
    xyz = np.c_[rng.uniform(-1, 1, (n, 2)), 0.02 * rng.normal(size=n)] + far
    xyz[3] = np.nan
    xyz[[7, 11]] = 0.0  # two at the sensor origin (empty beams): invalid, never points
    fields = {"intensity": rng.uniform(0, 1, n).astype(np.float32),
              "ring": rng.integers(0, 128, n).astype(np.uint16),
              "label": rng.integers(0, 30, n).astype(np.int8)}
    cloud = Cloud.from_xyz(xyz.reshape(shape + (3,)),
                           {k: v.reshape(shape) for k, v in fields.items()},
                           origin=[0.0, 0.0, 0.0])
    return cloud, score_cloud(cloud, ScoreParams(method="paper", radii=(0.6, 5.0)))


def _valid_rows(cloud, result):
    return result.valid.reshape(-1)


# --- Open3D ------------------------------------------------------------------------------

@pytest.mark.parametrize("fmt", ["ply", "pcd"])
@pytest.mark.parametrize("shape", [(5, 8), (40,)])
def test_open3d_legacy_reads_points_without_phantoms(tmp_path, fmt, shape):
    o3d = pytest.importorskip("open3d")
    cloud, result = _frame(shape)
    io.save(tmp_path / f"o.{fmt}", cloud, result)
    pc = o3d.io.read_point_cloud(str(tmp_path / f"o.{fmt}"), remove_nan_points=False)
    pts = np.asarray(pc.points)
    ok = _valid_rows(cloud, result)
    finite = np.isfinite(pts).all(axis=1)
    assert finite.sum() == ok.sum()  # every valid point, and no invalid one as a point
    assert not (pts[finite] == 0).all(axis=1).any()  # nothing at the origin
    np.testing.assert_allclose(pts[finite], cloud.xyz.reshape(-1, 3)[ok], atol=1e-6)
    normals = np.asarray(pc.normals)[finite]  # PCD: normal_x ...; PLY: nx ...
    np.testing.assert_allclose(normals, result.normals.reshape(-1, 3)[ok], atol=1e-6)
    colours = np.asarray(pc.colors)[finite] * 255
    want = io.columns.scored_columns(cloud, result)
    np.testing.assert_allclose(colours, np.c_[want["red"], want["green"], want["blue"]][ok],
                               atol=0.51)


@pytest.mark.parametrize("fmt", ["ply", "pcd"])
def test_open3d_tensor_reads_every_field_by_name(tmp_path, fmt):
    o3d = pytest.importorskip("open3d")
    cloud, result = _frame()
    io.save(tmp_path / f"o.{fmt}", cloud, result)
    pc = o3d.t.io.read_point_cloud(str(tmp_path / f"o.{fmt}"))
    names = set(pc.point)
    score = "scalar_tt3d_score" if fmt == "ply" else "tt3d_score"
    label = "scalar_tt3d_label" if fmt == "ply" else "tt3d_label"
    assert {score, label, "intensity", "ring", "label"} <= names, names
    ok = result.valid.ravel() if fmt == "ply" else ...  # PLY vertices: the valid points
    got = pc.point[label].numpy().ravel()
    np.testing.assert_array_equal(got, result.label.ravel()[ok])
    np.testing.assert_array_equal(pc.point["label"].numpy().ravel(),
                                  cloud.fields["label"].ravel()[ok])  # the input's own label
    np.testing.assert_array_equal(pc.point["ring"].numpy().ravel(),
                                  cloud.fields["ring"].ravel()[ok])


def test_a_survey_frame_pcd_is_float64_and_said(tmp_path, caplog):
    """UTM coordinates need float64: written as F 8, with a note naming the file."""
    cloud, result = _frame((40,), far=500_000.0)
    with caplog.at_level("WARNING", logger="tt3d"):
        io.save(tmp_path / "o.pcd", cloud, result)
    assert "SIZE 8 8 8" in (tmp_path / "o.pcd").read_bytes()[:400].decode("ascii", "replace")
    assert any("o.pcd: coordinates written as float64" in r.getMessage()
               for r in caplog.records)
    back = io.load(tmp_path / "o.pcd")
    np.testing.assert_array_equal(back.xyz[result.valid], cloud.xyz[result.valid])


# --- PCL ---------------------------------------------------------------------------------

@pytest.mark.skipif(PCL is None, reason="PCL's pcl-tools are not installed")
@pytest.mark.parametrize("compress", [False, True])
def test_pcl_reads_our_pcd_binary_and_compressed(tmp_path, compress):
    cloud, result = _frame()
    io.save(tmp_path / "o.pcd", cloud, result, compress=compress)
    head = (tmp_path / "o.pcd").read_bytes()[:600]
    assert (b"DATA binary_compressed" in head) == compress
    run = subprocess.run([PCL, str(tmp_path / "o.pcd"), str(tmp_path / "a.pcd"), "0"],
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    back = io.load(tmp_path / "a.pcd")  # PCL's ascii rewrite
    assert back.shape == (5, 8)
    ok = result.valid
    np.testing.assert_allclose(back.xyz[ok], cloud.xyz[ok], rtol=1e-6)
    assert not np.isfinite(back.xyz[~ok]).any()
    np.testing.assert_allclose(back.fields["tt3d_score"], result.score, rtol=1e-5,
                               equal_nan=True)
    np.testing.assert_array_equal(back.fields["label"], cloud.fields["label"])


@pytest.mark.skipif(shutil.which("pcl_ply2pcd") is None, reason="pcl_ply2pcd not installed")
def test_pcl_keeps_the_width_and_height_of_an_organized_ply(tmp_path):
    cloud, result = _frame((5, 8))
    io.save(tmp_path / "o.ply", cloud, result)
    run = subprocess.run(["pcl_ply2pcd", str(tmp_path / "o.ply"), str(tmp_path / "o.pcd")],
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    head = (tmp_path / "o.pcd").read_bytes()[:800].decode("ascii", "replace")
    assert "WIDTH 8" in head and "HEIGHT 5" in head
    assert io.load(tmp_path / "o.pcd").shape == (5, 8)


def test_our_compressed_pcd_is_smaller_and_reads_back_equal(tmp_path):
    cloud, result = _frame((60, 80))
    io.save(tmp_path / "a.pcd", cloud, result)
    io.save(tmp_path / "b.pcd", cloud, result, compress=True)
    assert (tmp_path / "b.pcd").stat().st_size < (tmp_path / "a.pcd").stat().st_size
    a, b = io.load(tmp_path / "a.pcd"), io.load(tmp_path / "b.pcd")
    np.testing.assert_array_equal(a.xyz, b.xyz)
    assert all(np.array_equal(a.fields[k], b.fields[k], equal_nan=True) for k in a.fields)


def test_pypcd4_reads_our_compressed_pcd(tmp_path):
    pypcd4 = pytest.importorskip("pypcd4")
    cloud, result = _frame()
    io.save(tmp_path / "o.pcd", cloud, result, compress=True)
    pc = pypcd4.PointCloud.from_path(tmp_path / "o.pcd")
    assert "tt3d_score" in pc.fields and "ring" in pc.fields
    np.testing.assert_allclose(pc.numpy(("tt3d_score",))[:, 0], result.score.ravel(),
                               equal_nan=True)


# --- CloudCompare ------------------------------------------------------------------------

def _cloudcompare(tmp_path, name):
    run = subprocess.run([CC, "-SILENT", "-O", name, "-C_EXPORT_FMT", "ASC", "-ADD_HEADER",
                          "-SAVE_CLOUDS"], cwd=tmp_path, capture_output=True, text=True,
                         env={**os.environ, "QT_QPA_PLATFORM": "offscreen"}, timeout=120)
    assert run.returncode == 0, run.stdout + run.stderr
    (asc,) = tmp_path.glob(f"{name.rsplit('.', 1)[0]}_*.asc")
    header = asc.read_text().splitlines()[0].lstrip("/").split()
    return header, np.loadtxt(asc, comments="/", ndmin=2)


@pytest.mark.skipif(CC is None, reason="CloudCompare not installed")
def test_cloudcompare_sees_score_and_label_as_scalar_fields(tmp_path):
    cloud, result = _frame((40,))
    io.save(tmp_path / "o.ply", cloud, result)
    header, rows = _cloudcompare(tmp_path, "o.ply")
    assert {"tt3d_score", "tt3d_label", "intensity"} <= set(header), header
    ok = result.valid
    assert rows.shape[0] == ok.sum()  # the invalid points are not points at the origin
    np.testing.assert_allclose(rows[:, :3], cloud.xyz[ok], atol=1e-6)
    np.testing.assert_allclose(rows[:, header.index("tt3d_score")], result.score[ok],
                               rtol=1e-6)
    np.testing.assert_array_equal(rows[:, header.index("tt3d_label")], result.label[ok])


# --- plyfile -----------------------------------------------------------------------------

def test_plyfile_reads_the_organized_layout_and_types(tmp_path):
    plyfile = pytest.importorskip("plyfile")
    cloud, result = _frame((5, 8))
    io.save(tmp_path / "o.ply", cloud, result)
    ply = plyfile.PlyData.read(str(tmp_path / "o.ply"))
    assert ["num_cols 8", "num_rows 5"] == ply.obj_info
    v = ply["vertex"]
    ok = result.valid.ravel()
    assert v.count == ok.sum()  # only valid points are vertices
    assert v["scalar_tt3d_label"].dtype == np.int32  # char is not read by Open3D's tensor
    np.testing.assert_array_equal(v["label"], cloud.fields["label"].ravel()[ok])
    grid = ply["range_grid"]["vertex_indices"]  # each pixel's vertex, as Stanford's scans
    assert len(grid) == 40
    assert [len(g) for g in grid] == [int(k) for k in ok]
    np.testing.assert_array_equal(np.concatenate(list(grid)), np.arange(ok.sum()))


# --- laspy -------------------------------------------------------------------------------

WKT_32632 = ('PROJCS["WGS 84 / UTM zone 32N",GEOGCS["WGS 84",DATUM["WGS_1984",SPHEROID['
             '"WGS 84",6378137,298.257223563]],PRIMEM["Greenwich",0],UNIT["degree",'
             '0.0174532925199433]],PROJECTION["Transverse_Mercator"],PARAMETER['
             '"latitude_of_origin",0],PARAMETER["central_meridian",9],PARAMETER['
             '"scale_factor",0.9996],PARAMETER["false_easting",500000],PARAMETER['
             '"false_northing",0],UNIT["metre",1],AUTHORITY["EPSG","32632"]]')


def _survey_las(path, n=400, point_format=6, crs="wkt"):
    """An airborne-style LAS 1.4 tile: intensity, returns, classification, gps time, an
    extra dimension, the coordinate system as WKT (or GeoTIFF keys)."""
    laspy = pytest.importorskip("laspy")
    rng = np.random.default_rng(5)
    h = laspy.LasHeader(point_format=point_format, version="1.4")
    h.offsets = [512000.0, 5403000.0, 100.0]
    h.scales = [0.01, 0.01, 0.01]
    h.add_extra_dims([laspy.ExtraBytesParams(name="reflectance", type=np.float32,
                                             description="Reflectance dB"),
                      laspy.ExtraBytesParams(name="amplitude", type=np.int16,
                                             description="Amplitude, 0.01 dB",
                                             scales=np.array([0.01]),
                                             offsets=np.array([0.0]))])
    if crs == "wkt":
        h.global_encoding.wkt = True
        h.vlrs.append(laspy.vlrs.known.WktCoordinateSystemVlr(WKT_32632))
    else:
        keys = laspy.vlrs.known.GeoKeyDirectoryVlr()
        keys.parse_record_data(np.array([1, 1, 0, 2, 1024, 0, 1, 1, 3072, 0, 1, 32632],
                                        np.uint16).tobytes())
        h.vlrs.append(keys)
    las = laspy.LasData(h)
    x = rng.uniform(0, 40, n)
    y = rng.uniform(0, 40, n)
    z = 0.05 * x + rng.normal(0, 0.02, n)
    box = (np.abs(x - 20) < 3) & (np.abs(y - 20) < 3)
    z[box] += 2.0
    las.x, las.y, las.z = x + 512000.0, y + 5403000.0, z + 100.0
    las.intensity = rng.integers(0, 65535, n).astype(np.uint16)
    las.return_number = rng.integers(1, 3, n).astype(np.uint8)
    las.number_of_returns = np.full(n, 2, np.uint8)
    las.classification = np.where(box, 6, 2).astype(np.uint8)
    las.gps_time = np.linspace(1e5, 1e5 + 10, n)
    las.reflectance = rng.normal(size=n).astype(np.float32)
    las.amplitude = np.round(rng.uniform(-50, 50, n), 2)
    las.write(str(path))
    return laspy.read(str(path))


@pytest.mark.parametrize("crs", ["wkt", "geokeys"])
def test_convert_las_to_las_is_lossless_for_laspy(tmp_path, crs):
    laspy = pytest.importorskip("laspy")
    src = _survey_las(tmp_path / "tile.las", crs=crs)
    from tests.cli import tt3d

    run = tt3d("convert", tmp_path / "tile.las", tmp_path / "back.las")
    assert run.returncode == 0, run.stderr
    out = laspy.read(str(tmp_path / "back.las"))
    assert out.header.point_format.id == src.header.point_format.id
    assert list(out.point_format.dimension_names) == list(src.point_format.dimension_names)
    np.testing.assert_array_equal(out.header.scales, src.header.scales)
    np.testing.assert_array_equal(out.header.offsets, src.header.offsets)
    for name in src.point_format.dimension_names:
        np.testing.assert_array_equal(np.asarray(out[name]), np.asarray(src[name]), name)
    for a, b in zip(src.point_format.extra_dimensions, out.point_format.extra_dimensions):
        assert (a.name, np.dtype(a.dtype), a.description) == (b.name, np.dtype(b.dtype),
                                                              b.description)
        assert np.array_equal(a.scales, b.scales) and np.array_equal(a.offsets, b.offsets)
    assert out.header.point_format.size == src.header.point_format.size  # no wider records
    assert out.header.global_encoding.value == src.header.global_encoding.value
    kinds = {(v.user_id, v.record_id) for v in out.header.vlrs}
    assert ("LASF_Projection", 2112 if crs == "wkt" else 34735) in kinds
    assert io.load(tmp_path / "back.las").crs == ("EPSG:32632" if crs == "geokeys" else
                                                  WKT_32632)


def test_a_scored_las_keeps_standard_dimensions_and_adds_documented_extra_bytes(tmp_path):
    laspy = pytest.importorskip("laspy")
    src = _survey_las(tmp_path / "tile.las")
    from tests.cli import tt3d

    run = tt3d("score", tmp_path / "tile.las", "-o", tmp_path / "s.las", "--no-map")
    assert run.returncode == 0, run.stderr
    out = laspy.read(str(tmp_path / "s.las"))
    assert out.header.point_format.id == 7  # 6 plus the score colours
    for name in ("intensity", "classification", "return_number", "number_of_returns",
                 "gps_time", "reflectance"):
        np.testing.assert_array_equal(np.asarray(out[name]), np.asarray(src[name]), name)
    extra = {d.name: d for d in out.point_format.extra_dimensions}
    assert {"tt3d_score", "tt3d_label"} <= set(extra)
    assert extra["tt3d_score"].description.startswith("tt3d: ")
    assert set(np.unique(out.tt3d_label)) <= {-1, 0, 1}
    assert (np.asarray(out.return_number) >= 1).all()
    assert any((v.user_id, v.record_id) == ("LASF_Projection", 2112) for v in out.header.vlrs)


def test_a_scored_cloud_from_a_sensor_writes_valid_returns_to_las(tmp_path):
    laspy = pytest.importorskip("laspy")
    cloud, result = _frame((5, 8))
    io.save(tmp_path / "o.las", cloud, result)
    out = laspy.read(str(tmp_path / "o.las"))
    assert (np.asarray(out.return_number) == 1).all()
    assert (np.asarray(out.number_of_returns) == 1).all()
    assert "label" in out.point_format.dimension_names  # the input's label, by its name
    assert "tt3d_label" in out.point_format.dimension_names
    back = io.load(tmp_path / "o.las")
    assert back.shape == (5, 8)
    ok = result.valid  # LAS holds valid points only: the others read back as -1
    np.testing.assert_array_equal(back.fields["label"][ok], cloud.fields["label"][ok])
    assert (back.fields["label"][~ok] == -1).all()


def test_a_field_that_does_not_fit_its_standard_dimension_keeps_its_values(tmp_path):
    """KITTI's intensity is a float in 0..1; LAS intensity is uint16: it goes to an extra
    dimension and reads back as intensity."""
    cloud, result = _frame((40,))
    io.save(tmp_path / "o.las", cloud, result)
    back = io.load(tmp_path / "o.las")
    ok = result.valid
    np.testing.assert_array_equal(back.fields["intensity"][ok], cloud.fields["intensity"][ok])
