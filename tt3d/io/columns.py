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
    rgb = score_colors(result.score.reshape(n), result.threshold)
    for k, c in enumerate(("red", "green", "blue")):
        cols[c] = rgb[:, k]
    return cols
