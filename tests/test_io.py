"""Loaders on good and broken fixtures; every writer round-trips through its loader."""

import os

import numpy as np
import pytest

from tests.conftest import shared_file
from tt3d import io
from tt3d.cloud import Cloud
from tt3d.engine.score import score_cloud
from tt3d.errors import InputError, OutputError
from tt3d.io import lzf
from tt3d.io.atomic import atomic_path
from tt3d.params import ScoreParams


def _same(a, b):
    return np.array_equal(a, b, equal_nan=True)


@pytest.mark.parametrize("name", ["organized_binary.pcd", "organized_compressed.pcd"])
def test_pcd_binary_and_compressed_equal_ascii(data_dir, name):
    ref = io.load(data_dir / "organized_ascii.pcd")
    got = io.load(data_dir / name)
    assert ref.shape == got.shape == (3, 4)
    assert _same(ref.xyz, got.xyz)
    assert _same(ref.fields["intensity"], got.fields["intensity"])
    assert got.origin.tolist() == [0.5, 0, 0]
    assert int((~got.valid).sum()) == 1 and not got.valid[1, 2]


def test_pcd_compressed_with_back_references_and_packed_rgb(data_dir):
    ref = io.load(data_dir / "rgb_ascii.pcd")
    got = io.load(data_dir / "rgb_compressed.pcd")
    assert got.shape == (30, 40)
    assert _same(ref.xyz, got.xyz)
    assert got.fields["rgb"].dtype == np.uint32
    assert np.array_equal(ref.fields["rgb"].astype(np.uint32), got.fields["rgb"])
    assert int((~got.valid).sum()) == 12


@pytest.mark.parametrize("decompress", [lzf.decompress, lzf.decompress_numba])
def test_lzf_rejects_corrupt_streams(decompress):
    with pytest.raises(ValueError):
        decompress(bytes([0xE0, 0xFF, 0xFF]), 10)  # back reference before the start
    with pytest.raises(ValueError):
        decompress(bytes([5, 1, 2]), 6)  # literal run past the end of input
    assert decompress(bytes([2, 7, 8, 9, 0x20, 2]), 6) == bytes([7, 8, 9, 7, 8, 9])


@pytest.mark.parametrize("name", ["tiny_ascii.ply", "tiny_ascii_faces_first.ply",
                                  "tiny_little.ply", "tiny_big.ply",
                                  "tiny_binary_faces_first.ply"])
def test_ply_variants_read_the_same_vertices(data_dir, name):
    c = io.load(data_dir / name)
    assert c.shape == (5,)
    np.testing.assert_array_equal(c.xyz[3], [1, 1, 0.5])
    assert c.fields["quality"].tolist() == [1, 2, 3, 4, 5]


@pytest.mark.parametrize("name, message", [
    ("lying_points.pcd", "POINTS 13 but WIDTH x HEIGHT is 4 x 3 = 12"),
    ("no_xyz.pcd", "no x, y, z fields"),
    ("bad_type.pcd", "TYPE F with SIZE 3"),
    ("not_a_number.pcd", "not a number"),
    ("truncated_binary.pcd", "header says 12 points"),
    ("corrupt_compressed.pcd", "binary_compressed PCD"),
    ("huge_header.pcd", "declares 1000000000000 points"),
    ("empty.pcd", "not a PCD file"),
    ("no_vertex.ply", "no vertex element"),
    ("truncated.ply", "header says 5 vertices"),
    ("bad_property.ply", "unknown type"),
])
def test_broken_files_give_one_line_errors_naming_the_file(data_dir, name, message):
    with pytest.raises(InputError) as err:
        io.load(data_dir / name)
    text = str(err.value)
    assert message in text and name in text and "\n" not in text


def test_missing_file_directory_and_unknown_suffix(tmp_path):
    with pytest.raises(InputError, match="No such file"):
        io.load(tmp_path / "nothing.pcd")
    (tmp_path / "d.pcd").mkdir()
    with pytest.raises(InputError, match="is a folder: score its files with a glob"):
        io.load(tmp_path / "d.pcd")
    with pytest.raises(InputError, match="unknown format; known: bin, depth, .*; give fmt"):
        io.load(tmp_path / "scan.foo")


def test_npy_shapes(tmp_path):
    a = np.random.default_rng(0).normal(size=(6, 5, 3))
    np.save(tmp_path / "o.npy", a)
    np.save(tmp_path / "u.npy", a.reshape(-1, 3))
    np.save(tmp_path / "bad.npy", np.zeros((4, 2)))
    assert io.load(tmp_path / "o.npy").shape == (6, 5)
    assert _same(io.load(tmp_path / "u.npy").xyz, a.reshape(-1, 3))
    with pytest.raises(InputError, match=r"\(N, 3\) or \(H, W, 3\)"):
        io.load(tmp_path / "bad.npy")


def _scored(shape=(6, 7)):
    rng = np.random.default_rng(1)
    xyz = np.c_[rng.uniform(-1, 1, (np.prod(shape), 2)), 0.02 * rng.normal(size=np.prod(shape))]
    xyz[3] = np.nan
    cloud = Cloud.from_xyz(xyz.reshape(shape + (3,)), origin=[0.1, 0.2, 1.0])
    return cloud, score_cloud(cloud, ScoreParams(method="paper", radii=(0.6, 5.0)))


@pytest.mark.parametrize("fmt", sorted(io.WRITERS))
@pytest.mark.parametrize("shape", [(6, 7), (42,)])
def test_every_writer_round_trips(tmp_path, fmt, shape):
    cloud, result = _scored(shape)
    path = tmp_path / f"out.{fmt}"
    io.save(path, cloud, result)
    back = io.load(path)
    keep = ...
    if fmt == "ply" and len(shape) == 1:  # an unorganized PLY holds its valid points only
        keep = result.valid
        assert back.shape == (int(keep.sum()),)
    else:
        assert back.shape == shape
    tol = {"las": 5e-7, "ply": 1e-7, "pcd": 1e-7}.get(fmt, 0)  # 1 um steps; float32
    np.testing.assert_allclose(back.xyz, cloud.xyz[keep], rtol=0, atol=tol)
    assert np.array_equal(np.isnan(back.xyz), np.isnan(cloud.xyz[keep]))
    if fmt != "npy":  # a bare NPY array has nowhere to keep the sensor origin
        np.testing.assert_allclose(back.origin, cloud.origin)
    np.testing.assert_allclose(back.fields["tt3d_score"],
                               result.score[keep].astype(np.float32))
    assert np.array_equal(back.fields["tt3d_label"], result.label[keep])
    if fmt == "npz":
        np.testing.assert_array_equal(back.fields["tt3d_normals"], result.normals)
        assert back.fields["tt3d_tau"].shape == shape + (2, 3)
    elif fmt in ("ply", "npy", "las"):
        assert {"nx", "tt3d_tau_r0_x", "tt3d_tau_r1_z", "red", "green", "blue"} <= set(
            back.fields)
    else:
        assert {"normal_x", "tt3d_tau_r0_x", "tt3d_tau_r1_z", "rgb"} <= set(back.fields)


def test_npz_is_stored_and_deflated_with_compress_and_both_read_back_the_same(tmp_path):
    import zipfile

    cloud, result = _scored((20, 30))
    plain, packed = tmp_path / "plain.npz", tmp_path / "packed.npz"
    io.save(plain, cloud, result)
    io.save(packed, cloud, result, compress=True)
    methods = {p: {m.compress_type for m in zipfile.ZipFile(p).infolist()}
               for p in (plain, packed)}
    assert methods == {plain: {zipfile.ZIP_STORED}, packed: {zipfile.ZIP_DEFLATED}}
    assert packed.stat().st_size < plain.stat().st_size
    a, b = np.load(plain), np.load(packed)
    assert sorted(a.files) == sorted(b.files)
    for name in a.files:
        assert _same(a[name], b[name]) if a[name].dtype.kind == "f" else \
            np.array_equal(a[name], b[name])
    again = tmp_path / "again.npz"  # the same bytes every time
    io.save(again, cloud, result)
    assert again.read_bytes() == plain.read_bytes()


def test_existing_output_is_kept_without_force(tmp_path):
    cloud, result = _scored()
    path = tmp_path / "out.ply"
    path.write_text("precious")
    with pytest.raises(OutputError, match="exists; use force"):
        io.save(path, cloud, result)
    assert path.read_text() == "precious"
    io.save(path, cloud, result, force=True)
    assert io.load(path).shape == (6, 7)


def test_failed_write_leaves_no_partial_file(tmp_path):
    path = tmp_path / "out.ply"
    path.write_text("precious")
    with pytest.raises(RuntimeError):
        with atomic_path(path, force=True) as tmp:
            tmp.write_bytes(b"half")
            raise RuntimeError("disk on fire")
    assert path.read_text() == "precious"
    assert os.listdir(tmp_path) == ["out.ply"]


def test_real_binary_compressed_frame():
    c = io.load(shared_file("pcl_organized/frame_20121214T142255.814212.pcd"))
    assert c.shape == (480, 640)
    assert int((~c.valid).sum()) == 35625
    assert set(c.fields) == {"rgba"}


def test_a_tiny_ply_declaring_a_huge_range_grid_is_refused_before_allocating(tmp_path):
    p = tmp_path / "evil.ply"
    p.write_bytes(b"ply\nformat binary_little_endian 1.0\nobj_info num_cols 50000\n"
                  b"obj_info num_rows 40000\nelement vertex 1\nproperty float x\n"
                  b"property float y\nproperty float z\nelement range_grid 2000000000\n"
                  b"property list uchar int vertex_indices\nend_header\n" + bytes(12))
    with pytest.raises(InputError, match="range_grid declares 2000000000 pixels"):
        io.load(p)


@pytest.mark.parametrize("encoding", ["ascii", "binary"])
def test_a_range_grid_ply_reads_as_its_organized_frame(tmp_path, encoding):
    """Stanford's range scans: vertices for the valid pixels, a range_grid saying which."""
    xyz = np.array([[0.0, 0, 1], [1, 0, 1], [0, 1, 1]])
    grid = [[0], [], [1], [], [2], []]  # 2 x 3 pixels, row by row
    head = (f"ply\nformat {encoding}{'_little_endian' if encoding == 'binary' else ''} 1.0\n"
            "obj_info num_cols 3\nobj_info num_rows 2\nelement vertex 3\nproperty float x\n"
            "property float y\nproperty float z\nproperty uchar i\nelement range_grid 6\n"
            "property list uchar int vertex_indices\nend_header\n").encode()
    if encoding == "ascii":
        body = "".join(f"{a} {b} {c} {k + 7}\n" for k, (a, b, c) in enumerate(xyz))
        body += "".join(" ".join(map(str, [len(g), *g])) + "\n" for g in grid)
        data = head + body.encode()
    else:
        rows = np.zeros(3, dtype=[("p", "<f4", 3), ("i", "u1")])
        rows["p"], rows["i"] = xyz, [7, 8, 9]
        data = head + rows.tobytes() + b"".join(
            bytes([len(g)]) + np.array(g, "<i4").tobytes() for g in grid)
    (tmp_path / "g.ply").write_bytes(data)
    c = io.load(tmp_path / "g.ply")
    assert c.shape == (2, 3)
    np.testing.assert_array_equal(c.valid, [[True, False, True], [False, True, False]])
    np.testing.assert_array_equal(c.xyz[c.valid], xyz)
    np.testing.assert_array_equal(c.fields["i"], [[7, 0, 8], [0, 9, 0]])


@pytest.mark.parametrize("kind", ["empty", "one", "runs", "floats", "noise"])
def test_our_lzf_and_liblzf_read_each_others_streams(kind):
    """The numba fallback and liblzf (python-neo-lzf) are one format: each decodes what the
    other encodes, byte for byte; the hand-made stream below is the format's definition."""
    clzf = pytest.importorskip("lzf")
    rng = np.random.default_rng(0)
    data = {"empty": b"", "one": b"a", "runs": b"abcabcabd" * 997,
            "floats": np.round(rng.normal(size=40000), 2).astype(np.float32).tobytes(),
            "noise": rng.bytes(30000)}[kind]
    ours = lzf.compress_numba(data)
    assert lzf.decompress_numba(ours, len(data)) == data
    if data:
        assert clzf.decompress(ours, len(data)) == data
        theirs = clzf.compress(data, len(data) + len(data) // 32 + 16)
        assert lzf.decompress_numba(theirs, len(data)) == data
        assert lzf.decompress(theirs, len(data)) == data
    assert lzf.decompress(lzf.compress(data), len(data)) == data


def test_lzf_says_when_a_stream_is_longer_than_its_header():
    with pytest.raises(ValueError, match="LZF"):
        lzf.decompress(bytes([2, 7, 8, 9, 0x20, 2]), 5)
    with pytest.raises(ValueError, match="LZF"):
        lzf.decompress_numba(bytes([2, 7, 8, 9, 0x20, 2]), 5)


@pytest.mark.parametrize(("name", "channels"), [("rgb", ("red", "green", "blue")),
                                                ("rgba", ("red", "green", "blue", "alpha"))])
def test_pcl_packed_colour_becomes_ply_colour_channels(tmp_path, name, channels):
    packed = np.array([0x11223344, 0xAABBCCDD, 0x00FF0080], np.uint32)
    cloud = Cloud.from_xyz(np.eye(3) + 1, {name: packed.view(np.float32)})
    io.save_cloud(tmp_path / "c.ply", cloud)
    back = io.load(tmp_path / "c.ply")
    assert set(back.fields) == set(channels)
    for c, shift in zip(channels, (16, 8, 0, 24)):
        np.testing.assert_array_equal(back.fields[c], (packed >> shift) & 0xFF)
