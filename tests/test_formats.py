"""The formats of issue 4: depth images and ToF frames through camera models, .bin, text,
structured NPZ; every real file of ../shared/data (skipped where it is absent)."""

import json

import numpy as np
import pytest

from tests.conftest import SHARED, shared_file
from tt3d import io
from tt3d.camera import CameraModel, distort, load_camera, undistort
from tt3d.errors import InputError, ParameterError
from tt3d.io.options import ReadOptions
from tt3d.tof import ToFCleaning, clean, flying_pixels

NO_FLYING = ReadOptions(cleaning=ToFCleaning(flying=0))


def _opts(data_dir, **kw):
    return ReadOptions(camera=str(data_dir / "tiny_camera.yaml"), **kw)


@pytest.mark.parametrize("depth", ["radial", "z"])
@pytest.mark.parametrize("dist", [(), (-0.3, 0.08, 0.001, -0.002, 0.0),
                                  (0.5, -0.02, -0.003, 0.001, 0.9, 0.09, -0.01, 0.0)])
def test_depth_image_of_a_plane_backprojects_to_the_plane(depth, dist):
    cam = CameraModel(64, 48, 50.0, 52.0, 31.2, 24.7, dist, depth)
    normal, offset = np.array([0.1, -0.3, 1.0]), 2.5  # plane n . p = offset
    normal = normal / np.linalg.norm(normal)
    rays = cam.rays()
    t = offset / (rays @ normal)  # the ray (x, y, 1) hits the plane at t * ray
    hit = rays * t[..., None]
    image = np.linalg.norm(hit, axis=-1) if depth == "radial" else hit[..., 2]
    pts = cam.backproject(image)
    assert np.abs(pts @ normal - offset).max() < 1e-3  # the 1 mm; in fact ~1e-12
    np.testing.assert_allclose(pts, hit, atol=1e-9)
    # independent of rays(): projecting the points lands on the pixel centres
    x, y = distort(pts[..., 0] / pts[..., 2], pts[..., 1] / pts[..., 2], dist)
    u, v = np.meshgrid(np.arange(64.0), np.arange(48.0))
    np.testing.assert_allclose(x * cam.fx + cam.cx, u, atol=1e-6)
    np.testing.assert_allclose(y * cam.fy + cam.cy, v, atol=1e-6)


def test_undistort_inverts_distort():
    rng = np.random.default_rng(0)
    x, y = rng.uniform(-0.5, 0.5, (2, 1000))
    k = (-0.487, 0.554, 0.001, -0.001, 0.0)
    xu, yu = undistort(*distort(x, y, k), k)
    np.testing.assert_allclose(np.c_[xu, yu], np.c_[x, y], atol=1e-12)


def test_presets_and_bad_camera(tmp_path):
    assert load_camera("camcube2").width == 204 and load_camera("camcube3").fx == 273.1
    assert load_camera("camcube2").depth == "radial" and load_camera("camcube3").max_range == 7.5
    with pytest.raises(ParameterError, match="camcube2"):
        load_camera("kinect9")
    (tmp_path / "c.yaml").write_text("width: 8\nheight: [oops\n")
    with pytest.raises(InputError, match="camera file is not valid yaml"):
        load_camera(str(tmp_path / "c.yaml"))
    (tmp_path / "d.yaml").write_text("width: 8\nheight: 6\nfx: 10\n")
    with pytest.raises(InputError, match="lacks or mangles a key"):
        load_camera(str(tmp_path / "d.yaml"))


def test_depth_png_with_camera_and_cleaning(data_dir):
    c = io.load(data_dir / "tiny_depth.png", opts=_opts(data_dir))
    assert c.shape == (6, 8) and c.meta["camera"]["depth"] == "z"
    assert c.meta["cleaning"] == {"flying": 6}  # the mixed column, no other step applies
    assert np.isnan(c.xyz[:, 4]).all() and not c.valid[0, 0]
    np.testing.assert_allclose(c.xyz[1, 1], [(1 - 3.5) * 2 / 10, (1 - 2.5) * 2 / 10, 2.0])
    c = io.load(data_dir / "tiny_depth.png", opts=_opts(data_dir, cleaning=ToFCleaning(
        flying=0, max_range=2.8)))
    assert c.meta["cleaning"] == {"max_range": 18}  # the 3 m columns
    assert int(c.valid.sum()) == 48 - 1 - 18


def test_depth_image_needs_a_camera(data_dir):
    with pytest.raises(InputError, match="needs its intrinsics: give camera"):
        io.load(data_dir / "tiny_depth.png")


def test_tof_npz_frame_flags_amplitude(data_dir):
    opts = _opts(data_dir, cleaning=ToFCleaning(min_amplitude=10, flying=0))
    c = io.load(data_dir / "tiny_tof.npz", opts=opts)
    assert c.meta["cleaning"] == {"flags": 1, "amplitude": 8}
    assert c.fields["amplitude"].shape == (6, 8) and not c.valid[2, 1]
    assert int(c.valid.sum()) == 48 - 1 - 1 - 8


def test_raw_frame_needs_shape_and_size(data_dir):
    with pytest.raises(InputError, match="give shape HxW"):
        io.load(data_dir / "tiny_frame.raw", opts=_opts(data_dir))
    with pytest.raises(InputError, match="shape 4x10 needs 160 bytes of float32, the file "
                                         "has 192"):
        io.load(data_dir / "tiny_frame.raw", opts=_opts(data_dir, shape=(4, 10)))
    c = io.load(data_dir / "tiny_frame.raw", opts=_opts(data_dir, shape=(6, 8),
                                                       cleaning=ToFCleaning(flying=0)))
    assert c.shape == (6, 8) and int(c.valid.sum()) == 47


def test_flying_pixels_and_clean_counts():
    d = np.tile(np.r_[np.full(5, 1.0), 1.5, np.full(5, 2.0)], (5, 1))
    assert flying_pixels(d, 0.05)[:, 5].all() and flying_pixels(d, 0.05).sum() == 5
    assert not flying_pixels(np.tile(np.linspace(1, 2, 11), (5, 1)), 0.05).any()
    _, report = clean(d, None, None, ToFCleaning(), camera_max_range=None)
    assert report == {"flying": 5}


def test_kitti_bin_text_and_columns(data_dir):
    c = io.load(data_dir / "tiny_kitti.bin")
    assert c.shape == (5,) and int(c.valid.sum()) == 4 and "intensity" in c.fields
    with pytest.raises(InputError, match="not whole rows of 4 float32"):
        io.load(data_dir / "tiny_kitti_truncated.bin")
    six = io.load(data_dir / "tiny_kitti.bin", opts=ReadOptions(columns=("x", "y", "z", "i")))
    assert six.fields["i"][1] == pytest.approx(0.25)
    a = io.load(data_dir / "tiny_header.csv")
    b = io.load(data_dir / "tiny_plain.xyz")
    np.testing.assert_allclose(a.xyz, c.xyz)
    np.testing.assert_allclose(b.xyz, c.xyz)
    assert set(a.fields) == {"intensity"} and set(b.fields) == {"c3"}
    with pytest.raises(InputError, match="not a number"):
        io.load(data_dir / "bad_text.xyz")


def test_shape_organizes_flat_clouds(data_dir):
    c = io.load(data_dir / "tiny_header.csv", opts=ReadOptions(shape=(5, 1)))
    assert c.shape == (5, 1) and c.fields["intensity"].shape == (5, 1)
    with pytest.raises(InputError, match="needs 6 points"):
        io.load(data_dir / "tiny_header.csv", opts=ReadOptions(shape=(2, 3)))


@pytest.mark.parametrize("fmt", sorted(io.CLOUD_WRITERS))
def test_convert_round_trips_organized(tmp_path, data_dir, fmt):
    src = data_dir / "rgb_compressed.pcd"
    from tests.cli import tt3d

    run = tt3d("convert", src, tmp_path / f"o.{fmt}", "--json")
    assert run.returncode == 0, run.stderr
    assert json.loads(run.stdout)["shape"] == [30, 40]
    a, b = io.load(src), io.load(tmp_path / f"o.{fmt}")
    assert b.shape == (30, 40)
    # LAS and PLY keep the valid points only (PLY: a range grid says where they were)
    ok = a.valid if fmt in ("las", "ply") else np.ones(a.shape, bool)
    np.testing.assert_allclose(a.xyz[ok], b.xyz[ok], rtol=0, atol=5e-7 if fmt == "las" else 0)
    assert np.array_equal(a.valid, b.valid)
    packed = a.fields["rgb"][ok]
    if fmt == "ply":  # PLY's own colour: red green blue
        for k, c in enumerate(("red", "green", "blue")):
            np.testing.assert_array_equal((packed >> (16 - 8 * k)) & 0xFF, b.fields[c][ok])
        return
    rgb = b.fields["rgb"]
    np.testing.assert_array_equal(packed, (rgb if rgb.dtype == np.uint32 else
                                           rgb.view(np.uint32))[ok])


# every real file of ../shared/data: (path, options, points, shape, invalid)
REAL = [
    ("azure_kinect_pyk4a/DERIVED_organized_xyzi_640x576.pcd", {}, (576, 640), 86695),
    ("azure_kinect_pyk4a/depth_nfov_unbinned_640x576_mm.png", {"flying": 0}, (576, 640), 86695),
    ("sunrgbd_kv2/sunrgbd_000017.bin", {"columns": ("x", "y", "z", "r", "g", "b")}, (50000,), 0),
    ("rellis3d_offroad/000104.bin", {}, (131072,), 53364),
    ("rellis3d_offroad/000104.bin", {"shape": (2048, 64)}, (2048, 64), 53364),
    ("rellis3d_offroad/frame000104-1581624663_170.ply", {}, (131072,), 53364),
    ("rellis3d_offroad/DERIVED_os1_000104_organized_64x2048_xyzil.pcd", {}, (64, 2048), 53364),
    ("rellis3d_offroad/vel000104.bin", {}, (37334,), 0),
    ("monoforce_offroad/marv_1727353472_601360559.npz", {"shape": (128, 1024)}, (128, 1024),
     39172),
    ("monoforce_offroad/tradr_1725981157_851716757.npz", {}, (131072,), 36392),
    ("monoforce_offroad/DERIVED_marv_organized_128x1024_xyzi.pcd", {}, (128, 1024), 39172),
    ("monoforce_offroad/DERIVED_tradr_organized_128x1024_xyzi.pcd", {}, (128, 1024), 36392),
    ("kitti/kitti_seq00_000000_patchworkpp.bin", {}, (124668,), 0),
    ("kitti/kitti_000008_mmdet3d.bin", {}, (17238,), 0),
    ("velodyne_outdoor/fast_gicp_251370668.pcd", {}, (69088,), 5032),
    ("pcl_organized/frame_20121214T142255.814212.pcd", {}, (480, 640), 35625),
    ("pcl_organized/table_scene_mug_stereo_textured.pcd", {}, (480, 640), 97920),
    ("pcl_organized/pairwise_capture0001.pcd", {}, (480, 640), 57553),
    ("pcl_outdoor/min_cut_segmentation_tutorial.pcd", {}, (9311,), 0),
    ("pcl_outdoor/lamppost.pcd", {}, (1771,), 0),
    ("stanford_range_scan/bun000.ply", {}, (400, 512), 204800 - 40256),  # its range_grid
] + [(f"isprs_terrain/{n}.pcd", {}, None, 0) for n in (
    "samp11-utm", "samp11-utm-ground", "samp51-utm", "samp51-utm-ground", "samp52-utm",
    "samp52-utm-ground", "samp53-utm", "samp53-utm-ground", "samp61-utm", "samp61-utm-ground")]


@pytest.mark.parametrize("rel, kw, shape, invalid", REAL, ids=[r[0] + str(r[1]) for r in REAL])
def test_every_real_file_reads(rel, kw, shape, invalid):
    path = shared_file(rel)
    if shape is None:
        checks = json.loads((SHARED / "CHECKS.json").read_text())[rel]
        shape = (checks["points"],)
    flying = kw.pop("flying", None)
    opts = ReadOptions(cleaning=ToFCleaning(flying=flying if flying is not None else 0.05),
                       **kw)
    c = io.load(path, opts=opts)
    assert c.shape == shape
    assert int((~c.valid).sum()) == invalid


def test_azure_depth_png_matches_the_derived_cloud():
    a = io.load(shared_file("azure_kinect_pyk4a/depth_nfov_unbinned_640x576_mm.png"),
                opts=NO_FLYING)
    b = io.load(shared_file("azure_kinect_pyk4a/DERIVED_organized_xyzi_640x576.pcd"))
    assert a.meta["camera"]["name"] == "azure_kinect_nfov_unbinned"
    assert np.array_equal(a.valid, b.valid)
    assert np.abs(a.xyz - b.xyz)[a.valid].max() < 1e-6  # float32 precision of the PCD


def test_pcl_depth_tiff_matches_its_cloud(tmp_path):
    tiff = shared_file("pcl_organized/frame_20121214T142255.814212_depth.tiff")
    (tmp_path / "k.yaml").write_text("width: 640\nheight: 480\nfx: 525\nfy: 525\ncx: 320\n"
                                     "cy: 240\ndepth: z\n")
    a = io.load(tiff, opts=ReadOptions(camera=str(tmp_path / "k.yaml"),
                                       cleaning=ToFCleaning(flying=0)))
    b = io.load(shared_file("pcl_organized/frame_20121214T142255.814212.pcd"))
    assert np.array_equal(a.valid, b.valid)
    assert np.abs(a.xyz - b.xyz)[a.valid].max() < 1e-5


def test_laz_is_compressed_and_broken_las_is_refused(tmp_path, data_dir):
    src = io.load(data_dir / "rgb_compressed.pcd")
    io.save_cloud(tmp_path / "a.las", src)
    io.save_cloud(tmp_path / "a.laz", src)
    assert (tmp_path / "a.laz").stat().st_size < 0.7 * (tmp_path / "a.las").stat().st_size
    back = io.load(tmp_path / "a.laz")
    assert back.shape == (30, 40) and np.array_equal(back.valid, src.valid)
    (tmp_path / "cut.las").write_bytes((tmp_path / "a.las").read_bytes()[:500])
    with pytest.raises(InputError, match="cut.las"):
        io.load(tmp_path / "cut.las")
    (tmp_path / "junk.las").write_bytes(b"not a las file at all" * 20)
    with pytest.raises(InputError, match="not a readable LAS/LAZ file"):
        io.load(tmp_path / "junk.las")


def test_npz_named_columns_and_a_colour_png(tmp_path, data_dir):
    rng = np.random.default_rng(3)
    cols = {k: rng.normal(size=7) for k in ("x", "y", "z", "intensity")}
    np.savez(tmp_path / "c.npz", **cols)
    c = io.load(tmp_path / "c.npz")
    np.testing.assert_array_equal(c.xyz[:, 1], cols["y"])
    assert set(c.fields) == {"intensity"}
    from PIL import Image

    Image.fromarray(np.zeros((6, 8, 3), np.uint8)).save(tmp_path / "colour.png")
    with pytest.raises(InputError, match="not a depth image: mode RGB"):
        io.load(tmp_path / "colour.png", opts=_opts(data_dir))


def test_depth_override_and_no_flags(data_dir):
    z = io.load(data_dir / "tiny_depth.png", opts=_opts(data_dir, cleaning=ToFCleaning(
        flying=0)))
    radial = io.load(data_dir / "tiny_depth.png", opts=_opts(data_dir, depth="radial",
                                                           cleaning=ToFCleaning(flying=0)))
    # the same values read as radial distance lie on spheres: shorter z off the axis
    assert radial.xyz[1, 1, 2] < z.xyz[1, 1, 2] == pytest.approx(2.0)
    assert np.linalg.norm(radial.xyz[1, 1]) == pytest.approx(2.0)
    flagged = io.load(data_dir / "tiny_tof.npz", opts=_opts(data_dir, cleaning=ToFCleaning(
        flying=0, use_flags=False)))
    assert flagged.valid[2, 1] and "flags" not in flagged.meta["cleaning"]


def test_camera_yaml_round_trips(tmp_path):
    from tt3d.camera import camera_yaml

    for cam in (load_camera("camcube3"), CameraModel(8, 6, 10.0, 11.0, 3.5, 2.5, (), "z")):
        (tmp_path / "c.yaml").write_text(camera_yaml(cam))
        back = load_camera(str(tmp_path / "c.yaml"))
        for key in ("width", "height", "fx", "fy", "cx", "cy", "distortion", "depth",
                    "depth_scale", "max_range"):
            assert getattr(back, key) == getattr(cam, key)


def test_a_camera_text_is_parsed_once_per_source_and_errors_every_time():
    """``parse_camera`` of a sequence's camera text: the same model for the same text and
    source (it is frozen), its own for another source; a bad text refused each time."""
    from tt3d.camera import PRESETS, camera_yaml, parse_camera

    text = camera_yaml(PRESETS["camcube3"])
    a = parse_camera(text, "seq.h5 /frames attribute 'camera'")
    assert parse_camera(text, "seq.h5 /frames attribute 'camera'") is a
    b = parse_camera(text, "other.h5")
    assert b.source == "other.h5" and b.fx == a.fx
    for _ in range(2):
        with pytest.raises(InputError, match="bad.yaml"):
            parse_camera("width: [", "bad.yaml")


def test_an_xyz_only_bin_read_as_xyzi_is_noted(tmp_path, caplog):
    """Red team, round 4: a .bin of x y z float32 only (no intensity) was read as x, y, z, i
    rows without a word when its length divides both ways. An intensity is never negative:
    a fourth column with many negative values gets one note naming --columns."""
    import logging

    rng = np.random.default_rng(3)
    xyz = rng.uniform(-20, 20, (4000, 3)).astype("<f4")  # 12 x 4000 bytes: 4 columns too
    xyz.tofile(tmp_path / "xyz.bin")
    with caplog.at_level(logging.WARNING, logger="tt3d"):
        io.load(tmp_path / "xyz.bin")
    assert sum("--columns x,y,z" in r.getMessage() for r in caplog.records) == 1
    caplog.clear()
    kitti = np.c_[xyz, rng.uniform(0, 1, 4000).astype("<f4")]
    kitti.tofile(tmp_path / "kitti.bin")
    with caplog.at_level(logging.WARNING, logger="tt3d"):
        io.load(tmp_path / "kitti.bin")
        io.load(tmp_path / "xyz.bin", opts=ReadOptions(columns=("x", "y", "z")))
    assert not caplog.records
