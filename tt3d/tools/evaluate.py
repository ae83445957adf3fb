"""``tt3d eval``: a scored cloud against a truth file."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tt3d import io
from tt3d.errors import InputError


def evaluate_files(scored: Path, labels: Path) -> dict:
    """``tt3d eval``: a scored cloud against a truth file (tt3d simulate's NPZ or any cloud
    with a ``label`` field)."""
    from tt3d.evaluate import evaluate
    from tt3d.io.columns import scored_fields

    s = io.load(scored)
    if scored_fields(s) is None:
        raise InputError(scored, "not a scored cloud: no tt3d_score and tt3d_label fields")
    truth, distance = _truth(labels)
    score, label = scored_fields(s)
    if truth.shape != score.shape:
        raise InputError(labels, f"truth has shape {truth.shape}, the scored cloud "
                                 f"{score.shape}")
    if distance is None:
        distance = np.linalg.norm(s.xyz - s.origin, axis=-1)
    rec = evaluate(score, label, truth, distance)
    return {"scored": str(scored), "labels": str(labels)} | rec


def _truth(path: Path):
    if Path(path).suffix == ".npz":
        with np.load(path, allow_pickle=False) as z:
            if "label" in z.files and "xyz" not in z.files:
                key = "true_distance" if "true_distance" in z.files else "distance"
                dist = z[key] if key in z.files else None
                dist = None if dist is None else np.where(dist > 0, dist, np.nan)
                return z["label"].astype(np.int64), dist
    c = io.load(path)
    if "label" not in c.fields:
        raise InputError(path, "no label field to evaluate against")
    return np.asarray(c.fields["label"]).astype(np.int64), np.linalg.norm(
        c.xyz - c.origin, axis=-1)
