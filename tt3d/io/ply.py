"""PLY: ascii and binary (little and big endian) vertex data; faces and other elements skipped.

Reader: vertex properties x, y, z become ``Cloud.xyz``; every other scalar vertex property is
kept in ``Cloud.fields``. A ``comment tt3d shape H W`` line (written by tt3d) restores the
organized layout and ``comment tt3d viewpoint X Y Z`` the sensor origin.
Writer: binary_little_endian, one property per column, with those two comments.
"""

from __future__ import annotations

import numpy as np

from tt3d.cloud import Cloud
from tt3d.errors import InputError

_TYPES = {"char": "i1", "uchar": "u1", "short": "i2", "ushort": "u2", "int": "i4",
          "uint": "u4", "float": "f4", "double": "f8", "int8": "i1", "uint8": "u1",
          "int16": "i2", "uint16": "u2", "int32": "i4", "uint32": "u4", "float32": "f4",
          "float64": "f8"}
_NAMES = {"i1": "char", "u1": "uchar", "i2": "short", "u2": "ushort", "i4": "int",
          "u4": "uint", "f4": "float", "f8": "double"}
MAX_POINTS = 2_000_000_000


def read(path, opts=None) -> Cloud:
    with open(path, "rb") as f:
        raw = f.read()
    fmt, elements, comments, offset = _parse_header(path, raw)
    body = raw[offset:]
    order = "<" if fmt == "binary_little_endian" else ">"
    vertex = None
    pos = 0
    lines = body.split(b"\n") if fmt == "ascii" else None
    for name, count, props in elements:
        if name == "vertex":
            vertex = _read_vertex(path, fmt, order, body, lines, pos, count, props)
            break
        pos = _skip(path, fmt, order, body, pos, count, props)
    if vertex is None:
        raise InputError(path, "PLY has no vertex element")
    names = vertex.dtype.names
    if not all(a in names for a in "xyz"):
        raise InputError(path, f"PLY vertex has no x, y, z; properties are {' '.join(names)}")
    shape, origin = _layout(path, comments, len(vertex))
    xyz = np.stack([vertex[a].astype(np.float64) for a in "xyz"], axis=-1).reshape(shape + (3,))
    fields = {k: np.ascontiguousarray(vertex[k]).reshape(shape)
              for k in names if k not in ("x", "y", "z")}
    return Cloud.from_xyz(xyz, fields, origin, str(path))


def _parse_header(path, raw: bytes):
    if not raw.startswith(b"ply"):
        raise InputError(path, "not a PLY file: it does not start with 'ply'")
    end = raw.find(b"end_header")
    if end < 0 or end > 1 << 20:
        raise InputError(path, "PLY header has no end_header line")
    nl = raw.find(b"\n", end)
    offset = len(raw) if nl < 0 else nl + 1
    text = raw[:end].decode("ascii", "replace").replace("\r", "")
    fmt = None
    elements: list = []
    comments: list[str] = []
    for line in text.split("\n")[1:]:
        words = line.split()
        if not words:
            continue
        key = words[0]
        if key == "format":
            fmt = words[1] if len(words) > 1 else ""
            if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
                raise InputError(path, f"PLY format {fmt!r} is not ascii, "
                                       "binary_little_endian or binary_big_endian")
        elif key == "comment" or key == "obj_info":
            comments.append(" ".join(words[1:]))
        elif key == "element":
            try:
                count = int(words[2])
            except (IndexError, ValueError):
                raise InputError(path, f"PLY element line {line!r} has no count") from None
            if not 0 <= count <= MAX_POINTS:
                raise InputError(path, f"PLY element {words[1]} declares {count} items")
            elements.append((words[1], count, []))
        elif key == "property":
            if not elements:
                raise InputError(path, "PLY property before any element")
            props = elements[-1][2]
            if len(words) == 5 and words[1] == "list":
                for t in words[2:4]:
                    if t not in _TYPES:
                        raise InputError(path, f"PLY property type {t!r} is unknown")
                props.append((words[4], _TYPES[words[2]], _TYPES[words[3]]))
            elif len(words) == 3 and words[1] in _TYPES:
                props.append((words[2], _TYPES[words[1]], None))
            else:
                raise InputError(path, f"PLY property line {line!r}: unknown type or form")
        else:
            raise InputError(path, f"PLY header has an unknown line {line[:40]!r}")
    if fmt is None:
        raise InputError(path, "PLY header has no format line")
    return fmt, elements, comments, offset


def _read_vertex(path, fmt, order, body, lines, pos, count, props):
    if any(p[2] is not None for p in props):
        raise InputError(path, "PLY vertex element with list properties is not supported")
    dtype = np.dtype([(name, order + t) for name, t, _ in props])
    if fmt == "ascii":
        rows = lines[pos:pos + count]
        try:
            values = np.array(b" ".join(rows).split(), dtype=np.float64)
        except ValueError:
            raise InputError(path, "PLY ascii vertex data holds a value that is not a "
                                   "number") from None
        if len(rows) < count or values.size != count * len(props):
            raise InputError(path, f"header says {count} vertices of {len(props)} values, "
                                   f"data holds {values.size // max(len(props), 1)}")
        values = values.reshape(count, len(props))
        table = np.empty(count, dtype=dtype)
        for k, name in enumerate(dtype.names):
            table[name] = values[:, k]
        return table
    need = count * dtype.itemsize
    if len(body) - pos < need:
        raise InputError(path, f"header says {count} vertices ({need} bytes), data holds "
                               f"{(len(body) - pos) // max(dtype.itemsize, 1)}")
    return np.frombuffer(body, dtype=dtype, count=count, offset=pos)


def _skip(path, fmt, order, body, pos, count, props):
    """Position after ``count`` items of an element that is not the vertex element."""
    if fmt == "ascii":
        return pos + count  # one line per item
    least = sum(np.dtype(t).itemsize for _, t, _ in props)  # an item's bytes at least
    if count * least > len(body) - pos:
        raise InputError(path, f"header says {count} items of an element before the "
                               f"vertices ({count * least} bytes at least), the data holds "
                               f"{len(body) - pos} bytes")
    if all(p[2] is None for p in props):
        return pos + count * least
    for _ in range(count):  # list properties: walk item by item (count is bounded above)
        for _, t, item in props:
            if item is None:
                pos += np.dtype(t).itemsize
                continue
            if pos + np.dtype(t).itemsize > len(body):
                raise InputError(path, "PLY data ends inside an element before the vertices")
            n = int(np.frombuffer(body, dtype=order + t, count=1, offset=pos)[0])
            if n < 0:
                raise InputError(path, f"PLY list of {n} entries (a negative length)")
            pos += np.dtype(t).itemsize + n * np.dtype(item).itemsize
    return pos


def _layout(path, comments, n):
    shape, origin = (n,), None
    for c in comments:
        words = c.split()
        if words[:2] == ["tt3d", "shape"] and len(words) == 4:
            h, w = int(words[2]), int(words[3])
            if h * w != n:
                raise InputError(path, f"PLY comment says shape {h} x {w}, data has {n} "
                                       "vertices")
            shape = (h, w)
        elif words[:2] == ["tt3d", "viewpoint"] and len(words) == 5:
            origin = [float(v) for v in words[2:]]
    return shape, origin


def write(path, columns: dict, shape: tuple, origin) -> None:
    """Write flat (N,) ``columns`` as binary little-endian PLY vertices of ``shape``."""
    n = int(np.prod(shape))
    dtype = np.dtype([(name, np.asarray(a).dtype.newbyteorder("<")) for name, a in
                      columns.items()])
    table = np.empty(n, dtype=dtype)
    for name, arr in columns.items():
        table[name] = arr
    lines = ["ply", "format binary_little_endian 1.0", "comment written by tt3d"]
    if len(shape) == 2:
        lines.append(f"comment tt3d shape {shape[0]} {shape[1]}")
    lines.append("comment tt3d viewpoint " + " ".join(repr(float(v)) for v in origin))
    lines.append(f"element vertex {n}")
    for name in dtype.names:
        lines.append(f"property {_NAMES[dtype[name].str[1:]]} {name}")
    lines.append("end_header")
    with open(path, "wb") as f:
        f.write(("\n".join(lines) + "\n").encode("ascii"))
        f.write(table.tobytes())
