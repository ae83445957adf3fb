"""ASPRS LAS and LAZ (laspy, with the lazrs backend for LAZ).

Reader: scaled x, y, z become ``Cloud.xyz``; every other dimension, standard or extra bytes
(intensity, classification, gps_time, red/green/blue, ...), is kept as a field. LAS has no
invalid points and no organized layout; a file written by tt3d carries both back (below).

Writer: LAS 1.4, point format 7 (RGB), coordinates stored at 0.1 mm (1 um when the cloud
spans less than 2 km), offsets at the minimum corner. LAS cannot hold NaN, so only valid
points are written, with an extra dimension ``tt3d_index`` (their flat index in the cloud)
and a VLR (user id ``tt3d``, record 1) holding the shape and sensor origin as JSON; tt3d's
reader uses them to rebuild the organized cloud with its invalid points (their fields read
back as NaN, -1 for signed and 0 for unsigned integers). Scored clouds add
extra dimensions score, label, nx, ny, nz, tau<c>_x/y/z; colours go in red, green, blue.
"""

from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np

from tt3d import memory
from tt3d.cloud import Cloud
from tt3d.errors import InputError

_STANDARD = {"X", "Y", "Z", "x", "y", "z"}
_COLOURS = ("red", "green", "blue")
_RENAMED = "tt3d_std_"  # prefix of a field that shares a standard dimension's name


def read(path, opts=None) -> Cloud:
    import logging

    import laspy

    log = logging.getLogger("laspy")
    level = log.level
    log.setLevel(logging.CRITICAL)  # laspy logs short reads; we report them as one error
    try:
        _check_count(path, laspy)
        las = laspy.read(path)
    except (laspy.errors.LaspyException, ArithmeticError, ValueError, *_lazrs_errors()) as e:
        raise InputError(path, f"not a readable LAS/LAZ file: {str(e).splitlines()[0]}") \
            from None
    finally:
        log.setLevel(level)
    declared = int(las.header.point_count)
    if len(las.points) != declared:
        raise InputError(path, f"header says {declared} points, data holds {len(las.points)}")
    xyz = np.c_[np.asarray(las.x), np.asarray(las.y), np.asarray(las.z)].astype(np.float64)
    fields = {}
    for name in las.point_format.dimension_names:
        if name in _STANDARD:
            continue
        fields[name] = np.asarray(las[name])
    for name in [n for n in fields if n.startswith(_RENAMED)]:  # see write()
        fields[name[len(_RENAMED):]] = fields.pop(name)
    layout = next((v for v in las.vlrs if getattr(v, "user_id", "") == "tt3d"), None)
    if layout is None or "tt3d_index" not in fields:
        return Cloud.from_xyz(xyz, fields, None, str(path))
    info = json.loads(bytes(layout.record_data).decode())
    shape = tuple(info["shape"])
    if len(shape) not in (1, 2) or not all(isinstance(v, int) and v > 0 for v in shape):
        raise InputError(path, f"tt3d layout record: shape {list(shape)} is not N or H x W")
    index = fields.pop("tt3d_index").astype(np.int64)
    n = int(np.prod(shape))
    if len(index) and not (0 <= index.min() and index.max() < n):
        raise InputError(path, f"tt3d layout record: a point index lies outside the "
                               f"{' x '.join(map(str, shape))} frame")
    memory.check_declared(path, n)
    full = np.full((n, 3), np.nan)
    full[index] = xyz
    out = {}
    for name, a in fields.items():
        fill = {"i": -1, "u": 0}.get(a.dtype.kind, np.nan)  # invalid points: unknown values
        b = np.full(n, fill, a.dtype)
        b[index] = a
        out[name] = b.reshape(shape)
    return Cloud.from_xyz(full.reshape(shape + (3,)), out, info.get("origin"), str(path))


def write(path, columns: dict, shape: tuple, origin) -> None:
    """Write flat (N,) ``columns`` (x y z first) as LAS/LAZ (by the path's suffix)."""
    import laspy

    xyz = np.c_[columns["x"], columns["y"], columns["z"]].astype(np.float64)
    valid = np.isfinite(xyz).all(axis=1)
    pts = xyz[valid]
    header = laspy.LasHeader(point_format=7, version="1.4")
    lo = np.floor(pts.min(axis=0)) if len(pts) else np.zeros(3)
    span = float(np.ptp(pts, axis=0).max()) if len(pts) else 0.0
    header.offsets = lo
    # the finest of 1 um, 0.1 mm, 1 mm ... 1 m whose int32 coordinates span the cloud
    scale = next(sc for sc in (1e-6, 1e-4, 1e-3, 1e-2, 1e-1, 1.0) if span / sc < 2e9)
    header.scales = np.full(3, scale)
    # a field named like a standard dimension (intensity, classification, ...) becomes the
    # extra dimension tt3d_std_<name>, which tt3d's reader names <name> again
    standard = set(header.point_format.standard_dimension_names)
    extras = {(_RENAMED + k if k in standard else k): np.asarray(v)
              for k, v in columns.items() if k not in ("x", "y", "z") + _COLOURS}
    header.add_extra_dims([laspy.ExtraBytesParams(name="tt3d_index", type=np.uint32)] +
                          [laspy.ExtraBytesParams(name=_name(k), type=v.dtype)
                           for k, v in extras.items()])
    header.vlrs.append(laspy.VLR(user_id="tt3d", record_id=1,
                                 description="shape and origin (JSON)",
                                 record_data=json.dumps({"shape": list(shape), "origin": [
                                     float(v) for v in origin]}).encode()))
    las = laspy.LasData(header)
    las.x, las.y, las.z = pts[:, 0], pts[:, 1], pts[:, 2]
    las.tt3d_index = np.flatnonzero(valid).astype(np.uint32)
    for k, v in extras.items():
        setattr(las, _name(k), v[valid])
    if all(c in columns for c in _COLOURS):
        for c in _COLOURS:
            setattr(las, c, np.asarray(columns[c])[valid].astype(np.uint16) * 257)
    las.write(str(path))


def _lazrs_errors() -> tuple:
    """The error type of the LAZ decoder (lazrs), if it is installed."""
    try:
        import lazrs

        return (lazrs.LazrsError,)
    except (ImportError, AttributeError):
        return ()


def _check_count(path, laspy) -> None:
    """Refuse, from the header alone, counts and offsets the file cannot hold (before laspy
    allocates for them)."""
    size = Path(path).stat().st_size
    with open(path, "rb") as f:
        head = f.read(375)
    if len(head) < 227 or head[:4] != b"LASF":
        raise InputError(path, "not a readable LAS/LAZ file (no LASF signature or a short "
                               "header)")
    header_size, offset, vlrs = struct.unpack_from("<HII", head, 94)
    if not header_size <= offset <= size or vlrs * 54 > offset - header_size:
        raise InputError(path, f"header declares {vlrs} VLRs and point data at byte {offset}; "
                               f"the file has {size} bytes")
    if head[25] >= 4 and len(head) >= 375:  # LAS 1.4: extended VLRs at the end
        start, evlrs = struct.unpack_from("<QI", head, 235)
        if evlrs and (start > size or evlrs * 60 > size - start):
            raise InputError(path, f"header declares {evlrs} extended VLRs at byte {start}; "
                                   f"the file has {size} bytes")
    with laspy.open(path) as reader:
        h = reader.header
        n = int(h.point_count)
        record = int(h.point_format.size)
        compressed = h.are_points_compressed
        scales = [float(v) for v in h.scales]
    if not all(np.isfinite(v) and v > 0 for v in scales):
        raise InputError(path, f"header scales {scales}: each must be a positive number "
                               "(coordinates are integers times their scale)")
    room = size * 50 if compressed else max(0, size - int(h.offset_to_point_data))
    if n * record > room:
        raise InputError(path, f"header declares {n} points ({n * record} bytes of records), "
                               f"the file has {size} bytes")


def _name(field: str) -> str:
    return field[:32]
