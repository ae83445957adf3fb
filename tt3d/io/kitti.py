"""KITTI-style binary scans (``.bin``): little-endian float32 rows, by default x y z
intensity (KITTI Velodyne, SemanticKITTI, RELLIS-3D). Other layouts with ``--columns``,
e.g. SUN RGB-D's ``x,y,z,r,g,b``. Points at exactly (0, 0, 0) are "no return" (invalid)."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from tt3d.cloud import Cloud
from tt3d.errors import InputError

DEFAULT_COLUMNS = ("x", "y", "z", "intensity")


def read(path, opts) -> Cloud:
    names = tuple(opts.columns or DEFAULT_COLUMNS)
    if not {"x", "y", "z"} <= set(names):
        raise InputError(path, f"columns {','.join(names)} lack x, y, z")
    size = Path(path).stat().st_size
    row = 4 * len(names)
    if size % row:
        raise InputError(path, f"{size} bytes are not whole rows of {len(names)} float32 "
                               f"({','.join(names)}); give columns", params=("columns",))
    table = np.fromfile(path, dtype="<f4").reshape(-1, len(names))
    col = {n: table[:, k] for k, n in enumerate(names)}
    if (opts.columns is None and size % 12 == 0 and _plausible(table)
            and _looks_like_coordinates(col["intensity"])):
        logging.getLogger("tt3d").warning(
            "%s: its fourth column, read as intensity, holds many negative values, as a "
            "coordinate would: if the file is x y z only, give --columns x,y,z", path)
    xyz = np.stack([col["x"], col["y"], col["z"]], axis=-1).astype(np.float64)
    # KITTI-style scans mark a beam with no return by a row of zeros
    return Cloud.from_xyz(xyz, {n: v for n, v in col.items() if n not in "xyz"}, None,
                          str(path), no_return_at_origin=True)


#: the share of negative values over which a column is taken for a coordinate: a return's
#: intensity (reflectance, remission) is never negative
NEGATIVE_SHARE = 0.05


def _plausible(table: np.ndarray) -> bool:
    """Whether every finite value is a plausible coordinate (under 1e6 m): an xyz file read
    4 columns a row is; damaged data, refused later with its own line, is not."""
    finite = table[np.isfinite(table)]
    return bool(finite.size) and float(np.abs(finite).max()) < 1e6


def _looks_like_coordinates(values: np.ndarray) -> bool:
    """Whether a column read as intensity is more likely a coordinate (an xyz-only file
    read 4 columns a row): more than ``NEGATIVE_SHARE`` of its finite values negative."""
    finite = values[np.isfinite(values)]
    return bool(finite.size) and float((finite < 0).mean()) > NEGATIVE_SHARE
