"""ASPRS LAS and LAZ (laspy, with the lazrs backend for LAZ).

Reader: scaled x, y, z become ``Cloud.xyz``; every other dimension, standard or extra bytes
(intensity, classification, return_number, gps_time, red/green/blue, ...), is kept as a field
under its own name. The coordinate system (the WKT VLR, else the GeoTIFF keys' EPSG code)
becomes ``Cloud.crs``; the point format, version, scales, offsets, global encoding and every
VLR and EVLR are kept in ``Cloud.header`` for the writer. LAS has no invalid points and no
organized layout; a file written by tt3d carries both back (below).

Writer: what a lidar pipeline (laspy, PDAL, lidR, CloudCompare) expects to keep using:

- a cloud read from LAS keeps its point format (one with RGB when tt3d adds colours), version,
  scales, offsets, global encoding, VLRs (coordinate system included) and EVLRs: ``tt3d
  convert`` LAS -> LAS is lossless;
- fields named like a standard dimension of the point format are written to it when their
  values fit its type exactly (else as the extra dimension ``input_<name>``, read back as
  ``<name>``); every other field, and tt3d's ``tt3d_*`` fields, are documented extra bytes;
- return_number and number_of_returns are 1 where the input has none (0 is not a valid
  LAS 1.4 return number); classification is the input's, else 0 (created, never classified);
- other clouds: LAS 1.4, point format 7, coordinates at 0.1 mm (1 um when the cloud spans
  less than 2 km), offsets at the minimum corner.

LAS cannot hold NaN, so only valid points are written, with an extra dimension
``tt3d_index`` (their flat index in the cloud) and a VLR (user id ``tt3d``, record 1) holding
the shape and sensor origin as JSON; tt3d's reader uses them to rebuild the organized cloud
with its invalid points (their fields read back as NaN, -1 for signed and 0 for unsigned
integers). A cloud with no invalid point and no organized layout gets neither.
"""

from __future__ import annotations

import base64
import json
import os
import struct
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from tt3d import memory
from tt3d.cloud import Cloud
from tt3d.errors import InputError

_STANDARD = {"X", "Y", "Z", "x", "y", "z"}
_COLOURS = ("red", "green", "blue")
_RENAMED = "input_"  # prefix of an input field that could not go into its standard dimension
_OWN_VLR = ("tt3d", 1)
#: point formats, and the one with RGB that keeps every dimension of each
_WITH_RGB = {0: 2, 1: 3, 2: 2, 3: 3, 4: 5, 5: 5, 6: 7, 7: 7, 8: 8, 9: 10, 10: 10}
_WKT = ("LASF_Projection", 2112)
_GEOKEYS = ("LASF_Projection", 34735)
#: records not carried into an output: extra-bytes and LAZ records (the writer makes its
#: own), tt3d's own, and COPC's info and hierarchy (the output is no COPC file: its octree
#: pages would point at bytes that are not there; laspy refuses to write them)
_SKIPPED_VLRS = {("LASF_Spec", 4), ("laszip encoded", 22204), _OWN_VLR, ("copc", 1),
                 ("copc", 1000)}


def read(path, opts=None) -> Cloud:
    import logging

    import laspy

    log = logging.getLogger("laspy")
    level = log.level
    log.setLevel(logging.CRITICAL)  # laspy logs short reads; we report them as one error
    try:
        check_header(path, laspy)
        with codec_errors(path):
            las = laspy.read(path)
    except (laspy.errors.LaspyException, ArithmeticError, ValueError, *lazrs_errors()) as e:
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
    header, crs = _header_record(las)
    info = own_record(las.vlrs)
    for name, was in info.get("renamed", {}).items():  # see write()
        if name in fields:
            fields[was] = fields.pop(name)
    if not info or "tt3d_index" not in fields:
        return Cloud.from_xyz(xyz, fields, info.get("origin"), str(path), crs=crs,
                              header=header, no_return_at_origin=False)  # all returns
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
    return Cloud.from_xyz(full.reshape(shape + (3,)), out, info.get("origin"), str(path),
                          crs=crs, header=header, no_return_at_origin=False)


def _vlr_bytes(v) -> bytes:
    data = v.record_data_bytes() if hasattr(v, "record_data_bytes") else v.record_data
    return bytes(data)


def _header_record(las) -> tuple[dict, str | None]:
    """The file's layout as JSON-ready ``Cloud.header``, and its coordinate system."""
    h = las.header
    vlrs = []
    for group, items in (("vlrs", h.vlrs), ("evlrs", las.evlrs or [])):
        for v in items:
            key = (v.user_id, v.record_id)
            if key in _SKIPPED_VLRS or type(v).__name__ == "ExtraBytesVlr":
                continue
            vlrs.append({"group": group, "user_id": v.user_id, "record_id": v.record_id,
                         "description": v.description,
                         "data": base64.b64encode(_vlr_bytes(v)).decode()})
    extra = {}
    for d in las.point_format.extra_dimensions:
        # type (an array's element type and count), scale and description kept
        base = np.dtype(d.dtype).base if d.num_elements > 1 else np.dtype(d.dtype)
        extra[d.name] = {"type": base.str, "count": int(d.num_elements),
                         "description": d.description,
                         "scales": None if d.scales is None else [float(v) for v in
                                                                  np.ravel(d.scales)],
                         "offsets": None if d.offsets is None else [float(v) for v in
                                                                    np.ravel(d.offsets)]}
    record = {"format": "las", "point_format": int(h.point_format.id), "extra": extra,
              "version": str(h.version), "scales": [float(v) for v in h.scales],
              "offsets": [float(v) for v in h.offsets],
              "global_encoding": int(h.global_encoding.value), "vlrs": vlrs,
              "system_identifier": h.system_identifier,
              "generating_software": h.generating_software}
    return record, crs_of(h.vlrs)


def own_record(vlrs) -> dict:
    """tt3d's layout record (shape, origin, renamed fields; see ``write``) among ``vlrs``,
    or {} where there is none."""
    own = next((v for v in vlrs if (getattr(v, "user_id", ""), getattr(
        v, "record_id", None)) == _OWN_VLR), None)
    return {} if own is None else json.loads(bytes(own.record_data).decode())


def crs_of(vlrs) -> str | None:
    """WKT from the WKT VLR, else ``EPSG:n`` from the GeoTIFF keys (projected, else
    geographic), else None."""
    for v in vlrs:
        if (v.user_id, v.record_id) == _WKT:
            text = _vlr_bytes(v).split(b"\0", 1)[0].decode("utf-8", "replace").strip()
            if text:
                return text
    for v in vlrs:
        if (v.user_id, v.record_id) == _GEOKEYS and hasattr(v, "geo_keys"):
            keys = {k.id: k.value_offset for k in v.geo_keys}
            for key in (3072, 2048):  # ProjectedCSTypeGeoKey, GeographicTypeGeoKey
                code = keys.get(key)
                if code and code != 32767:  # 32767: user-defined, not an EPSG code
                    return f"EPSG:{int(code)}"
    return None


def _fits(values: np.ndarray, dtype: np.dtype) -> bool:
    """Do ``values`` convert to ``dtype`` exactly (integers in range, or floats)?"""
    v = np.asarray(values)
    if dtype.kind == "f":
        return v.dtype.kind in "fiu"
    if v.dtype.kind == "f" and not (np.isfinite(v).all() and (v == np.round(v)).all()):
        return False
    info = np.iinfo(dtype)
    return v.size == 0 or (info.min <= v.min() and v.max() <= info.max)


def _version(wanted: str, point_format: int) -> tuple[str, list[str]]:
    """The LAS version to write: ``wanted`` (the input's) where laspy writes it with this
    point format, else the nearest above that it does (LAS 1.0 -> 1.1; point formats with
    RGB need 1.2); and the note that says so."""
    from laspy.point import dims

    def key(v: str) -> tuple:
        return tuple(int(p) for p in v.split("."))

    ok = sorted((v for v in dims.VERSION_TO_POINT_FMT
                 if point_format in dims.VERSION_TO_POINT_FMT[v]), key=key)
    if wanted in ok:
        return wanted, []
    above = [v for v in ok if key(v) >= key(wanted)] or ok[-1:]
    return above[0], [f"LAS {wanted} written as LAS {above[0]}: the nearest version that "
                      f"holds point format {point_format} and that laspy writes"]


def write(path, columns: dict, shape: tuple, origin, header=None) -> list[str]:
    """Write flat (N,) ``columns`` (x y z first) as LAS/LAZ (by the path's suffix); a
    ``header`` from ``Cloud.header`` (a LAS input) keeps its layout (module doc). Returns
    notes for the user (a version changed)."""
    import laspy
    from laspy.vlrs.vlrlist import VLRList

    xyz = np.c_[columns["x"], columns["y"], columns["z"]].astype(np.float64)
    valid = np.isfinite(xyz).all(axis=1)
    pts = xyz[valid]
    kept = header if header is not None and header.get("format") == "las" else None
    point_format = int(kept["point_format"]) if kept else 7
    colours = [c for c in _COLOURS if c in columns]
    if len(colours) == 3:
        point_format = _WITH_RGB.get(point_format, point_format)
    version, notes = _version(kept["version"] if kept else "1.4", point_format)
    h = laspy.LasHeader(point_format=point_format, version=version)
    if kept:
        h.offsets, h.scales = np.array(kept["offsets"]), np.array(kept["scales"])
        h.global_encoding.value = int(kept["global_encoding"])
        h.system_identifier = kept.get("system_identifier", "")
        h.generating_software = kept.get("generating_software", "")
    else:
        lo = np.floor(pts.min(axis=0)) if len(pts) else np.zeros(3)
        span = float(np.ptp(pts, axis=0).max()) if len(pts) else 0.0
        h.offsets = lo
        # the finest of 1 um, 0.1 mm, 1 mm ... 1 m whose int32 coordinates span the cloud
        scale = next(sc for sc in (1e-6, 1e-4, 1e-3, 1e-2, 1e-1, 1.0) if span / sc < 2e9)
        h.scales = np.full(3, scale)
    standard = {d.name: d.dtype for d in h.point_format.dimensions}
    std, extras, renamed = {}, {}, {}
    columns = _arrays_regrouped(columns, (kept or {}).get("extra", {}))
    for k, v in columns.items():
        v = np.asarray(v)
        if k in ("x", "y", "z"):
            continue
        if k in _COLOURS and len(colours) == 3:
            std[k] = v if v.dtype == np.uint16 else v.astype(np.uint16) * 257  # 8 -> 16 bit
        elif k in standard and _fits(v[valid], np.dtype(standard[k])):
            std[k] = v
        elif k in standard:
            extras[_name(_RENAMED + k)] = v
            renamed[_name(_RENAMED + k)] = k
        else:
            extras[_name(k)] = v
    flat = len(shape) == 1 and valid.all()
    if not flat:
        extras = {"tt3d_index": np.arange(len(valid), dtype=np.uint32)} | extras
    h.add_extra_dims([_extra_params(laspy, k, v, (kept or {}).get("extra", {}))
                      for k, v in extras.items()])
    for v in (kept or {}).get("vlrs", []):
        vlr = laspy.VLR(user_id=v["user_id"], record_id=int(v["record_id"]),
                        description=v["description"], record_data=base64.b64decode(v["data"]))
        if v["group"] == "evlrs":
            if h.evlrs is None:
                h.evlrs = VLRList()
            h.evlrs.append(vlr)
        else:
            h.vlrs.append(vlr)
    if not flat or renamed or np.any(np.asarray(origin) != 0):
        record = {"shape": list(shape), "origin": [float(v) for v in origin]}
        if renamed:
            record["renamed"] = renamed
        h.vlrs.append(laspy.VLR(user_id=_OWN_VLR[0], record_id=_OWN_VLR[1],
                                description="shape and origin (JSON)",
                                record_data=json.dumps(record).encode()))
    _check_range(path, pts, h)
    las = laspy.LasData(h)
    las.x, las.y, las.z = pts[:, 0], pts[:, 1], pts[:, 2]
    for k, v in std.items():
        las[k] = v[valid]
    for k, v in extras.items():
        las[k] = v[valid]
    for k in ("return_number", "number_of_returns"):  # 0 is not a valid return
        if k not in std:
            las[k] = np.ones(len(pts), np.uint8)
    try:
        las.write(str(path))
    except lazrs_errors() as e:  # the LAZ encoder's I/O errors (a full disk) are its own
        raise OSError(str(e).splitlines()[0] if str(e) else type(e).__name__) from e
    return notes


def _arrays_regrouped(columns: dict, kept: dict) -> dict:
    """``columns`` with the parts ``NAME_0`` .. ``NAME_k-1`` of each array extra dimension
    of the input (``kept``: NAME holds k elements) put back together as one (N, k) column,
    in the place of the first: an array stays an array through LAS -> LAS."""
    arrays = {}  # first part -> (NAME, its parts)
    for name, was in kept.items():
        parts = [f"{name}_{j}" for j in range(was.get("count", 1))]
        if len(parts) > 1 and name not in columns and all(p in columns for p in parts):
            arrays[parts[0]] = (name, parts)
    merged = {p for _, parts in arrays.values() for p in parts}
    out = {}
    for k, v in columns.items():
        if k in arrays:
            name, parts = arrays[k]
            out[name] = np.stack([np.asarray(columns[p]) for p in parts], axis=1)
        elif k not in merged:
            out[k] = v
    return out


def _extra_params(laspy, name: str, values: np.ndarray, kept: dict):
    """How an extra dimension (``values`` (N,) or an array (N, k)) is stored: as the input
    file stored it (type, element count, scale, offset, description) when it came from there
    and its values still fit, else in the values' own type."""
    count = values.shape[1] if values.ndim == 2 else 1
    was = kept.get(name)
    if was is not None and (was.get("count", 1) != count or (
            was["scales"] is None and np.dtype(was["type"]) != values.dtype
            and not _fits(values, np.dtype(was["type"])))):
        was = None
    if was is None:
        base, description, scales, offsets = values.dtype, _describe(name), None, None
    else:
        base, description = np.dtype(was["type"]), was["description"]
        scales = None if was["scales"] is None else np.array(was["scales"])
        offsets = None if was["offsets"] is None else np.array(was["offsets"])
    return laspy.ExtraBytesParams(name=name, type=base if count == 1 else np.dtype(
        (base, (count,))), description=description, scales=scales, offsets=offsets)


def _describe(name: str) -> str:
    """The description stored with an extra dimension (32 bytes at most)."""
    from tt3d.cloud import OUTPUT_FIELDS

    for spec in OUTPUT_FIELDS:
        if spec.name == name or (name.startswith("tt3d_tau") and spec.name.startswith(
                "tt3d_tau")):
            return f"tt3d: {spec.meaning}"[:31]
    return {"tt3d_index": "tt3d: flat index in the cloud"}.get(name, "")[:31]


def _check_range(path, pts: np.ndarray, h) -> None:
    """Coordinates that the scales and offsets kept from the input cannot hold (int32)."""
    from tt3d.errors import OutputError

    if not len(pts):
        return
    q = (pts - np.asarray(h.offsets)) / np.asarray(h.scales)
    if np.abs(q).max() >= 2**31 - 1:
        raise OutputError(path, "a coordinate lies beyond what the LAS header's scale and "
                                "offset can store")


@contextmanager
def codec_errors(path):
    """Around a LAZ decode: a panic of the Rust codec (lazrs raises ``PanicException``, a
    BaseException, after Rust printed the panic and a backtrace on stderr) becomes one
    InputError naming the file. The codec's stderr is held back meanwhile and shown only
    when it did not panic."""
    import sys
    import tempfile

    sys.stderr.flush()
    saved = os.dup(2)
    panicked = None
    with tempfile.TemporaryFile() as held:
        os.dup2(held.fileno(), 2)
        try:
            yield
        except BaseException as e:
            if type(e).__name__ != "PanicException":
                raise
            panicked = str(e).splitlines()[0] if str(e) else "a panic"
        finally:
            sys.stderr.flush()
            os.dup2(saved, 2)
            os.close(saved)
            if panicked is None:
                held.seek(0)
                if data := held.read():
                    os.write(2, data)
    if panicked is not None:
        raise InputError(path, f"the LAZ decoder (lazrs) failed on this file: {panicked}")


def lazrs_errors() -> tuple:
    """The error type of the LAZ decoder (lazrs), if it is installed."""
    try:
        import lazrs

        return (lazrs.LazrsError,)
    except (ImportError, AttributeError):
        return ()


def check_header(path, laspy) -> None:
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
