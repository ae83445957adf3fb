"""PLY: ascii and binary (little and big endian) vertex data; faces and other elements skipped.

Reader: vertex properties x, y, z become ``Cloud.xyz``; every other scalar vertex property is
kept in ``Cloud.fields`` (``scalar_tt3d_*``, as tt3d writes its own fields, read back as
``tt3d_*``). PCL's ``obj_info num_cols W`` / ``num_rows H``, with a ``range_grid`` element
(Stanford's scans: each pixel's vertex, if any) or W x H vertices, or tt3d's earlier ``comment
tt3d shape H W``, restore the organized layout (pixels without a vertex are invalid: NaN, and
-1 / 0 / NaN in the fields); ``comment tt3d viewpoint X Y Z`` is the sensor origin.

Writer: binary_little_endian, one property per column (PCL's packed ``rgb``/``rgba`` as red
green blue (alpha)), in types every client reads:
Open3D's tensor reader loads only uchar, int, float and double, so char, short, ushort
become int and uint, 64-bit integers become double (exact below 2^53). tt3d's own fields are
named ``scalar_tt3d_*``: CloudCompare's command line loads a property as a scalar field only
under a ``scalar_`` name. Only valid points are vertices (CloudCompare reads a NaN vertex as a
point at the origin); an organized cloud says its width and height (obj_info) and which
vertex each pixel holds (range_grid), which PCL reads back as the organized cloud.
"""

from __future__ import annotations

import numpy as np

from tt3d import memory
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
    vertex = grid = None
    pos = 0
    lines = body.split(b"\n") if fmt == "ascii" else None
    for k, (name, count, props) in enumerate(elements):
        if name == "vertex":
            vertex = _read_vertex(path, fmt, order, body, lines, pos, count, props)
            pos += count if fmt == "ascii" else count * vertex.dtype.itemsize
            after = elements[k + 1] if k + 1 < len(elements) else None
            if after is not None and after[0] == "range_grid" and len(after[2]) == 1 \
                    and after[2][0][2] is not None:
                grid = _range_grid(path, fmt, order, body, lines, pos, after, len(vertex))
            break
        pos = _skip(path, fmt, order, body, pos, count, props)
    if vertex is None:
        raise InputError(path, "PLY has no vertex element")
    from tt3d.io.columns import xyz_names

    names = vertex.dtype.names
    axes = xyz_names(names)
    if axes is None:
        raise InputError(path, f"PLY vertex has no x, y, z; properties are {' '.join(names)}")
    shape, origin = _layout(path, comments, len(vertex), None if grid is None else len(grid))
    xyz = np.stack([vertex[a].astype(np.float64) for a in axes], axis=-1)
    fields = {_field_name(k): np.ascontiguousarray(vertex[k])
              for k in names if k not in axes}
    if len(shape) == 2 and grid is not None:  # the grid's pixels, NaN where no vertex
        memory.check_declared(path, len(grid))
        hit = grid >= 0
        full = np.full((len(grid), 3), np.nan)
        full[hit] = xyz[grid[hit]]
        xyz = full
        for name, a in fields.items():
            fill = {"i": -1, "u": 0}.get(a.dtype.kind, np.nan)
            b = np.full(len(grid), fill, a.dtype)
            b[hit] = a[grid[hit]]
            fields[name] = b
    xyz = xyz.reshape(shape + (3,))
    fields = {k: v.reshape(shape) for k, v in fields.items()}
    return Cloud.from_xyz(xyz, fields, origin, str(path))


def _range_grid(path, fmt, order, body, lines, pos, element, n_vertices) -> np.ndarray:
    """The ``range_grid`` element (Stanford's scans; PCL reads and writes it): for each
    pixel, row by row, the index of its vertex, or -1 where it has none."""
    _, count, ((_, count_type, item_type),) = element
    step = np.dtype(count_type).itemsize
    room = len(lines) - pos if fmt == "ascii" else (len(body) - pos) // step
    if count > room:  # checked before allocating: a pixel takes a line or a count at least
        raise InputError(path, f"PLY range_grid declares {count} pixels, the data holds "
                               f"at most {max(room, 0)}")
    out = np.full(count, -1, np.int64)
    if fmt == "ascii":
        for k, line in enumerate(lines[pos:pos + count]):
            words = line.split()
            if len(words) > 1 and words[0] != b"0":
                out[k] = int(words[1])
    else:
        head, size = np.dtype(order + count_type), np.dtype(order + item_type)
        n_head, n_item = head.itemsize, size.itemsize
        byteorder = "little" if order == "<" else "big"
        signed = (head.kind == "i", size.kind == "i")
        end = len(body)
        for k in range(count):  # plain ints: ~4x faster than numpy scalars per pixel
            if pos + n_head > end:
                raise InputError(path, "PLY data ends inside the range_grid element")
            n = int.from_bytes(body[pos:pos + n_head], byteorder, signed=signed[0])
            pos += n_head
            if n > 0:
                if pos + n * n_item > end:
                    raise InputError(path, "PLY data ends inside the range_grid element")
                out[k] = int.from_bytes(body[pos:pos + n_item], byteorder, signed=signed[1])
                pos += n * n_item
    if ((out < -1) | (out >= n_vertices)).any():
        raise InputError(path, f"PLY range_grid names a vertex beyond the {n_vertices} read")
    return out


#: the prefix CloudCompare loads as scalar fields; tt3d_score is written scalar_tt3d_score
SCALAR = "scalar_"


def _field_name(prop: str) -> str:
    return prop[len(SCALAR):] if prop.startswith(SCALAR + "tt3d_") else prop


def _prop_name(column: str) -> str:
    return SCALAR + column if column.startswith("tt3d_") else column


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


def _layout(path, comments, n, pixels=None):
    """(shape, origin): organized by tt3d's comment, or by PCL's obj_info when its width x
    height is the vertex count or the range_grid's pixel count (``pixels``)."""
    shape, origin, pcl = (n,), None, {}
    for c in comments:
        words = c.split()
        if words[:2] == ["tt3d", "shape"] and len(words) == 4:
            shape = _organized(path, int(words[2]), int(words[3]), n, "comment")
        elif words[:2] == ["tt3d", "viewpoint"] and len(words) == 5:
            origin = [float(v) for v in words[2:]]
        elif len(words) == 2 and words[0] in ("num_cols", "num_rows") and words[1].isdigit():
            pcl[words[0]] = int(words[1])
    if len(shape) == 1 and len(pcl) == 2 and pcl["num_rows"] > 1 and \
            pcl["num_rows"] * pcl["num_cols"] == (n if pixels is None else pixels):
        shape = (pcl["num_rows"], pcl["num_cols"])
    return shape, origin


def _organized(path, h: int, w: int, n: int, where: str) -> tuple[int, int]:
    if h * w != n:
        raise InputError(path, f"PLY {where} says shape {h} x {w}, data has {n} vertices")
    return (h, w)


def _unpacked_colour(columns: dict) -> dict:
    """PCL's packed ``rgb`` (0x00RRGGBB) or ``rgba`` (0xAARRGGBB), in a float32 or uint32, as
    PLY's red green blue (and alpha)."""
    name = next((k for k in ("rgb", "rgba") if k in columns), None)
    if name is None or any(c in columns for c in ("red", "green", "blue")) or \
            np.asarray(columns[name]).dtype.str[1:] not in ("f4", "u4", "i4"):
        return columns
    v = np.asarray(columns[name]).view(np.uint32)
    channels = ("red", "green", "blue") + (("alpha",) if name == "rgba" else ())
    out = {}
    for key, arr in columns.items():
        if key != name:
            out[key] = arr
            continue
        for c, shift in zip(channels, (16, 8, 0, 24)):
            out[c] = ((v >> shift) & 0xFF).astype(np.uint8)
    return out


def _grid_bytes(keep: np.ndarray | None, pixels: int) -> bytes:
    """The range_grid rows, pixel by pixel: ``1 <vertex index>`` (uchar, int32 little
    endian) where the pixel has a point, ``0`` where not."""
    keep = np.ones(pixels, bool) if keep is None else keep
    length = np.where(keep, 5, 1)
    start = np.concatenate([[0], np.cumsum(length)[:-1]])[keep]
    out = np.zeros(int(length.sum()), np.uint8)
    out[start] = 1
    index = np.arange(int(keep.sum()), dtype="<i4").view(np.uint8).reshape(-1, 4)
    for b in range(4):
        out[start + 1 + b] = index[:, b]
    return out.tobytes()


#: the PLY type each numpy type is written as (Open3D's tensor reader: uchar int float double)
_WRITTEN = {"i1": "i4", "i2": "i4", "u2": "i4", "u4": "f8", "i8": "f8", "u8": "f8",
            "f2": "f4"}


def write(path, columns: dict, shape: tuple, origin) -> list[str]:
    """Write flat (N,) ``columns`` as binary little-endian PLY vertices of ``shape`` (an
    unorganized cloud: its rows with finite x, y, z only). Returns notes for the user."""
    from tt3d.io.columns import compact_coordinates

    columns, note = compact_coordinates(columns)
    keep = np.isfinite(np.c_[columns["x"], columns["y"], columns["z"]]).all(axis=1)
    keep = None if keep.all() else keep
    n = int(np.prod(shape)) if keep is None else int(keep.sum())
    cols = {}
    for name, arr in _unpacked_colour(columns).items():
        a = np.asarray(arr)
        a = a.astype(_WRITTEN.get(a.dtype.str[1:], a.dtype.str[1:]))
        cols[_prop_name(name)] = a if keep is None else a[keep]
    dtype = np.dtype([(name, a.dtype.newbyteorder("<")) for name, a in cols.items()])
    table = np.empty(n, dtype=dtype)
    for name, arr in cols.items():
        table[name] = arr
    lines = ["ply", "format binary_little_endian 1.0", "comment written by tt3d"]
    if len(shape) == 2:
        lines += [f"obj_info num_cols {shape[1]}", f"obj_info num_rows {shape[0]}"]
    lines.append("comment tt3d viewpoint " + " ".join(repr(float(v)) for v in origin))
    lines.append(f"element vertex {n}")
    for name in dtype.names:
        lines.append(f"property {_NAMES[dtype[name].str[1:]]} {name}")
    organized = len(shape) == 2
    if organized:
        lines += [f"element range_grid {int(np.prod(shape))}",
                  "property list uchar int vertex_indices"]
    lines.append("end_header")
    with open(path, "wb") as f:
        f.write(("\n".join(lines) + "\n").encode("ascii"))
        f.write(table.tobytes())
        if organized:
            f.write(_grid_bytes(keep, int(np.prod(shape))))
    return [] if note is None else [note]
