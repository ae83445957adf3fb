"""The scored cloud as flat named columns: what every table writer (PLY, PCD, LAS, NPY)
stores, in this order:

1. ``x y z``, NaN where the point is invalid (never the origin or a zero a reader would take
   for a point);
2. standard slots tt3d fills only where the input has nothing there: the normals
   (``nx ny nz``) and the score colours (``red green blue``);
3. every field of the input, under its own name (a field with a trailing axis of k becomes
   ``name_0 .. name_{k-1}``; booleans become uint8);
4. tt3d's own fields, named ``tt3d_*`` (``OUTPUT_FIELDS``), which no input field can
   shadow: an input's ``tt3d_*`` fields (an earlier run's) are replaced, not carried.
"""

from __future__ import annotations

import numpy as np

from tt3d.cloud import Cloud
from tt3d.colors import score_colors

#: prefix of every field tt3d adds to a cloud
PREFIX = "tt3d_"
#: input fields that hold a colour: tt3d then writes no score colours
COLOUR_FIELDS = frozenset({"red", "green", "blue", "rgb", "rgba", "r", "g", "b"})
#: input fields that hold normals: tt3d's normals are then written as tt3d_nx ...
NORMAL_FIELDS = frozenset({"nx", "ny", "nz", "normal_x", "normal_y", "normal_z",
                           "normals", "normal"})


def xyz_names(names) -> tuple[str, str, str] | None:
    """The fields that hold x, y, z among ``names``: "x", "y", "z" themselves, else for each
    axis the one name that matches it regardless of case (PDAL's and many exporters' "X Y
    Z": PCD, PLY, NPY and PointCloud2 do not define case); None where an axis has none or
    more than one."""
    names = list(names)
    if all(a in names for a in "xyz"):
        return ("x", "y", "z")
    found = []
    for a in "xyz":
        hits = [n for n in names if n.lower() == a]
        if len(hits) != 1:
            return None
        found.append(hits[0])
    return tuple(found)


def scale_tag(result, k: int) -> str:
    """'6' for scale c = 6, or '_r0' / '_r1' when radii were given in metres."""
    return str(result.scales[k]) if result.params.radii is None else f"_r{k}"


def scored_fields(cloud: Cloud) -> tuple[np.ndarray, np.ndarray] | None:
    """(score, label) of a cloud tt3d scored (read back from its file): ``tt3d_score`` and
    ``tt3d_label``, or ``score`` and ``label`` in files of tt3d before 0.3; else None."""
    for score, label in ((PREFIX + "score", PREFIX + "label"), ("score", "label")):
        if score in cloud.fields and label in cloud.fields:
            return (np.asarray(cloud.fields[score], np.float64),
                    np.asarray(cloud.fields[label]))
    return None


def _flat_fields(cloud: Cloud, carry) -> dict[str, np.ndarray]:
    """The fields whose name ``carry`` accepts, as flat (N,) numeric columns."""
    n = cloud.size
    cols = {}
    for name, arr in cloud.fields.items():
        a = np.asarray(arr)
        if a.dtype == bool:
            a = a.astype(np.uint8)
        if not carry(name) or a.dtype.kind not in "fiu":
            continue
        flat = a.reshape(n, -1)
        if flat.shape[1] == 1:
            cols[name] = flat[:, 0]
        else:
            for k in range(flat.shape[1]):
                cols[f"{name}_{k}"] = flat[:, k]
    return cols


def input_columns(cloud: Cloud) -> dict[str, np.ndarray]:
    """The input's fields as flat (N,) numeric columns, by their own names (x y z and an
    earlier run's ``tt3d_*`` fields left out)."""
    return _flat_fields(cloud, lambda k: k not in ("x", "y", "z") and not k.startswith(PREFIX))


def scored_columns(cloud: Cloud, result) -> dict[str, np.ndarray]:
    """Flat (N,) arrays of the scored cloud, in the order of the module doc."""
    n = cloud.size
    xyz = _nan_where_invalid(cloud.xyz.reshape(n, 3), result.valid.reshape(n))
    carried = input_columns(cloud)
    names = set(cloud.fields) | set(carried)
    cols = {"x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2]}
    normals = result.normals.reshape(n, 3).astype(np.float32)
    own_normals = not (names & NORMAL_FIELDS)
    if own_normals:
        for k, axis in enumerate("xyz"):
            cols[f"n{axis}"] = normals[:, k]
    if not (names & COLOUR_FIELDS):
        rgb = score_colors(result.score.reshape(n), result.threshold)
        for k, c in enumerate(("red", "green", "blue")):
            cols[c] = rgb[:, k]
    cols.update(carried)
    cols[PREFIX + "score"] = result.score.reshape(n).astype(np.float32)
    cols[PREFIX + "label"] = result.label.reshape(n).astype(np.int8)
    if not own_normals:
        for k, axis in enumerate("xyz"):
            cols[f"{PREFIX}n{axis}"] = normals[:, k]
    for s in range(result.tau.shape[0]):
        tau = result.tau[s].reshape(n, 3).astype(np.float32)
        for k, axis in enumerate("xyz"):
            cols[f"{PREFIX}tau{scale_tag(result, s)}_{axis}"] = tau[:, k]
    for name, arr in result.parts.items():
        cols[PREFIX + name] = arr.reshape(n).astype(np.float32)
    return cols


def cloud_columns(cloud: Cloud) -> dict[str, np.ndarray]:
    """Flat (N,) arrays of a plain cloud (``tt3d convert``): x y z, then every field
    (``tt3d_*`` fields too: a conversion changes no data)."""
    xyz = _nan_where_invalid(cloud.xyz.reshape(cloud.size, 3), cloud.valid.reshape(-1))
    return {"x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2]} | _flat_fields(
        cloud, lambda k: k not in ("x", "y", "z"))


def _nan_where_invalid(xyz: np.ndarray, valid: np.ndarray) -> np.ndarray:
    if valid.all():
        return xyz
    out = xyz.copy()
    out[~valid] = np.nan
    return out


#: metres: float32 coordinates are written when their rounding error stays below this
FLOAT32_ERROR = 0.5e-3


def compact_coordinates(columns: dict, caveat: str = "") -> tuple[dict, str | None]:
    """``columns`` with x, y, z as float32 where float32 holds them within ``FLOAT32_ERROR``
    (a sensor frame, a local map) or exactly; else as they are (float64), with a note saying
    so (ending in ``caveat``) for the writer to return; else None."""
    xyz = [np.asarray(columns[a]) for a in "xyz"]
    big = max((float(np.abs(a).max(initial=0, where=np.isfinite(a))) for a in xyz), default=0)
    as32 = [a.astype(np.float32) for a in xyz]
    if np.spacing(np.float32(big)) / 2 <= FLOAT32_ERROR or all(
            np.array_equal(b, a, equal_nan=True) for a, b in zip(xyz, as32)):
        return columns | dict(zip("xyz", as32)), None
    return columns, (f"coordinates written as float64 (they reach {big:.3g} m, where float32 "
                     f"would round them by up to {np.spacing(np.float32(big)) / 2:.2g} m)"
                     f"{caveat}")
