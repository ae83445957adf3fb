"""Obstacle / traversable from the score.

The paper assumes most of a frame is traversable. The automatic threshold therefore sits
above the bulk of the scores: median + k x MAD (median absolute deviation, unscaled) of the
valid scores, k = 2 by default. A score above the threshold is an obstacle (high score =
obstacle, the paper's polarity; docs/method.md gives the measurement behind it).
"""

from __future__ import annotations

import numpy as np


def auto_threshold(score: np.ndarray, mads: float = 2.0) -> float:
    """median + ``mads`` x MAD of the finite entries of ``score``; NaN if there are none.

    >>> auto_threshold(np.array([0.0, 1.0, 1.0, 2.0, 9.0]))
    3.0
    """
    s = score[np.isfinite(score)]
    if s.size == 0:
        return float("nan")
    med = float(np.median(s))
    return med + mads * float(np.median(np.abs(s - med)))


def classify(score: np.ndarray, threshold, mads: float = 2.0) -> tuple[float, np.ndarray]:
    """Labels (int8: 1 obstacle, 0 traversable, -1 unscored) and the threshold used."""
    t = auto_threshold(score, mads) if threshold == "auto" else float(threshold)
    return t, labels_at(score, t)


def labels_at(score: np.ndarray, threshold: float) -> np.ndarray:
    """int8 labels of ``score`` (any shape): 1 above ``threshold``, 0 at or below, -1 NaN."""
    label = np.full(score.shape, -1, np.int8)
    ok = np.isfinite(score)
    label[ok] = (score[ok] > threshold).astype(np.int8)
    return label
