"""Hostile inputs for every loader: each case is (format, case name, file name, writer).

A writer takes the folder and writes the file (and anything it needs beside it, such as a
camera file); ``CASES`` lists every case, ``read_args(fmt)`` the options tt3d needs to read
that format at all. Valid files come from tt3d's own writers and are then damaged, so each
case differs from a readable file in one way.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

from tt3d.cloud import Cloud

TINY = np.stack(np.meshgrid(np.linspace(0, 1, 4), np.linspace(0, 1, 3)), -1)
TINY = np.concatenate([TINY, np.ones((3, 4, 1))], -1)  # (3, 4, 3): a small plane
CAMERA = "width: 12\nheight: 10\nfx: 10\nfy: 10\ncx: 5.5\ncy: 4.5\ndepth: z\n"


def _valid(fmt: str, path: Path) -> None:
    """A readable file of ``fmt`` at ``path``."""
    from tt3d import io
    from tt3d.io import h5seq

    cloud = Cloud.from_xyz(TINY, {"intensity": np.arange(12.0).reshape(3, 4)})
    if fmt in ("pcd", "ply", "npy", "npz", "las"):
        io.save_cloud(path, cloud, fmt, force=True)
    elif fmt == "bin":
        np.c_[TINY.reshape(-1, 3), np.zeros(12)].astype("<f4").tofile(path)
    elif fmt == "xyz":
        np.savetxt(path, TINY.reshape(-1, 3), header="x y z", comments="")
    elif fmt == "depth":
        from PIL import Image

        Image.fromarray(np.full((10, 12), 1500, np.uint16)).save(path)
        path.with_name(f"{path.name.split('.')[0]}.camera.yaml").write_text(CAMERA)
    elif fmt == "raw":
        np.full((10, 12), 1.5, "<f4").tofile(path)
        path.with_name(f"{path.name.split('.')[0]}.camera.yaml").write_text(CAMERA)
    elif fmt == "hdf5":
        h5seq.write_sequence(path, distance=np.full((2, 10, 12), 1.5, np.float32),
                             camera_text=CAMERA, force=True)
    elif fmt == "rosbag":
        from tests.rosbags_util import cloud_msg, write_bag

        xyzi = np.concatenate([TINY, np.ones((3, 4, 1))], -1).astype(np.float32)
        write_bag(path, 1, [("/points", cloud_msg(xyzi))])
    else:
        raise ValueError(fmt)


def _suffixes() -> dict[str, str]:
    """Every format tt3d reads (``io.FORMATS``), with its first suffix: a format added to the
    registry joins every hostile case, and ``_valid`` must learn to write it."""
    from tt3d import io

    return {name: f.suffixes[0] for name, f in io.FORMATS.items() if f.read is not None}


SUFFIX = _suffixes()


def read_args(fmt: str) -> list[str]:
    return ["--shape", "10x12"] if fmt == "raw" else []


def _bytes_of(fmt, folder) -> bytes:
    p = folder / f"valid{SUFFIX[fmt]}"
    _valid(fmt, p)
    return p.read_bytes()


def _write(name, data: bytes):
    def make(folder: Path, fmt: str) -> Path:
        p = folder / f"{name}{SUFFIX[fmt]}"
        if fmt in ("depth", "raw"):
            (folder / f"{name}.camera.yaml").write_text(CAMERA)
        p.write_bytes(data)
        return p
    return make


def _mutate(name, fn):
    """A case made from the valid file's bytes by ``fn(bytes) -> bytes``."""
    def make(folder: Path, fmt: str) -> Path:
        return _write(name, fn(_bytes_of(fmt, folder), fmt))(folder, fmt)
    return make


def _replace_header(old: bytes, new: bytes):
    def fn(data: bytes, fmt) -> bytes:
        assert old in data, (old, data[:300])
        return data.replace(old, new, 1)
    return fn


def _huge_npy(data, fmt):
    header = "{'descr': '<f8', 'fortran_order': False, 'shape': (1000000000000, 3), }"
    header = header.ljust(118) + "\n"
    return b"\x93NUMPY\x01\x00" + struct.pack("<H", len(header)) + header.encode()


def _huge_las(data, fmt):
    b = bytearray(data)
    b[247:255] = struct.pack("<Q", 10 ** 12)  # LAS 1.4: number of point records
    b[107:111] = struct.pack("<I", 0)  # legacy count 0: the 1.4 field is the count
    return bytes(b)


def _huge_png(data, fmt):
    import zlib

    ihdr = struct.pack(">IIBBBBB", 1_000_000, 1_000_000, 16, 0, 0, 0, 0)
    chunk = b"IHDR" + ihdr
    return (b"\x89PNG\r\n\x1a\n" + struct.pack(">I", 13) + chunk
            + struct.pack(">I", zlib.crc32(chunk)) + data[33:])


def _huge_hdf5(folder: Path, fmt: str) -> Path:
    import h5py

    p = folder / "huge.h5"
    with h5py.File(p, "w") as f:
        f.create_dataset("frames/xyz", shape=(2, 10 ** 6, 10 ** 6, 3), dtype="f4",
                         chunks=(1, 16, 16, 3))  # declared, never written
    return p


def _cut(data: bytes, fmt) -> bytes:
    return data[: max(1, len(data) * 2 // 3 + 1)]  # + 1: not whole rows of a headerless file


def _garbage(data: bytes, fmt) -> bytes:
    return np.random.default_rng(0).integers(0, 256, len(data), dtype=np.uint8).tobytes()


def _text_for_binary(data: bytes, fmt) -> bytes:
    return b"x y z\n1 2 3\n4 5 six\n"


def _cases():
    """(format, case, make(folder, fmt) -> path)."""
    out = []
    for fmt in SUFFIX:
        out.append((fmt, "empty", _write("empty", b"")))
        if fmt not in ("xyz",):
            out.append((fmt, "truncated", _mutate("truncated", _cut)))
        out.append((fmt, "garbage", _mutate("garbage", _garbage)))
        if fmt not in ("xyz",):
            out.append((fmt, "text_in_binary", _mutate("textual", _text_for_binary)))
    out += [
        ("pcd", "lying_points", _mutate("lying", _replace_header(b"POINTS 12", b"POINTS 13"))),
        ("pcd", "lying_width", _mutate("lying_w", _replace_header(b"WIDTH 4", b"WIDTH 5"))),
        ("pcd", "more_points_than_data", _mutate(
            "short", lambda d, f: _replace_header(b"POINTS 12", b"POINTS 12")(d, f)[:-40])),
        ("pcd", "bad_type", _mutate("badtype", _replace_header(b"TYPE F F F", b"TYPE Q F F"))),
        ("pcd", "bad_size", _mutate("badsize", _replace_header(b"SIZE 4 4 4", b"SIZE 3 4 4"))),
        ("pcd", "bad_count", _mutate("badcount",
                                     _replace_header(b"COUNT 1 1 1", b"COUNT 0 1 1"))),
        ("pcd", "fields_count_mismatch", _mutate(
            "mismatch", _replace_header(b"COUNT 1 1 1 1", b"COUNT 1 1 1"))),
        ("pcd", "huge", _mutate("huge", lambda d, f: _replace_header(
            b"POINTS 12", b"POINTS 1000000000000")(
            _replace_header(b"WIDTH 4", b"WIDTH 1000000000000")(
                _replace_header(b"HEIGHT 3", b"HEIGHT 1")(d, f), f), f))),
        ("ply", "lying_count", _mutate("lying", _replace_header(b"vertex 12", b"vertex 13"))),
        ("ply", "bad_property_type", _mutate(
            "badprop", _replace_header(b"property float x", b"property float128 x"))),
        ("ply", "no_format", _mutate("noformat", _replace_header(
            b"format binary_little_endian 1.0", b"format binary_middle_endian 1.0"))),
        ("ply", "huge", _mutate("huge", _replace_header(b"vertex 12", b"vertex 1000000000000"))),
        ("npy", "huge", _mutate("huge", _huge_npy)),
        ("npy", "wrong_shape", _write("wrongshape", _npy(np.zeros((5, 2))))),
        ("npy", "strings", _write("strings", _npy(np.array(["a", "b", "c"])))),
        ("npy", "object", _write("object", _npy_object())),
        ("npy", "zip_archive", _mutate("zip", lambda d, f: _bytes_of_npz())),
        ("las", "huge", _mutate("huge", _huge_las)),
        ("xyz", "non_numeric", _write("words", b"x y z\n1 2 3\nfour five six\n")),
        ("xyz", "ragged", _write("ragged", b"1 2 3\n4 5\n")),
        ("xyz", "binary_with_text_suffix", _write("bin", b"\x00\x01\x02" * 100)),
        ("bin", "not_whole_rows", _write("rows", b"\x00" * 18)),
        ("depth", "huge", _mutate("huge", _huge_png)),
        ("depth", "colour_image", _write("colour", _png_rgb())),
        ("raw", "wrong_size", _write("size", b"\x00" * 100)),
        ("hdf5", "huge", _huge_hdf5),
        ("hdf5", "no_frames", _write("noframes", _h5_without_frames())),
    ]
    return out


def _npy(arr) -> bytes:
    import io as _io

    buf = _io.BytesIO()
    np.save(buf, arr)
    return buf.getvalue()


def _bytes_of_npz() -> bytes:
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        return _bytes_of("npz", Path(d))


def _npy_object() -> bytes:
    import io as _io

    buf = _io.BytesIO()
    np.save(buf, np.array([{"a": 1}, None], dtype=object), allow_pickle=True)
    return buf.getvalue()


def _png_rgb() -> bytes:
    import io as _io

    from PIL import Image

    buf = _io.BytesIO()
    Image.fromarray(np.zeros((10, 12, 3), np.uint8)).save(buf, format="PNG")
    return buf.getvalue()


def _h5_without_frames() -> bytes:
    import tempfile

    import h5py

    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "x.h5"
        with h5py.File(p, "w") as f:
            f["other"] = np.zeros(3)
        return p.read_bytes()


CASES = _cases()
