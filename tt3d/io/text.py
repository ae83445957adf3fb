"""Plain text point lists (``.xyz``, ``.txt``, ``.csv``, ``.asc``): one point per line,
numbers separated by commas, semicolons, tabs or spaces. Column names come from
``--columns x,y,z,...``, else from a header line of names, else the first three columns are
x, y, z and the rest ``c3``, ``c4``, ... Lines starting with ``#`` or ``//`` are comments."""

from __future__ import annotations

import re

import numpy as np

from tt3d.cloud import Cloud
from tt3d.errors import InputError

_SPLIT = re.compile(r"[,;\s]+")


def read(path, opts) -> Cloud:
    with open(path, "rb") as f:
        raw = f.read()
    if b"\0" in raw[:4096]:
        raise InputError(path, "not a text file (binary data); give fmt", params=("fmt",))
    lines = [ln.strip() for ln in raw.decode("utf-8", "replace").splitlines()]
    lines = [ln for ln in lines if ln and not ln.startswith(("#", "//"))]
    if not lines:
        raise InputError(path, "no points in the file")
    names = list(opts.columns) if opts.columns else None
    first = [t for t in _SPLIT.split(lines[0]) if t]
    if not _numbers(first):
        if names is None:
            names = [t.strip("\"'").lower() for t in first]
        lines = lines[1:]
    body = " ".join(lines)
    try:
        values = np.array([t for t in _SPLIT.split(body) if t], dtype=np.float64)
    except ValueError:
        raise InputError(path, "a value is not a number") from None
    width = len(first) if names is None else len(names)
    if values.size % width:
        raise InputError(path, f"{values.size} values do not split into rows of {width}")
    table = values.reshape(-1, width)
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
