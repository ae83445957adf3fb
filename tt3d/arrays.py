"""Points handed in by a caller (an array or a Cloud), checked before any work: real
numbers, (N, 3) or (H, W, 3), a size this machine can score, coordinates within reach of
float64 arithmetic. What the file readers check of a file, the API checks of an array."""

from __future__ import annotations

import numpy as np

from tt3d import memory
from tt3d.cloud import Cloud
from tt3d.errors import ParameterError

#: metres; coordinates beyond this are corrupt data (or not metres), not a cloud to score
MAX_COORDINATE = 1e9


def largest_coordinate(xyz: np.ndarray) -> float:
    """The largest finite |coordinate| of ``xyz`` (0 when none), with no float copy of the
    array (it may be 10^7 points)."""
    finite = np.isfinite(xyz)
    return float(max(xyz.max(where=finite, initial=0.0), -xyz.min(where=finite, initial=0.0)))


def magnitude_problem(xyz: np.ndarray) -> str | None:
    """What is wrong with the size of ``xyz``'s coordinates ("a coordinate of 1e+12 m,
    beyond 1e+09 m: ..."), None when nothing: the one rule of the API, ``io.load`` and the
    tiled reader."""
    big = largest_coordinate(xyz)
    if big > MAX_COORDINATE:
        return (f"a coordinate of {big:.3g} m, beyond {MAX_COORDINATE:g} m: corrupt data, "
                f"or not metres")
    return None


def _unmasked(points: np.ma.MaskedArray, name: str) -> np.ndarray:
    """The masked array's values as float64, NaN in every point (last axis) with a masked
    coordinate."""
    if points.dtype.kind not in "fiu":
        raise ParameterError(name, f"must hold real numbers, got dtype {points.dtype}")
    data = np.asarray(points.data, np.float64).copy()
    mask = np.ma.getmaskarray(points)
    if data.ndim >= 1 and mask.shape == data.shape:
        data[mask.any(axis=-1)] = np.nan
    return data


def cloud_of(points, origin=None, *, name: str = "points", method: str | None = None,
             max_memory: int | None = None) -> Cloud:
    """A Cloud of ``points`` (a Cloud is checked, not copied), or ParameterError naming
    ``name``: not real numbers (complex, text, objects, booleans), not (N, 3) or
    (H, W, 3), a coordinate beyond ``MAX_COORDINATE``. A numpy masked array's mask is
    honoured: a point with any coordinate masked is invalid (NaN). With ``method`` the full
    shape's score is checked against memory first (``memory.check``; ``max_memory`` bytes,
    None: what is free), before anything of that size is allocated."""
    if isinstance(points, Cloud):
        if origin is not None:
            raise ParameterError("origin", "is given by the Cloud itself; pass an array to "
                                           "set it")
        arr, cloud = points.xyz, points
    elif np.ma.isMaskedArray(points):  # np.asarray would keep the masked values
        arr = _unmasked(points, name)
        cloud = None
    else:
        try:
            arr = np.asarray(points)
        except (ValueError, TypeError) as e:
            raise ParameterError(name, f"must be an array of numbers: {e}") from None
        cloud = None
    if arr.dtype.kind not in "fiu":
        raise ParameterError(name, f"must hold real numbers, got dtype {arr.dtype}")
    if arr.ndim not in (2, 3) or arr.shape[-1] != 3:
        raise ParameterError(name, f"must be (N, 3) or (H, W, 3), got shape {arr.shape}")
    if method is not None:
        size = int(np.prod(arr.shape[:-1]))
        memory.check(name, size, method, max_memory)
    if cloud is None:
        try:
            cloud = Cloud.from_xyz(arr, origin=origin)
        except (ValueError, TypeError) as e:
            raise ParameterError("origin", f"must be three numbers: {e}") from None
    problem = magnitude_problem(cloud.xyz)
    if problem:
        raise ParameterError(name, f"hold {problem}")
    if not np.isfinite(cloud.origin).all():
        raise ParameterError("origin", f"must be finite, got {cloud.origin.tolist()}")
    return cloud
