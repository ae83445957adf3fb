"""Frozen parameter sets, validated before any work starts."""

from __future__ import annotations

import math
import numbers
import os
from dataclasses import asdict, dataclass, fields

from tt3d.errors import ParameterError

NORMAL_MODES = ("scale", "base")
METHODS = ("terrain", "paper", "don", "slope", "unevenness")
THRESHOLD_RULES = ("default", "auto")
#: per method: (scales, threshold rule). Measured in docs/accuracy.md.
METHOD_DEFAULTS = {
    "terrain": (None, 1.0),  # max(slope / slope_limit, step / step_limit) > 1
    "slope": ((5, 12), 20.0),  # degrees: a 20 degree slope against the frame's terrain
    "don": ((5, 12), math.sin(math.radians(10.0))),  # the same limit as a DoN magnitude
    "paper": ((6, 12), "auto"),
    "unevenness": ((5, 12), "auto"),
}


#: what each kind of parameter value may be (``_check_types``), and how to say it
_KINDS = {
    "text": (lambda v: isinstance(v, str), "a string"),
    "count": (lambda v: isinstance(v, numbers.Integral) and not isinstance(v, bool),
              "an integer"),
    "metres": (lambda v: _real(v), "a number"),
    "pair": (lambda v: _numbers(v, numbers.Integral), "two integers"),
    "vector": (lambda v: _numbers(v, numbers.Real), "a sequence of numbers"),
    "threshold": (lambda v: isinstance(v, str) or _real(v), "a number or a rule name"),
}


def _real(v) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, bool)


def _numbers(v, kind) -> bool:
    if isinstance(v, (str, bytes)) or not hasattr(v, "__len__"):
        return False
    return all(isinstance(x, kind) and not isinstance(x, bool) for x in v)


def _check_types(params, kinds: dict) -> None:
    """ParameterError naming the first field of ``params`` whose value is not of its kind
    (``kinds``: field -> a ``_KINDS`` key, ending in "?" where None is allowed)."""
    for f in fields(params):
        kind = kinds[f.name]
        value = getattr(params, f.name)
        if kind.endswith("?"):
            if value is None:
                continue
            kind = kind[:-1]
        ok, words = _KINDS[kind]
        if not ok(value):
            raise ParameterError(f.name, f"must be {words}, got {value!r}")


@dataclass(frozen=True, kw_only=True)
class ScoreParams:
    """Parameters of the score (eqs. 1-5) and its classification.

    method : "terrain" (default: slope of each point's surface against the ground's up
        direction and step height above the local ground, on neighbourhoods grown from the
        data; ``tt3d.engine.terrain``), "paper" (eqs. 1-5, literally), "slope" (the angle in
        degrees between the fine and the coarse normal, DoN as an angle), "don" (difference
        of normals at the two radii, PCL's DoN magnitude, 0..1) or "unevenness" (1 - length
        of the mean base normal in the fine ball); docs/accuracy.md measures them.
    scales : (fine, coarse) scale indices c of eq. 2, r_c = 2**c / sqrt(m * n); None = the
        method's default (5, 12; the paper's 6, 12). Not used by "terrain".
    radii : (fine, coarse) radii in metres; when given they replace ``scales`` in eq. 2.
    normals : "scale" (PCA normals recomputed in the ball of each scale's radius) or
        "base" (one set of PCA normals from a small neighbourhood, reused at every scale).
    normal_k : neighbours (the point included) of the base normals' PCA.
    normal_radius : metres; if set, base normals use this ball instead of ``normal_k``.
    min_points : a ball with fewer points gives no normal and no deviation (NaN).
    threshold : "default" (the method's: 20 degrees for slope, the same limit for DoN, else
        "auto"), "auto" (median + ``auto_mads`` x MAD of the valid scores) or a number.
    threads : engine threads; 0 means every core. Results do not depend on it.
    up : (3,) the ground's up direction in the cloud's frame ("terrain"); None = estimated
        (``tt3d.engine.ground``).
    slope_limit : degrees; "terrain" calls a surface steeper than this an obstacle.
    step_limit : metres; "terrain" calls a point this far above the local ground an obstacle.
    clearance : metres; the robot's height: a point more than this above the local ground
        under it is overhead ("terrain": part ``overhead``): the robot passes under it, and
        the top-down map decides each cell from the points below it. Its label stays what
        its surface is (a tree's canopy is a tree's, as annotators label it). Only in a
        cloud seen from a sensor (``tt3d.engine.whole.sensor_position``).
    support_radius, max_support_radius : metres; "terrain" grows each point's support (the
        blended grid cubes of ``tt3d.engine.support``) from the first radius to at most the
        second, or farther in a cloud sparser than that allows
        (``tt3d.engine.whole.support_top``); ``radius`` overrides nothing here: it is the
        paper's.
    support_points : fewest points (the weights' sum) of a "terrain" support.
    """

    method: str = "terrain"
    scales: tuple[int, int] | None = None
    radii: tuple[float, float] | None = None
    normals: str = "scale"
    normal_k: int = 16
    normal_radius: float | None = None
    min_points: int = 3
    threshold: float | str = "default"
    auto_mads: float = 2.0
    threads: int = 0
    up: tuple[float, float, float] | None = None
    slope_limit: float = 30.0
    step_limit: float = 0.2
    clearance: float = 1.5
    support_radius: float = 0.15
    max_support_radius: float = 2.4
    support_points: int = 10

    def resolved(self) -> ScoreParams:
        """These parameters with the method's defaults filled in (scales, threshold)."""
        from dataclasses import replace

        if self.method not in METHODS:
            raise ParameterError("method", f"must be one of {list(METHODS)}, got {self.method!r}")
        scales, threshold = METHOD_DEFAULTS[self.method]
        return replace(self, scales=tuple(self.scales) if self.scales is not None else scales,
                       threshold=threshold if self.threshold == "default" else self.threshold)

    def validate(self) -> ScoreParams:
        """Return self resolved (``resolved``), or raise ParameterError naming the bad value
        and what is allowed."""
        _check_types(self, _SCORE_KINDS)
        self = self.resolved()
        self._validate_terrain()
        if self.method == "terrain":
            if self.scales is not None or self.radii is not None:
                raise ParameterError(
                    "scales and radii are the paper's radius rule (method paper, slope, don, "
                    "unevenness); method terrain grows each point's support from the data "
                    "(support_radius .. max_support_radius)")
        else:
            self._validate_scales()
        if self.radii is not None:
            if len(self.radii) != 2:
                raise ParameterError("radii",
                                     f"must be two numbers 'fine,coarse', got {self.radii}")
            if not all(math.isfinite(r) and r > 0 for r in self.radii):
                raise ParameterError("radii", f"must be positive metres, got {self.radii}")
            if not self.radii[0] < self.radii[1]:
                raise ParameterError("radii",
                                     f"must be increasing (fine < coarse), got {self.radii}")
        if self.method not in METHODS:
            raise ParameterError("method", f"must be one of {list(METHODS)}, got {self.method!r}")
        if self.normals not in NORMAL_MODES:
            raise ParameterError("normals",
                                 f"must be one of {list(NORMAL_MODES)}, got {self.normals!r}")
        if not 3 <= self.normal_k <= 1000:
            raise ParameterError("normal_k", f"must be in 3..1000, got {self.normal_k}")
        if self.normal_radius is not None and not (
                math.isfinite(self.normal_radius) and self.normal_radius > 0):
            raise ParameterError("normal_radius",
                                 f"must be positive metres, got {self.normal_radius}")
        if not 2 <= self.min_points <= 100_000:
            raise ParameterError("min_points", f"must be in 2..100000, got {self.min_points}")
        if isinstance(self.threshold, str):
            if self.threshold not in THRESHOLD_RULES:
                raise ParameterError("threshold",
                                     f"must be a number or one of {list(THRESHOLD_RULES)}, "
                    f"got {self.threshold!r}")
        elif not math.isfinite(self.threshold):
            raise ParameterError("threshold", f"must be finite, got {self.threshold}")
        if not (math.isfinite(self.auto_mads) and self.auto_mads >= 0):
            raise ParameterError("auto_mads", f"must be >= 0, got {self.auto_mads}")
        if not (isinstance(self.threads, int) and self.threads >= 0):
            raise ParameterError("threads", f"must be >= 0 (0 = every core), got {self.threads}")
        return self

    def _validate_scales(self) -> None:
        if len(self.scales) != 2 or any(not isinstance(c, int) for c in self.scales):
            raise ParameterError("scales", f"must be two integers 'fine,coarse', got {self.scales}")
        if not self.scales[0] < self.scales[1]:
            raise ParameterError("scales",
                                 "must be increasing (fine < coarse), got "
                                 f"{self.scales[0]},{self.scales[1]}")
        if not all(-30 <= c <= 60 for c in self.scales):
            raise ParameterError("scales", f"must lie in -30..60, got {self.scales}")

    def _validate_terrain(self) -> None:
        if self.up is not None and not (
                len(self.up) == 3 and all(math.isfinite(v) for v in self.up)
                and any(v != 0 for v in self.up)):
            raise ParameterError("up", f"must be three finite numbers, not all 0, got {self.up}")
        for name, lo, hi in (("slope_limit", 0.0, 90.0), ("step_limit", 0.0, 1e3),
                             ("clearance", 0.0, 1e4),
                             ("support_radius", 0.0, 1e4), ("max_support_radius", 0.0, 1e4)):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and lo < v <= hi):
                raise ParameterError(name, f"must be in ({lo:g}, {hi:g}], got {v}")
        if self.max_support_radius < self.support_radius:
            raise ParameterError("max_support_radius", f"({self.max_support_radius}) must be >= "
                                 f"support_radius ({self.support_radius})")
        if not (isinstance(self.support_points, int) and 3 <= self.support_points <= 10_000):
            raise ParameterError("support_points", f"must be in 3..10000, got "
                                 f"{self.support_points}")

    def radii_for(self, size: int) -> tuple[float, float]:
        """Radii in metres for a cloud of ``size`` points (m * n if organized): eq. 2. For
        "terrain", the first and largest support radius."""
        if self.method == "terrain" and self.radii is None:
            return (float(self.support_radius), float(self.max_support_radius))
        if self.radii is not None:
            return tuple(float(r) for r in self.radii)
        return tuple(2.0 ** c / math.sqrt(max(size, 1)) for c in self.resolved().scales)

    def thread_count(self) -> int:
        return self.threads or (os.cpu_count() or 1)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["scales"] = None if self.scales is None else list(self.scales)
        d["radii"] = None if self.radii is None else list(self.radii)
        d["up"] = None if self.up is None else [float(v) for v in self.up]
        return d


_SCORE_KINDS = {
    "method": "text", "scales": "pair?", "radii": "vector?", "normals": "text",
    "normal_k": "count", "normal_radius": "metres?", "min_points": "count",
    "threshold": "threshold", "auto_mads": "metres", "threads": "count", "up": "vector?",
    "slope_limit": "metres", "step_limit": "metres", "clearance": "metres",
    "support_radius": "metres",
    "max_support_radius": "metres", "support_points": "count",
}


#: how a map finds its free cells (``MapOptions.free_space``)
FREE_SPACE = ("rays", "points")
#: where a map_server map puts its origin (``MapOptions.map_server_frame``)
MAP_FRAMES = ("ground", "sensor")


@dataclass(frozen=True, kw_only=True)
class MapOptions:
    """Parameters of the top-down map (``tt3d.maps.top_down_map``).

    cell : metres, or None to fit the data (``tt3d.maps.auto_cell``).
    up : (3,) the map's up direction, or None: the score's up (method terrain), else the
        dominant plane of the points.
    free_space : "rays" (default): for a cloud seen from its sensor (not a world or
        georeferenced frame), a cell a beam crossed low on its way to a traversable return
        is free (``tt3d.freespace``); "points": free only where the cell's own points are.
    map_server_frame : a ROS map_server map's origin: "ground" (default; in the map's own
        axes) or "sensor" (the origin and a yaw in the cloud's own x-y plane: a sensor
        scan's frame, REP 103).
    extent : the points the map covers (``tt3d.maps.map_extent``): None (default) the bulk
        of them (a stray return kilometres out is left out, and said), metres either side
        of the sensor along the map's axes, or inf: every point.
    """

    cell: float | None = None
    up: tuple[float, float, float] | None = None
    free_space: str = "rays"
    map_server_frame: str = "ground"
    extent: float | None = None

    def validate(self) -> MapOptions:
        """Return self, or raise ParameterError naming the bad value."""
        _check_types(self, {"cell": "metres?", "up": "vector?", "free_space": "text",
                            "map_server_frame": "text", "extent": "metres?"})
        if self.extent is not None and not (self.extent > 0 and not math.isnan(self.extent)):
            raise ParameterError("extent", f"must be positive metres (or inf), got "
                                           f"{self.extent}")
        for name, allowed in (("free_space", FREE_SPACE), ("map_server_frame", MAP_FRAMES)):
            if getattr(self, name) not in allowed:
                raise ParameterError(name, f"must be one of {list(allowed)}, got "
                                           f"{getattr(self, name)!r}")
        if self.cell is not None and not (
                isinstance(self.cell, (int, float)) and math.isfinite(self.cell)
                and self.cell > 0):
            raise ParameterError("cell", f"must be positive metres, got {self.cell}")
        if self.up is not None and not (
                len(self.up) == 3 and all(math.isfinite(v) for v in self.up)
                and any(v != 0 for v in self.up)):
            raise ParameterError("up", f"must be three finite numbers, not all 0, got {self.up}")
        return self

    def to_dict(self) -> dict:
        return {"cell": self.cell, "up": None if self.up is None else [float(v) for v in self.up],
                "free_space": self.free_space, "map_server_frame": self.map_server_frame,
                "extent": None if self.extent is None else (
                    "all" if math.isinf(self.extent) else float(self.extent))}
