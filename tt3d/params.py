"""Frozen parameter sets, validated before any work starts."""

from __future__ import annotations

import math
import os
from dataclasses import asdict, dataclass

from tt3d.errors import ParameterError

NORMAL_MODES = ("scale", "base")
METHODS = ("paper", "don", "slope", "unevenness")
THRESHOLD_RULES = ("default", "auto")
#: per method: (scales, threshold rule). Measured in docs/accuracy.md.
METHOD_DEFAULTS = {
    "slope": ((5, 12), 20.0),  # degrees: a 20 degree slope against the frame's terrain
    "don": ((5, 12), math.sin(math.radians(10.0))),  # the same limit as a DoN magnitude
    "paper": ((6, 12), "auto"),
    "unevenness": ((5, 12), "auto"),
}


@dataclass(frozen=True)
class ScoreParams:
    """Parameters of the score (eqs. 1-5) and its classification.

    method : "slope" (default: the angle in degrees between the fine and the coarse normal,
        DoN as an angle), "paper" (eqs. 1-5, literally), "don" (difference of normals at the
        two radii, PCL's DoN magnitude, 0..1) or "unevenness" (1 - length of the mean base
        normal in the fine ball); docs/accuracy.md measures them.
    scales : (fine, coarse) scale indices c of eq. 2, r_c = 2**c / sqrt(m * n); None = the
        method's default (5, 12; the paper's 6, 12).
    radii : (fine, coarse) radii in metres; when given they replace ``scales`` in eq. 2.
    normals : "scale" (PCA normals recomputed in the ball of each scale's radius) or
        "base" (one set of PCA normals from a small neighbourhood, reused at every scale).
    normal_k : neighbours (the point included) of the base normals' PCA.
    normal_radius : metres; if set, base normals use this ball instead of ``normal_k``.
    min_points : a ball with fewer points gives no normal and no deviation (NaN).
    threshold : "default" (the method's: 20 degrees for slope, the same limit for DoN, else
        "auto"), "auto" (median + ``auto_mads`` x MAD of the valid scores) or a number.
    workers : threads for the engine; 0 means every core.
    """

    method: str = "slope"
    scales: tuple[int, int] | None = None
    radii: tuple[float, float] | None = None
    normals: str = "scale"
    normal_k: int = 16
    normal_radius: float | None = None
    min_points: int = 3
    threshold: float | str = "default"
    auto_mads: float = 2.0
    workers: int = 0

    def resolved(self) -> ScoreParams:
        """These parameters with the method's defaults filled in (scales, threshold)."""
        from dataclasses import replace

        if self.method not in METHODS:
            raise ParameterError(f"method must be one of {list(METHODS)}, got {self.method!r}")
        scales, threshold = METHOD_DEFAULTS[self.method]
        return replace(self, scales=tuple(self.scales) if self.scales is not None else scales,
                       threshold=threshold if self.threshold == "default" else self.threshold)

    def validate(self) -> ScoreParams:
        """Return self resolved (``resolved``), or raise ParameterError naming the bad value
        and what is allowed."""
        self = self.resolved()
        if len(self.scales) != 2 or any(not isinstance(c, int) for c in self.scales):
            raise ParameterError(f"scales must be two integers 'fine,coarse', got {self.scales}")
        if not self.scales[0] < self.scales[1]:
            raise ParameterError(
                f"scales must be increasing (fine < coarse), got {self.scales[0]},{self.scales[1]}")
        if not all(-30 <= c <= 60 for c in self.scales):
            raise ParameterError(f"scales must lie in -30..60, got {self.scales}")
        if self.radii is not None:
            if len(self.radii) != 2:
                raise ParameterError(f"radii must be two numbers 'fine,coarse', got {self.radii}")
            if not all(math.isfinite(r) and r > 0 for r in self.radii):
                raise ParameterError(f"radii must be positive metres, got {self.radii}")
            if not self.radii[0] < self.radii[1]:
                raise ParameterError(f"radii must be increasing (fine < coarse), got {self.radii}")
        if self.method not in METHODS:
            raise ParameterError(f"method must be one of {list(METHODS)}, got {self.method!r}")
        if self.normals not in NORMAL_MODES:
            raise ParameterError(
                f"normals must be one of {list(NORMAL_MODES)}, got {self.normals!r}")
        if not 3 <= self.normal_k <= 1000:
            raise ParameterError(f"normal_k must be in 3..1000, got {self.normal_k}")
        if self.normal_radius is not None and not (
                math.isfinite(self.normal_radius) and self.normal_radius > 0):
            raise ParameterError(f"normal_radius must be positive metres, got {self.normal_radius}")
        if self.min_points < 2:
            raise ParameterError(f"min_points must be at least 2, got {self.min_points}")
        if isinstance(self.threshold, str):
            if self.threshold not in THRESHOLD_RULES:
                raise ParameterError(
                    f"threshold must be a number or one of {list(THRESHOLD_RULES)}, "
                    f"got {self.threshold!r}")
        elif not math.isfinite(self.threshold):
            raise ParameterError(f"threshold must be finite, got {self.threshold}")
        if not (math.isfinite(self.auto_mads) and self.auto_mads >= 0):
            raise ParameterError(f"auto_mads must be >= 0, got {self.auto_mads}")
        if self.workers < 0:
            raise ParameterError(f"workers must be >= 0 (0 = every core), got {self.workers}")
        return self

    def radii_for(self, size: int) -> tuple[float, float]:
        """Radii in metres for a cloud of ``size`` points (m * n if organized): eq. 2."""
        if self.radii is not None:
            return tuple(float(r) for r in self.radii)
        return tuple(2.0 ** c / math.sqrt(max(size, 1)) for c in self.resolved().scales)

    def thread_count(self) -> int:
        return self.workers or (os.cpu_count() or 1)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["scales"] = None if self.scales is None else list(self.scales)
        d["radii"] = None if self.radii is None else list(self.radii)
        return d
