"""The scored cloud as flat named columns, in the order of ``tt3d.cloud.OUTPUT_FIELDS``."""

from __future__ import annotations

import numpy as np

from tt3d.cloud import Cloud
from tt3d.colors import score_colors


def scale_tag(result, k: int) -> str:
    """'6' for scale c = 6, or '_r0' / '_r1' when radii were given in metres."""
    return str(result.scales[k]) if result.params.radii is None else f"_r{k}"


def scored_columns(cloud: Cloud, result) -> dict[str, np.ndarray]:
    """Flat (N,) arrays: x y z score label nx ny nz tau<c>_<axis>... red green blue."""
    n = cloud.size
    xyz = cloud.xyz.reshape(n, 3)
    cols = {"x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2],
            "score": result.score.reshape(n).astype(np.float32),
            "label": result.label.reshape(n).astype(np.int8)}
    normals = result.normals.reshape(n, 3).astype(np.float32)
    for k, axis in enumerate("xyz"):
        cols[f"n{axis}"] = normals[:, k]
    for s in range(result.tau.shape[0]):
        tau = result.tau[s].reshape(n, 3).astype(np.float32)
        for k, axis in enumerate("xyz"):
            cols[f"tau{scale_tag(result, s)}_{axis}"] = tau[:, k]
    for name, arr in result.parts.items():
        cols[name] = arr.reshape(n).astype(np.float32)
    rgb = score_colors(result.score.reshape(n), result.threshold)
    for k, c in enumerate(("red", "green", "blue")):
        cols[c] = rgb[:, k]
    return cols


def cloud_columns(cloud: Cloud) -> dict[str, np.ndarray]:
    """Flat (N,) arrays of a plain cloud: x y z, then every field (a field with a trailing
    axis of k becomes name_0 .. name_{k-1}); booleans become uint8."""
    n = cloud.size
    xyz = cloud.xyz.reshape(n, 3)
    cols = {"x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2]}
    for name, arr in cloud.fields.items():
        a = np.asarray(arr)
        if a.dtype == bool:
            a = a.astype(np.uint8)
        if a.dtype.kind not in "fiu":
            continue
        flat = a.reshape(n, -1)
        if flat.shape[1] == 1:
            cols[name] = flat[:, 0]
        else:
            for k in range(flat.shape[1]):
                cols[f"{name}_{k}"] = flat[:, k]
    return cols
