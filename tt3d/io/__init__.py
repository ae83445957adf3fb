"""Loaders and writers, in one registry of formats keyed by name.

``FORMATS[name]`` says which suffixes a format has, how it reads (``read(path, opts) ->
Cloud``), how it writes a scored cloud (``write(path, cloud, result)``) and a plain cloud
(``write_cloud(path, cloud)``, for ``tt3d convert``). The CLI's choices, ``tt3d formats``
and the parametrized tests all come from this table.
"""

from __future__ import annotations

import struct
import zipfile
import zlib
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import NamedTuple

import numpy as np

from tt3d.arrays import magnitude_problem
from tt3d.cloud import Cloud
from tt3d.errors import InputError, OutputError
from tt3d.io import depth, h5seq, kitti, las, npy, pcd, ply, rosbag, text
from tt3d.io.atomic import atomic_path
from tt3d.io.columns import cloud_columns, scored_columns
from tt3d.io.options import ReadOptions, check_usable


class Format(NamedTuple):
    name: str
    suffixes: tuple
    description: str
    read: Callable | None = None
    write: Callable | None = None
    write_cloud: Callable | None = None


def _options(module, cloud: Cloud, compress: bool) -> dict:
    """What a format's writer takes beyond the columns: the layout LAS keeps from its own
    reader, PCD's compression."""
    if module is las:
        return {"header": cloud.header}
    return {"compressed": True} if compress else {}


def _table_writer(module):
    def write(path, cloud, result, compress=False):
        return module.write(path, scored_columns(cloud, result), cloud.shape, cloud.origin,
                     **_options(module, cloud, compress))
    return write


def _cloud_writer(module):
    def write(path, cloud, compress=False):
        return module.write(path, cloud_columns(cloud), cloud.shape, cloud.origin,
                     **_options(module, cloud, compress))
    return write


FORMATS = {f.name: f for f in (
    Format("pcd", (".pcd",), "PCL point cloud: ascii, binary, binary_compressed",
           pcd.read, _table_writer(pcd), _cloud_writer(pcd)),
    Format("ply", (".ply",), "PLY: ascii, binary little/big endian; vertices",
           ply.read, _table_writer(ply), _cloud_writer(ply)),
    Format("npy", (".npy",), "NumPy (N, 3), (H, W, 3), structured x/y/z, or (H, W) depth",
           npy.read_npy, npy.write_npy, npy.write_cloud_npy),
    Format("npz", (".npz",), "NumPy archive: xyz + fields, structured cloud, or ToF frame",
           npy.read_npz, npy.write_npz, npy.write_cloud_npz),
    Format("las", (".las", ".laz"), "ASPRS LAS 1.4 / LAZ; extra dimensions kept",
           las.read, _table_writer(las), _cloud_writer(las)),
    Format("rosbag", rosbag.BAG_FILES, "ROS 1 .bag, ROS 2 bag folder or bare .mcap/.db3 "
           "file: PointCloud2, depth Image",
           rosbag.read),
    Format("hdf5", (".h5", ".hdf5"), "HDF5 frame sequence: /frames/xyz or /frames/distance "
           "(--index T)", h5seq.read),
    Format("bin", (".bin",), "KITTI-style float32 rows (x y z intensity; --columns)",
           kitti.read),
    Format("xyz", (".xyz", ".txt", ".csv", ".asc"), "text: one point per line, header or "
           "--columns", text.read),
    Format("depth", (".png", ".tif", ".tiff"), "16-bit depth image (mm) + camera model",
           depth.read_image),
    Format("raw", (".raw", ".f32"), "raw float32 depth frame (m), --shape HxW + camera",
           depth.read_raw),
)}

READERS = {n: f.read for n, f in FORMATS.items() if f.read}
WRITERS = {n: f.write for n, f in FORMATS.items() if f.write}
CLOUD_WRITERS = {n: f.write_cloud for n, f in FORMATS.items() if f.write_cloud}
_BY_SUFFIX = {s: f.name for f in FORMATS.values() for s in f.suffixes}


_MALFORMED = (ValueError, TypeError, LookupError, ArithmeticError, EOFError, SyntaxError,
              UnicodeDecodeError, struct.error, zlib.error, zipfile.BadZipFile)


#: the first bytes that say a file's format whatever its name (``sniff``)
_MAGIC = ((b"ply\n", "ply"), (b"ply\r\n", "ply"), (b"# .PCD", "pcd"), (b"VERSION", "pcd"),
          (b"FIELDS", "pcd"), (b"LASF", "las"), (b"\x93NUMPY", "npy"))


def sniff(path) -> str | None:
    """The format a regular file's first bytes name (PLY, PCD, LAS, NPY), or None."""
    try:
        with open(path, "rb") as f:
            head = f.read(16)
    except OSError:
        return None
    return next((name for magic, name in _MAGIC if head.startswith(magic)), None)


def format_of(path, registry: dict, override: str | None = None) -> str:
    """The format name for ``path``: ``override`` if given, else from its suffix (a ROS 2
    bag folder is ``rosbag``); for reading, a file whose suffix names no format, or a PCD
    named ``.ply`` (or the other way), by its first bytes (``sniff``). A folder is refused
    with what to use instead."""
    if override is None and registry is READERS and rosbag.is_bag(Path(path)):
        return "rosbag"
    if registry is READERS and Path(path).is_dir():
        raise InputError(path, "is a folder: score its files with a glob ('DIR/*.pcd') or "
                               "'tt3d batch DIR'")
    fmt = override or _BY_SUFFIX.get(Path(path).suffix.lower(), Path(path).suffix.lower())
    unsure = fmt in ("ply", "pcd") or fmt not in registry  # the header decides these
    if override is None and registry is READERS and unsure and Path(path).is_file():
        fmt = sniff(path) or fmt
    if fmt not in registry:
        known = ", ".join(sorted(registry))
        what = f"format {override!r}" if override else "unknown format"
        if registry is READERS:
            raise InputError(path, f"{what}; known: {known}; give fmt", params=("fmt",))
        raise OutputError(path, f"{what}; known: {known}")
    return fmt


def input_format(path, fmt: str | None = None) -> str:
    """The reader's format name for an input path or ``BAG:TOPIC`` address."""
    return format_of(rosbag.split_address(str(path))[0], READERS, fmt)


def load(path, fmt: str | None = None, opts: ReadOptions | None = None) -> Cloud:
    """Read a cloud; any failure is an InputError naming the file and the problem.

    ``path`` may address a bag topic as ``BAG:TOPIC``."""
    opts = opts or ReadOptions()
    p, topic = rosbag.split_address(str(path))
    if topic is not None:
        opts = replace(opts, topic=topic)
    fmt = format_of(p, READERS, fmt)
    check_usable(fmt, opts)
    if p.is_dir() and fmt != "rosbag":
        raise InputError(path, "is a directory, not a point-cloud file")
    try:
        # damaged data holds signalling NaNs, overflows: loaders mark such points invalid,
        # numpy need not warn about each
        with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
            cloud = READERS[fmt](p, opts)
    except InputError:
        raise
    except OSError as e:
        raise InputError(path, e.strerror or str(e)) from None
    except MemoryError:  # a size a damaged header declared, past the checks
        raise InputError(path, f"cannot read as {fmt}: the sizes it declares do not fit in "
                               "memory (a damaged header?)") from None
    except _MALFORMED as e:  # what parsers of damaged data raise (the fuzzers found each)
        text = str(e).splitlines()[0] if str(e).strip() else type(e).__name__
        raise InputError(path, f"cannot read as {fmt}: {text}") from None
    return finish(path, cloud, opts)


def finish(path, cloud: Cloud, opts: ReadOptions) -> Cloud:
    """The checks and the shaping every cloud read goes through, from a file or from a
    message of a bag in ``tt3d batch``: points to score, coordinates a sensor can give,
    ``shape`` applied."""
    if cloud.size == 0:
        raise InputError(path, "the file holds no points")
    _check_magnitude(path, cloud)
    if opts.shape is not None and not cloud.organized:
        cloud = organize(path, cloud, opts.shape)
    return cloud


def _check_magnitude(path, cloud: Cloud) -> None:
    problem = magnitude_problem(cloud.xyz)
    if problem:
        raise InputError(path, problem)


def organize(path, cloud: Cloud, shape: tuple[int, int]) -> Cloud:
    """An unorganized cloud stored row by row, as an organized (H, W) one (``--shape``)."""
    h, w = shape
    if h * w != cloud.size:
        raise InputError(path, f"shape {h}x{w} needs {h * w} points, the file has "
                               f"{cloud.size}", params=("shape",))
    fields = {k: np.asarray(v).reshape((h, w) + np.shape(v)[1:]) for k, v in
              cloud.fields.items()}
    return cloud.with_points(cloud.xyz.reshape(h, w, 3), fields)


#: the formats ``compress`` applies to (PCD binary_compressed, NPZ deflated; LAS: write .laz)
COMPRESSIBLE = ("pcd", "npz")


def check_compress(path, fmt: str, compress: bool) -> None:
    """OutputError where ``compress`` is asked of a format it does nothing for."""
    if compress and fmt not in COMPRESSIBLE:
        raise OutputError(path, f"compress does nothing for {fmt} output (it writes PCD "
                                "binary_compressed and deflated NPZ; for LAS write .laz)",
                          params=("compress",))


def save(path, cloud: Cloud, result, fmt: str | None = None, force: bool = False,
         compress: bool = False) -> None:
    """Write a scored cloud atomically (temporary file, then rename); ``compress``: PCD
    binary_compressed, NPZ deflated."""
    fmt = format_of(path, WRITERS, fmt)
    check_compress(path, fmt, compress)
    with atomic_path(Path(path), force) as tmp:
        notes = WRITERS[fmt](tmp, cloud, result, **({"compress": True} if compress else {}))
    _tell(path, notes)


def save_cloud(path, cloud: Cloud, fmt: str | None = None, force: bool = False,
               compress: bool = False) -> None:
    """Write a plain cloud (no scores) atomically: ``tt3d convert``."""
    fmt = format_of(path, CLOUD_WRITERS, fmt)
    check_compress(path, fmt, compress)
    with atomic_path(Path(path), force) as tmp:
        notes = CLOUD_WRITERS[fmt](tmp, cloud, **({"compress": True} if compress else {}))
    _tell(path, notes)


def _tell(path, notes) -> None:
    """A writer's notes (a choice the user should know of) go to the logger ``tt3d``; the
    CLI prints them on stderr (not with -q)."""
    import logging

    for note in notes or ():
        logging.getLogger("tt3d").warning("%s: %s", path, note)


__all__ = ["FORMATS", "READERS", "WRITERS", "CLOUD_WRITERS", "ReadOptions", "load", "save",
           "save_cloud", "format_of", "input_format"]
