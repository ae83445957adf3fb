"""One colour ramp for clouds and maps: blue (traversable) to red (obstacle), as in the
paper's Fig. 4; grey for invalid or unknown."""

from __future__ import annotations

import numpy as np

# diverging blue - light grey - red ramp (Moreland's cool-warm end and middle points)
#: traversable: blue at 0 to pale blue at the threshold; obstacle: salmon just over it to red
#: at twice it, so that an obstacle is red-ish however close to the threshold
_TRAVERSABLE = np.array([[59, 76, 192], [200, 210, 236]], dtype=np.float64)
_OBSTACLE = np.array([[244, 150, 122], [180, 4, 38]], dtype=np.float64)
INVALID = (128, 128, 128)


def score_colors(score: np.ndarray, threshold: float,
                 obstacle: np.ndarray | None = None) -> np.ndarray:
    """uint8 RGB of ``score.shape + (3,)``: a traversable point from blue (0) to pale blue
    (the threshold), an obstacle from salmon (just over it) to red (2 x threshold and
    above); NaN -> grey. ``obstacle`` (bool, score's shape): which points are obstacles (a
    scored file's labels), default score > threshold.

    >>> score_colors(np.array([0.0, 1.0, 1.01, 5.0, np.nan]), 1.0).tolist()
    [[59, 76, 192], [200, 210, 236], [243, 149, 121], [180, 4, 38], [128, 128, 128]]
    """
    t = threshold if np.isfinite(threshold) and threshold > 0 else 1.0
    s = np.nan_to_num(np.asarray(score, np.float64), nan=0.0)
    if obstacle is None:
        obstacle = s > t
    low = np.clip(s / t, 0.0, 1.0)[..., None]
    high = np.clip((s - t) / t, 0.0, 1.0)[..., None]
    rgb = np.where(obstacle[..., None], _OBSTACLE[0] * (1 - high) + _OBSTACLE[1] * high,
                   _TRAVERSABLE[0] * (1 - low) + _TRAVERSABLE[1] * low)
    rgb = np.rint(rgb).astype(np.uint8)
    rgb[~np.isfinite(score)] = INVALID
    return rgb
