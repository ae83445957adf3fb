"""Plain text point lists (``.xyz``, ``.txt``, ``.csv``, ``.asc``): one point per line,
numbers separated by commas, semicolons, tabs or spaces. Column names come from
``--columns x,y,z,...``, else from a header line of names, else the first three columns are
x, y, z and the rest ``c3``, ``c4``, ... Lines starting with ``#`` or ``//`` are comments."""

from __future__ import annotations

import io
import re
import warnings

import numpy as np

from tt3d.cloud import Cloud
from tt3d.errors import InputError

_SPLIT = re.compile(r"[,;\s]+")


#: field separators, read as spaces
_SEPARATORS = bytes.maketrans(b",;\t", b"   ")


def read(path, opts) -> Cloud:
    with open(path, "rb") as f:
        raw = f.read()
    if b"\0" in raw[:4096]:
        raise InputError(path, "not a text file (binary data); give fmt", params=("fmt",))
    raw = raw.translate(_SEPARATORS)
    start, first = _first_row(raw)
    if first is None:
        raise InputError(path, "no points in the file")
    names = list(opts.columns) if opts.columns else None
    if not _numbers(first):
        if names is None:
            names = [t.strip("\"'").lower() for t in first]
        start = raw.find(b"\n", start)
        start = len(raw) if start < 0 else start + 1
    try:
        with warnings.catch_warnings():  # "input contained no data": said below
            warnings.simplefilter("ignore", UserWarning)
            # numpy's C parser: ~2x faster and less memory than splitting in Python
            table = np.loadtxt(io.BytesIO(memoryview(raw)[start:]), dtype=np.float64,
                               comments=("#", "//"), ndmin=2, encoding="utf-8")
    except ValueError as e:
        raise InputError(path, f"a value is not a number, or a row is short: "
                               f"{str(e).splitlines()[0]}") from None
    if table.size == 0:
        raise InputError(path, "no points in the file")
    width = len(first) if names is None else len(names)
    if table.shape[1] != width:
        raise InputError(path, f"rows of {table.shape[1]} values, {width} columns named")
    if names is None:
        names = ["x", "y", "z"] + [f"c{k}" for k in range(3, width)]
    if len(set(names)) != len(names):
        dup = next(n for n in names if names.count(n) > 1)
        raise InputError(path, f"the column name {dup!r} comes twice in "
                               f"{','.join(names)}; give columns", params=("columns",))
    if not {"x", "y", "z"} <= set(names):
        raise InputError(path, f"the header's names {','.join(names)} lack x, y, z; give columns",
                         params=("columns",))
    col = {n: table[:, k] for k, n in enumerate(names)}
    xyz = np.stack([col["x"], col["y"], col["z"]], axis=-1)
    return Cloud.from_xyz(xyz, {n: v for n, v in col.items() if n not in "xyz"}, None,
                          str(path))


def _numbers(tokens) -> bool:
    try:
        [float(t) for t in tokens]
    except ValueError:
        return False
    return True


def _first_row(raw: bytes) -> tuple[int, list[str] | None]:
    """(offset, tokens) of the first line that is neither blank nor a comment."""
    pos = 0
    while pos < len(raw):
        end = raw.find(b"\n", pos)
        end = len(raw) if end < 0 else end
        line = raw[pos:end].decode("utf-8", "replace").strip()
        if line and not line.startswith(("#", "//")):
            return pos, [t for t in _SPLIT.split(line) if t]
        pos = end + 1
    return pos, None
