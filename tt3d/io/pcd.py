"""PCL's PCD format: ascii, binary and binary_compressed; organized WIDTH x HEIGHT kept.

Reader: fields x, y, z become ``Cloud.xyz`` (float64); every other field (padding ``_``
excepted) is kept in ``Cloud.fields`` with its stored dtype (COUNT > 1 adds a last axis).
HEIGHT > 1 gives an organized (HEIGHT, WIDTH) cloud. VIEWPOINT's translation is the origin.
Writer: binary (or ``binary_compressed``, LZF, as PCL writes it), little endian, VIEWPOINT
from the origin. x, y, z are F 4 unless float32 would round them by more than 0.5 mm (then
F 8, and a note says so: Open3D's legacy reader reads F 8 coordinates as 0); red, green,
blue are packed into PCL's ``rgb`` field (F 4 holding 0x00RRGGBB; 16-bit colours, as LAS
holds them, keep their high byte); nx, ny, nz are PCL's normal_x, normal_y, normal_z (Open3D
reads them as normals).
"""

from __future__ import annotations

import numpy as np

from tt3d.cloud import Cloud
from tt3d.errors import InputError
from tt3d.io import lzf

_TYPES = {("F", 4): "f4", ("F", 8): "f8", ("I", 1): "i1", ("I", 2): "i2", ("I", 4): "i4",
          ("I", 8): "i8", ("U", 1): "u1", ("U", 2): "u2", ("U", 4): "u4", ("U", 8): "u8"}
_REQUIRED = ("FIELDS", "SIZE", "TYPE", "WIDTH", "HEIGHT", "DATA")
MAX_POINTS = 2_000_000_000


def read(path, opts=None) -> Cloud:
    with open(path, "rb") as f:
        raw = f.read()
    header, offset = _parse_header(path, raw)
    dtype, n = header["dtype"], header["points"]
    body = raw[offset:]
    kind = header["data"]
    if kind == "ascii":
        table = _read_ascii(path, body, dtype, n)
    elif kind == "binary":
        need = n * dtype.itemsize
        if len(body) < need:
            raise InputError(path, f"header says {n} points ({need} bytes), data holds "
                                   f"{len(body) // max(dtype.itemsize, 1)} points")
        table = np.frombuffer(body, dtype=dtype, count=n)
    else:
        table = _read_compressed(path, body, dtype, n)
    return _to_cloud(path, table, header)


def _parse_header(path, raw: bytes):
    fields: dict[str, list[str]] = {}
    pos = 0
    while True:
        nl = raw.find(b"\n", pos)
        if nl < 0:
            raise InputError(path, "not a PCD file: no DATA line in the header")
        line = raw[pos:nl].decode("ascii", "replace").strip()
        pos = nl + 1
        if not line or line.startswith("#"):
            if pos > 65536:
                raise InputError(path, "not a PCD file: no DATA line in the first 64 KiB")
            continue
        key, *vals = line.split()
        fields[key.upper()] = vals
        if key.upper() == "DATA":
            break
        if pos > 65536 or key.upper() not in (
                "VERSION", "FIELDS", "SIZE", "TYPE", "COUNT", "WIDTH", "HEIGHT", "VIEWPOINT",
                "POINTS"):
            raise InputError(path, f"not a PCD file: unexpected header line {line[:40]!r}")
    missing = [k for k in _REQUIRED if k not in fields]
    if missing:
        raise InputError(path, f"PCD header lacks {', '.join(missing)}")
    names = fields["FIELDS"]
    count = fields.get("COUNT", ["1"] * len(names))
    if not (len(names) == len(fields["SIZE"]) == len(fields["TYPE"]) == len(count)):
        raise InputError(path, f"PCD header: FIELDS, SIZE, TYPE and COUNT disagree in length "
                               f"({len(names)}, {len(fields['SIZE'])}, {len(fields['TYPE'])}, "
                               f"{len(count)})")
    try:
        width, height = int(fields["WIDTH"][0]), int(fields["HEIGHT"][0])
        points = int(fields["POINTS"][0]) if "POINTS" in fields else width * height
        sizes = [int(s) for s in fields["SIZE"]]
        counts = [int(c) for c in count]
        viewpoint = [float(v) for v in fields.get("VIEWPOINT", [0, 0, 0, 1, 0, 0, 0])]
    except (ValueError, IndexError) as e:
        raise InputError(path, f"PCD header has a non-numeric value ({e})") from None
    if width < 0 or height < 0 or points < 0 or any(c < 1 for c in counts):
        raise InputError(path, "PCD header has a negative size or count")
    if points != width * height:
        raise InputError(path, f"PCD header says POINTS {points} but WIDTH x HEIGHT is "
                               f"{width} x {height} = {width * height}")
    if points > MAX_POINTS:
        raise InputError(path, f"PCD header declares {points} points, more than tt3d reads "
                               f"({MAX_POINTS})")
    if len(viewpoint) != 7:
        raise InputError(path, f"PCD VIEWPOINT needs 7 numbers, got {len(viewpoint)}")
    kind = fields["DATA"][0].lower() if fields["DATA"] else ""
    if kind not in ("ascii", "binary", "binary_compressed"):
        raise InputError(path, f"PCD DATA must be ascii, binary or binary_compressed, "
                               f"got {kind!r}")
    dtype_fields = []
    seen = set()
    for k, (name, t, s, c) in enumerate(zip(names, fields["TYPE"], sizes, counts)):
        code = _TYPES.get((t.upper(), s))
        if code is None:
            raise InputError(path, f"PCD field {name!r}: TYPE {t} with SIZE {s} is not a "
                                   f"known combination")
        key = name if name != "_" and name not in seen else f"_pad{k}"
        seen.add(key)
        dtype_fields.append((key, "<" + code, (c,) if c > 1 else ()))
    header = {"names": names, "dtype": np.dtype(dtype_fields), "points": points,
              "width": width, "height": height, "origin": viewpoint[:3], "data": kind}
    return header, pos


def _read_ascii(path, body: bytes, dtype: np.dtype, n: int) -> np.ndarray:
    columns = sum(int(np.prod(dtype[k].shape)) for k in range(len(dtype.names)))
    try:
        # values apart by white space, or by commas as some exporters write (PDAL reads them)
        values = np.array(body.replace(b",", b" ").split(), dtype=np.float64)
    except ValueError:
        raise InputError(path, "PCD ascii data holds a value that is not a number") from None
    if values.size < n * columns:
        raise InputError(path, f"header says {n} points of {columns} values, data holds "
                               f"{values.size // max(columns, 1)} points")
    values = values[: n * columns].reshape(n, columns)
    table = np.empty(n, dtype=dtype)
    col = 0
    for name in dtype.names:
        width = int(np.prod(dtype[name].shape))
        part = values[:, col:col + width]
        table[name] = part.reshape((n,) + dtype[name].shape) if width > 1 else part[:, 0]
        col += width
    return table


def _read_compressed(path, body: bytes, dtype: np.dtype, n: int) -> np.ndarray:
    if len(body) < 8:
        raise InputError(path, "binary_compressed PCD is truncated: no size words")
    csize, usize = np.frombuffer(body[:8], dtype="<u4")
    if usize != n * dtype.itemsize:
        raise InputError(path, f"binary_compressed PCD: {usize} bytes uncompressed, "
                               f"header needs {n * dtype.itemsize} for {n} points")
    if len(body) < 8 + csize:
        raise InputError(path, f"binary_compressed PCD is truncated: {csize} compressed "
                               f"bytes declared, {len(body) - 8} present")
    try:
        flat = lzf.decompress(body[8:8 + int(csize)], int(usize))
    except ValueError as e:
        raise InputError(path, f"binary_compressed PCD: {e}") from None
    table = np.empty(n, dtype=dtype)
    pos = 0
    for name in dtype.names:  # stored field by field (structure of arrays)
        sub = dtype[name]
        size = n * sub.itemsize
        table[name] = np.frombuffer(flat, dtype=sub.base, count=n * int(np.prod(sub.shape)),
                                    offset=pos).reshape((n,) + sub.shape)
        pos += size
    return table


def _to_cloud(path, table: np.ndarray, header: dict) -> Cloud:
    from tt3d.io.columns import xyz_names

    names = [k for k in table.dtype.names if not k.startswith("_pad")]
    axes = xyz_names(names)
    if axes is None:
        raise InputError(path, f"PCD has no x, y, z fields; fields are {' '.join(names)}")
    shape = (header["height"], header["width"]) if header["height"] > 1 else (header["points"],)
    xyz = np.stack([table[a].astype(np.float64) for a in axes], axis=-1).reshape(shape + (3,))
    fields = {k: np.ascontiguousarray(table[k]).reshape(shape + table.dtype[k].shape)
              for k in names if k not in axes}
    return Cloud.from_xyz(xyz, fields, header["origin"], str(path))


def pcl_columns(columns: dict) -> tuple[dict, str | None]:
    """Columns as PCL stores them: packed ``rgb`` and compact x y z
    (``columns.compact_coordinates``, whose note it returns)."""
    from tt3d.io.columns import compact_coordinates

    cols, note = compact_coordinates(dict(columns), (
        "; Open3D's legacy reader reads them as 0, its tensor reader (open3d.t.io) and PCL "
        "read them"))
    if all(c in cols for c in ("red", "green", "blue")) and "rgb" not in cols:
        rgb = [np.asarray(cols.pop(c)) for c in ("red", "green", "blue")]
        if any(a.dtype.itemsize > 1 for a in rgb):  # 16-bit colour: keep the high byte
            rgb = [np.clip(a, 0, 65535).astype(np.uint32) >> 8 for a in rgb]
        r, g, b = (a.astype(np.uint32) & 0xFF for a in rgb)
        cols["rgb"] = (r << 16 | g << 8 | b).view(np.float32)
    if all(f"n{a}" in cols for a in "xyz") and not any(f"normal_{a}" in cols for a in "xyz"):
        cols = {(f"normal_{k[1]}" if k in ("nx", "ny", "nz") else k): v  # PCL's PointNormal
                for k, v in cols.items()}
    return cols, note


def write(path, columns: dict, shape: tuple, origin, compressed: bool = False) -> list[str]:
    """Write flat (N,) or (N, k) ``columns`` as a PCD of ``shape`` ((H, W) or (N,)):
    ``DATA binary``, or ``binary_compressed`` (LZF, fields stored one after another).
    Returns notes for the user (float64 coordinates)."""
    columns, note = pcl_columns(columns)
    notes = [] if note is None else [note]
    n = int(np.prod(shape))
    height, width = (shape[0], shape[1]) if len(shape) == 2 else (1, shape[0])
    names, sizes, types, counts, dtype = [], [], [], [], []
    for name, arr in columns.items():
        a = np.asarray(arr)
        kind = {"f": "F", "i": "I", "u": "U"}[a.dtype.kind]
        count = 1 if a.ndim == 1 else a.shape[1]
        names.append(name)
        sizes.append(str(a.dtype.itemsize))
        types.append(kind)
        counts.append(str(count))
        dtype.append((name, a.dtype.newbyteorder("<"), (count,) if count > 1 else ()))
    table = np.empty(n, dtype=dtype)
    for name, arr in columns.items():
        table[name] = arr
    o = [float(v) for v in origin]
    header = (
        "# .PCD v0.7 - Point Cloud Data file format (written by tt3d)\n"
        "VERSION 0.7\n"
        f"FIELDS {' '.join(names)}\nSIZE {' '.join(sizes)}\nTYPE {' '.join(types)}\n"
        f"COUNT {' '.join(counts)}\nWIDTH {width}\nHEIGHT {height}\n"
        f"VIEWPOINT {o[0]!r} {o[1]!r} {o[2]!r} 1 0 0 0\nPOINTS {n}\n"
        f"DATA {'binary_compressed' if compressed else 'binary'}\n"
    )
    with open(path, "wb") as f:
        f.write(header.encode("ascii"))
        if not compressed:
            f.write(table.tobytes())
            return notes
        flat = b"".join(np.ascontiguousarray(table[name]).tobytes() for name in names)
        packed = lzf.compress(flat)
        f.write(np.array([len(packed), len(flat)], "<u4").tobytes())
        f.write(packed)
    return notes
