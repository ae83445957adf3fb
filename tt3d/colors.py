"""One colour ramp for clouds and maps: blue (traversable) to red (obstacle), as in the
paper's Fig. 4; grey for invalid or unknown."""

from __future__ import annotations

import numpy as np

# diverging blue - light grey - red ramp (Moreland's cool-warm end and middle points)
_STOPS = np.array([[59, 76, 192], [221, 221, 221], [180, 4, 38]], dtype=np.float64)
INVALID = (128, 128, 128)


def score_colors(score: np.ndarray, threshold: float) -> np.ndarray:
    """uint8 RGB of ``score.shape + (3,)``: 0 -> blue, threshold -> light grey,
    2 x threshold and above -> red; NaN -> grey.

    >>> score_colors(np.array([0.0, 1.0, 5.0, np.nan]), 1.0).tolist()
    [[59, 76, 192], [221, 221, 221], [180, 4, 38], [128, 128, 128]]
    """
    t = threshold if np.isfinite(threshold) and threshold > 0 else 1.0
    with np.errstate(invalid="ignore"):
        u = np.clip(np.nan_to_num(score / (2 * t), nan=0.0), 0.0, 1.0) * 2
    lo = np.minimum(u.astype(int), 1)
    f = (u - lo)[..., None]
    rgb = _STOPS[lo] * (1 - f) + _STOPS[lo + 1] * f
    rgb = np.rint(rgb).astype(np.uint8)
    rgb[~np.isfinite(score)] = INVALID
    return rgb
