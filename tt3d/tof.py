"""Cleaning of time-of-flight frames before back-projection: the artefacts the paper blamed
for its false obstacles (shadow edges, low signal near maximum range).

Each step marks pixels invalid and is counted, in this order:

- ``flags``: pixels whose camera flag image is non-zero (the camera's own invalid mask);
- ``amplitude``: amplitude below ``min_amplitude`` (off by default: amplitude units are
  the camera's own; low amplitude means a noisy range);
- ``max_range``: range beyond ``max_range`` metres (default: the camera model's, 7.5 m for
  the CamCube presets, the unambiguous range at 20 MHz);
- ``flying``: mixed ("flying") pixels at depth steps. Along any of the four pixel axes
  (horizontal, vertical, two diagonals), let a and b be the two opposite neighbours and a2,
  b2 the pixels one further out. The pixel is mixed if a and b differ by more than ``flying``
  x its range (a step across it), it is farther than ``flying / 2`` x its range from both (it
  lies between the two surfaces), and a agrees with a2 and b with b2 within ``flying / 2`` x
  its range (each side is a surface, so this is a step, not a steep slope). Default 0.05;
  0 turns it off.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tt3d.errors import ParameterError


@dataclass(frozen=True)
class ToFCleaning:
    min_amplitude: float | None = None
    use_flags: bool = True
    max_range: float | None = None
    flying: float = 0.05

    def validate(self) -> ToFCleaning:
        if self.min_amplitude is not None and not np.isfinite(self.min_amplitude):
            raise ParameterError("min_amplitude", f"must be a number, got {self.min_amplitude}")
        if self.max_range is not None and not self.max_range > 0:
            raise ParameterError("max_range", f"must be positive metres, got {self.max_range}")
        if not (np.isfinite(self.flying) and self.flying >= 0):
            raise ParameterError("flying", f"must be >= 0 (0 = off), got {self.flying}")
        return self


def flying_pixels(distance: np.ndarray, threshold: float) -> np.ndarray:
    """Boolean (H, W) mask of mixed pixels; see the module doc. NaN counts as no neighbour.

    >>> step = np.array([[1.0, 1.0, 1.0, 1.5, 2.0, 2.0, 2.0]] * 3)
    >>> flying_pixels(step, 0.05)[1].tolist()
    [False, False, False, True, False, False, False]
    >>> slope = np.array([[1.0, 1.1, 1.2, 1.3, 1.4, 1.5, 1.6]] * 3)
    >>> bool(flying_pixels(slope, 0.05).any())
    False
    """
    d = np.where(np.isfinite(distance) & (distance > 0), distance, np.nan)
    h, w = d.shape
    pad = np.pad(d, 2, constant_values=np.nan)

    def shifted(dy, dx):
        return pad[2 + dy:2 + dy + h, 2 + dx:2 + dx + w]

    out = np.zeros((h, w), bool)
    half = 0.5 * threshold * d
    for dy, dx in ((0, 1), (1, 0), (1, 1), (1, -1)):
        a, a2 = shifted(dy, dx), shifted(2 * dy, 2 * dx)
        b, b2 = shifted(-dy, -dx), shifted(-2 * dy, -2 * dx)
        with np.errstate(invalid="ignore"):
            step = np.abs(a - b) > threshold * d
            between = np.minimum(np.abs(d - a), np.abs(d - b)) > half
            surfaces = (np.abs(a - a2) <= half) & (np.abs(b - b2) <= half)
        out |= step & between & surfaces
    return out


def clean(distance: np.ndarray, amplitude: np.ndarray | None, flags: np.ndarray | None,
          cleaning: ToFCleaning, camera_max_range: float | None):
    """Return (distance with invalid pixels NaN, {step: pixels removed}) for (H, W) images."""
    d = np.where(np.isfinite(distance) & (distance > 0), distance, np.nan).astype(np.float64)
    report = {}

    def drop(name, mask):
        mask = mask & np.isfinite(d)
        report[name] = int(mask.sum())
        d[mask] = np.nan

    if flags is not None and cleaning.use_flags:
        drop("flags", np.asarray(flags) != 0)
    if amplitude is not None and cleaning.min_amplitude is not None:
        drop("amplitude", np.asarray(amplitude, np.float64) < cleaning.min_amplitude)
    limit = cleaning.max_range if cleaning.max_range is not None else camera_max_range
    if limit is not None:
        with np.errstate(invalid="ignore"):
            drop("max_range", d > limit)
    if cleaning.flying > 0:
        drop("flying", flying_pixels(d, cleaning.flying))
    return d, report
