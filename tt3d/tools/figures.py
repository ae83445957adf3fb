"""``tt3d sweep`` and ``tt3d view``: the paper's Figs. 2 and 4 as pictures."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tt3d import io
from tt3d.errors import ParameterError
from tt3d.io import mapfiles
from tt3d.io.plan import check_plan
from tt3d.params import ScoreParams


def parse_scales(text: str) -> list[int]:
    """'1..12' or '5,6,8' -> scale indices.

    >>> parse_scales("3..6"), parse_scales("5,7")
    ([3, 4, 5, 6], [5, 7])
    """
    try:
        if ".." in text:
            lo, hi = (int(v) for v in text.split(".."))
            scales = list(range(lo, hi + 1))
        else:
            scales = [int(v) for v in text.split(",")]
    except ValueError:
        scales = []
    if not scales or len(scales) > 24 or not all(-30 <= c <= 60 for c in scales):
        raise ParameterError("scales", f"must be 'a..b' or 'a,b,c' (at most 24, in -30..60), "
                             f"got {text!r}")
    return scales


def sweep_file(src: Path, out: Path, scales: list[int], normals: str = "scale",
               cell: float = 0.05, up=None, fmt=None, read=None, force=False) -> dict:
    """``tt3d sweep``: the paper's Fig. 2 for a frame."""
    from tt3d.render import sweep

    if normals not in ("scale", "base"):
        raise ParameterError("normals", f"must be one of ['scale', 'base'], got {normals!r}")
    check_plan([out], [src], force)
    cloud = io.load(src, fmt, read)
    image = sweep(cloud, scales, normals, cell, up)
    mapfiles.write_png(out, image, force)
    return {"input": str(src), "output": str(out), "scales": scales,
            "radii": [2.0 ** c / np.sqrt(cloud.size) for c in scales]}


def _threshold_of(score: np.ndarray, label: np.ndarray) -> float:
    """The colour ramp's scale for a scored file (its threshold is not in it): the score
    between its largest traversable and its smallest obstacle score, else 1."""
    ok = np.isfinite(score)
    below, above = score[ok & (label == 0)], score[ok & (label == 1)]
    if below.size and above.size:
        return float((below.max() + above.min()) / 2)
    return 1.0


def _score_up(cloud) -> np.ndarray:
    """The ground's up the default score finds for ``cloud`` (``engine.ground.estimate_up``:
    a plane near the sensor's usual up axis; +z for a georeferenced cloud)."""
    from tt3d.cloud import where_valid
    from tt3d.engine.ground import estimate_up

    pts = where_valid(cloud.xyz, cloud.valid)
    centre = pts.mean(axis=0)
    return estimate_up(pts - centre, cloud.origin - centre)[0]


def view_file(src: Path, out: Path, kind: str = "oblique", params: ScoreParams | None = None,
              up=None, fmt=None, read=None, force=False) -> dict:
    """``tt3d view``: the scored cloud in 3D (Fig. 4); IN scored already or scored now."""
    from tt3d.render import VIEWS, view

    if kind not in VIEWS:
        raise ParameterError("view", f"must be one of {list(VIEWS)}, got {kind!r}")
    check_plan([out], [src], force)
    from tt3d.io.columns import scored_fields

    cloud = io.load(src, fmt, read)
    if scored_fields(cloud) is not None:  # its labels say what is an obstacle
        score, label = scored_fields(cloud)
        threshold = _threshold_of(score, label)
        scored_by = "file"
        if up is None:  # the ground's up as the score finds it, not the dominant plane
            up = _score_up(cloud)
    else:
        from tt3d.engine.score import score_cloud

        result = score_cloud(cloud, params or ScoreParams())
        score, threshold, scored_by = result.score, result.threshold, "tt3d score defaults"
        label = None
        if up is None and result.up is not None:
            up = result.up
    image = view(cloud, score, threshold, kind, up=up, label=label)
    mapfiles.write_png(out, image, force)
    return {"input": str(src), "output": str(out), "view": kind, "scores": scored_by}
