"""What a score needs to know about the whole cloud, computed once so that tiles share it.

A tile scored with its neighbours' points within ``reach`` (tt3d.tiles) sees every point's
neighbourhood complete; what it cannot see are the parameters that depend on the whole
cloud. They are these, and nothing else:

- ``centre``: the exact offset subtracted before any arithmetic (``exact_centre``);
- ``size``: the point count N of eq. 2's radii r_c = 2**c / sqrt(N);
- ``up``: the ground's up direction (method terrain);
- ``anchor``: where the step envelope's cells start along the ground axes (method terrain);
- ``corner``: where the support's cells start (method terrain: ``tt3d.engine.cells``);
- ``support_top``: the support ladder's top radius (method terrain): ``max_support_radius``,
  or farther where the cloud's typical point spacing needs it (``support_top``);
- ``bare``: the bare earth at survey scale (method terrain: ``tt3d.engine.bare``), from the
  lowest return of every cell of a grid over the whole cloud's box;
- ``sensor``: where the points were seen from, centred (method terrain: the visible-ground
  rule, ``tt3d.engine.visible``), or None (``sensor_position``).

``WholeCloud.of`` computes them from the valid points in memory; ``CloudStats`` gathers the
same from chunks (any chunking gives the same result: minima, maxima and counts only), so
an out-of-core run and an in-memory run of one cloud agree bit for bit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from tt3d.engine.bare import BareEarth, BareGrid, lowest
from tt3d.engine.support import FOOTPRINT
from tt3d.params import ScoreParams

SPACING_CUBE = 4.0  # metres: the world cubes the typical point spacing is counted in
BALL_SPACINGS = 5  # the ladder's top holds this many times support_points at that spacing
CUBE_ROWS = 4_000_000  # chunks' cube rows held before CloudStats merges them


def exact_centre(pts: np.ndarray) -> np.ndarray:
    """(3,) an offset near the centre of the points' bounding box whose subtraction is
    exact for every coordinate (``exact_centre_of_bounds``); (M, 3) float64 points."""
    if not len(pts):
        return np.zeros(pts.shape[1])
    return exact_centre_of_bounds(*column_bounds(pts))


def column_bounds(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi), each (3,): the smallest and largest of each column of (M >= 1, 3) points,
    a column at a time (numpy reduces one column 10-25 times as fast as axis 0 of an (M, 3)
    array; the same values)."""
    return (np.array([points[:, k].min() for k in range(3)]),
            np.array([points[:, k].max() for k in range(3)]))


def exact_centre_of_bounds(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(D,) an offset for coordinates within [lo, hi] (D,) whose subtraction is exact for
    every float64 in that box, so that differences of centred points equal differences of
    the file's points bit for bit (ball membership as defined, also on lattice data).

    Per axis: the box's middle rounded to a power of two no finer than the largest
    magnitude's ulp, so the offset is a multiple of every coordinate's ulp. Then ``x - c`` is
    a multiple of the ulp u of the smallest magnitude a in the box, and exact when
    |x - c| <= 2**52 u for both ends; a box that holds 0 (a = 0), or too wide for that, gets
    the offset 0 (subtracting 0 is exact). Only the box is used: any chunking of a cloud
    gives the same offset.
    """
    lo = np.asarray(lo, np.float64)
    hi = np.asarray(hi, np.float64)
    big = np.maximum(np.abs(lo), np.abs(hi))
    quantum = np.exp2(np.ceil(np.log2(np.maximum(np.spacing(big), 1e-300))) + 1)
    centre = np.round((lo / 2 + hi / 2) / quantum) * quantum
    small = np.where((lo <= 0) & (hi >= 0), 0.0, np.minimum(np.abs(lo), np.abs(hi)))
    with np.errstate(over="ignore"):
        far = np.maximum(np.abs(lo - centre), np.abs(hi - centre))
        exact = (small > 0) & (far <= np.exp2(52) * np.spacing(small))
    return np.where(exact, centre, 0.0)


@dataclass(frozen=True)
class WholeCloud:
    """centre : (3,) metres, subtracted first (exact). size : N, the cloud's point count
    (m * n if organized) for eq. 2. up : (3,) unit vector, or None (methods other than
    terrain). up_from : how up was found. anchor : (2,) metres, the smallest centred
    coordinates along ``ground_axes(up)``: the step envelope's first cell corner. corner :
    (3,) metres, the smallest centred coordinates: the support cells' first corner.
    sensor : (3,) metres, centred, the sensor's position, or None (``sensor_position``)."""

    centre: np.ndarray
    size: int
    up: np.ndarray | None = None
    up_from: str | None = None
    anchor: np.ndarray | None = None
    corner: np.ndarray | None = None
    support_top: float | None = None
    bare: BareEarth | None = field(default=None, repr=False)
    sensor: np.ndarray | None = None

    @classmethod
    def of(cls, points: np.ndarray, origin: np.ndarray, size: int, params: ScoreParams,
           world: bool = False) -> WholeCloud:
        """From the (M, 3) valid points of a cloud of ``size`` points seen from ``origin``
        (``world``: the cloud is in a world or georeferenced frame, ``sensor_position``)."""
        return cls.without_ground(points, size, params).with_ground(points, origin, params,
                                                                    world)

    @classmethod
    def without_ground(cls, points: np.ndarray, size: int,
                       params: ScoreParams) -> WholeCloud:
        """``of`` but for the ground (``up``, ``up_from``, ``anchor``, ``bare``: None):
        the centre, the size and, for method terrain, the support's ``corner`` and
        ``support_top``, all a score's support needs; ``with_ground`` adds the rest."""
        box = column_bounds(points) if len(points) else None
        centre = exact_centre_of_bounds(*box) if box else exact_centre(points)
        if params.method != "terrain" or not len(points):
            return cls(centre, size)
        return cls(centre, size, corner=box[0] - centre,  # the centred box: exact
                   support_top=support_top(params, typical_spacing(cube_counts(points))))

    def with_ground(self, points: np.ndarray, origin: np.ndarray, params: ScoreParams,
                    world: bool = False) -> WholeCloud:
        """This (``without_ground`` of the same points) with the ground of method
        terrain: ``up`` (given or fitted: tt3d.engine.ground), its ``anchor``, the bare
        earth over the points' box and the ``sensor`` (``sensor_position``, ``world`` as
        there). Unchanged for the other methods."""
        from tt3d.engine.frame_notes import frame_notes, tell
        from tt3d.engine.ground import estimate_up

        if params.method != "terrain":
            return self
        up, up_from = given_up(params)
        if not len(points):
            return replace(self, up=up, up_from=up_from)
        pts = points - self.centre
        if up is None:
            up, up_from = estimate_up(pts, np.asarray(origin, np.float64) - self.centre)
        lo = self.corner
        hi = np.array([pts[:, k].max() for k in range(3)])  # the centred box's top: exact
        grid = BareGrid.of(lo, hi, up, len(pts))
        mean = np.array([points[:, k].mean() for k in range(3)])  # a column at a time
        sensor = sensor_position(origin, mean, world)
        sensor = None if sensor is None else sensor - self.centre
        tell(frame_notes(pts, sensor, up, up_from == "given"))
        return replace(self, up=up, up_from=up_from, anchor=ground_anchor(pts, up),
                       bare=BareEarth.of(grid, lowest(grid, pts), ground_rise()),
                       sensor=sensor)

    @classmethod
    def from_record(cls, rec: dict) -> WholeCloud:
        """The inverse of ``record``."""
        def arr(v):
            return None if v is None else np.array(v, np.float64)

        return cls(arr(rec["centre"]), int(rec["size"]), arr(rec["up"]), rec["up_from"],
                   arr(rec["anchor"]), arr(rec.get("corner")), rec.get("support_top"),
                   sensor=arr(rec.get("sensor")))

    def record(self) -> dict:
        """JSON-ready, for a run's record (and to check a resumed run's)."""
        return {"centre": [float(v) for v in self.centre], "size": int(self.size),
                "up": None if self.up is None else [float(v) for v in self.up],
                "up_from": self.up_from,
                "anchor": None if self.anchor is None else [float(v) for v in self.anchor],
                "corner": None if self.corner is None else [float(v) for v in self.corner],
                "support_top": None if self.support_top is None else float(self.support_top),
                "sensor": None if self.sensor is None else [float(v) for v in self.sensor]}

    def for_points(self, centred: np.ndarray) -> WholeCloud:
        """This, with the bare earth cropped to the cells of (K, 3) centred ``centred``
        points (a tile's): the same values for them, less to send to a worker."""
        return self if self.bare is None else replace(self, bare=self.bare.crop(centred))


def sensor_position(origin, mean, world: bool) -> np.ndarray | None:
    """(3,) the position the points were seen from: the cloud's ``origin``, or None where
    that is no sensor's: a cloud in a world or georeferenced frame (``world``), or one whose
    points' ``mean`` (3,) lies farther than ``GEO_OFFSET`` (10 km) from it (a projected
    survey stored without a coordinate system)."""
    from tt3d.engine.ground import GEO_OFFSET

    origin = np.asarray(origin, np.float64)
    if world or not np.linalg.norm(np.asarray(mean, np.float64) - origin) <= GEO_OFFSET:
        return None
    return origin


def ground_rise() -> float:
    """tan of the ground slope of method terrain: how much ground may rise a metre."""
    from tt3d.engine.terrain import GROUND_SLOPE

    return math.tan(math.radians(GROUND_SLOPE))


def cube_counts(points: np.ndarray) -> np.ndarray:
    """(C,) how many of (M, 3) points (the file's coordinates) lie in each occupied cube of
    ``SPACING_CUBE`` metres of the world grid (cubes at multiples of it), in key order."""
    return _cubes(points)[1]


def _cubes(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The occupied cubes' keys (C, 3) int64 in order, and their point counts (C,)."""
    if not len(points):
        return np.zeros((0, 3), np.int64), np.zeros(0, np.int64)
    cols = [np.floor(points[:, j] / SPACING_CUBE).astype(np.int64) for j in range(3)]
    low = np.array([c.min() for c in cols])
    span = np.array([c.max() for c in cols]) - low + 1
    volume = float(np.prod(span.astype(np.float64)))
    if volume >= 2.0**62:  # too wide for one integer key
        return np.unique(np.stack(cols, axis=1), axis=0, return_counts=True)
    flat = ((cols[0] - low[0]) * span[1] + (cols[1] - low[1])) * span[2] + (cols[2] - low[2])
    if volume <= 4.0 * len(flat):  # a dense count: no sort
        counts = np.bincount(flat, minlength=int(np.prod(span)))
        flat = np.flatnonzero(counts)
        counts = counts[flat]
    else:
        flat, counts = np.unique(flat, return_counts=True)
    out = np.empty((len(flat), 3), np.int64)
    out[:, 0], rest = np.divmod(flat, span[1] * span[2])
    out[:, 1], out[:, 2] = np.divmod(rest, span[2])
    return out + low, counts


def typical_spacing(counts: np.ndarray) -> float:
    """Metres between neighbouring points on a surface at the density a typical point
    sees: the count of the cube that holds the median point (the median of the occupied
    cubes' counts ``counts`` weighted by those counts) spread over a cube's face. Weighted
    by points, the slivers of cubes a cloud's edges cut carry little weight, and a sensor
    scan's dense near field outweighs its sparse far rings: the ladder of a lidar scan or
    a camera frame keeps ``max_support_radius``."""
    if not len(counts):
        return 0.0
    ordered = np.sort(counts)
    seen = np.cumsum(ordered)
    return SPACING_CUBE / math.sqrt(float(ordered[np.searchsorted(seen, seen[-1] / 2)]))


def support_top(params: ScoreParams, spacing: float) -> float:
    """The ladder's top radius (metres): ``max_support_radius``, or, for a sparser cloud,
    the rung whose support holds ``BALL_SPACINGS`` x ``support_points`` points of a level
    surface at its typical spacing (``support.FOOTPRINT`` r^2 of surface: an airborne
    survey at 1.5-2.5 m spacing: 9-15 m; a lidar scan or a camera frame: the parameter)."""
    return max(params.max_support_radius,
               spacing * math.sqrt(BALL_SPACINGS * params.support_points / FOOTPRINT))


def given_up(params: ScoreParams) -> tuple[np.ndarray | None, str | None]:
    """The up direction the parameters fix (unit (3,)), or (None, None)."""
    if params.up is None:
        return None, None
    up = np.asarray(params.up, np.float64)
    return up / np.linalg.norm(up), "given"


def ground_anchor(centred: np.ndarray, up: np.ndarray) -> np.ndarray:
    """(2,) the smallest coordinates of (M, 3) centred points along ``ground_axes(up)``."""
    from tt3d.engine.terrain import along, ground_axes

    e1, e2 = ground_axes(up)
    return np.array([along(centred, e1).min(), along(centred, e2).min()])


class CloudStats:
    """The whole cloud's box, count, mean and occupied cubes (``cube_counts``), gathered
    chunk by chunk (``add``)."""

    def __init__(self, cubes: bool = True):
        self.count_cubes = cubes  # only method terrain needs them (its ladder's top)
        self.lo = np.full(3, np.inf)
        self.hi = np.full(3, -np.inf)
        self.valid = 0
        self.size = 0
        self.total = np.zeros(3)
        self.sums: list = []  # each chunk's valid sum (3,), in order: ``total``'s terms
        self._cubes = [np.zeros((0, 3), np.int64)]  # chunks' occupied cube keys, counts
        self._counts = [np.zeros(0, np.int64)]
        self._rows = 0

    def add(self, xyz: np.ndarray) -> np.ndarray:
        """A chunk's points (K, 3), NaN rows invalid (counted in ``size``, not ``valid``);
        returns its valid points (V, 3)."""
        ok = np.isfinite(xyz[:, 0]) & np.isfinite(xyz[:, 1]) & np.isfinite(xyz[:, 2])
        pts = xyz[ok]
        self.size += len(xyz)
        if len(pts):
            lo, hi = column_bounds(pts)
            self.lo = np.minimum(self.lo, lo)
            self.hi = np.maximum(self.hi, hi)
            self.valid += len(pts)
            self._add_sums([pts.sum(axis=0)])
            if self.count_cubes:
                self._hold([_cubes(pts)])
        return pts

    def add_stats(self, other: CloudStats) -> None:
        """A part of the cloud gathered apart (an input a worker read), as if its chunks
        had been added here in their order (``total`` gets the same float additions:
        ``other.sums`` one by one)."""
        self.size += other.size
        if not other.valid:
            return
        self.lo = np.minimum(self.lo, other.lo)
        self.hi = np.maximum(self.hi, other.hi)
        self.valid += other.valid
        self._add_sums(other.sums)
        if self.count_cubes:
            self._hold(zip(other._cubes, other._counts))

    def settled(self) -> CloudStats:
        """This, with the cubes held from each chunk merged (as ``cube_counts`` does): what
        a worker sends back."""
        if len(self._cubes) > 1:
            self._merge()
        return self

    def _add_sums(self, sums) -> None:
        for s in sums:
            self.total += s
            self.sums.append(s)

    def _hold(self, parts) -> None:
        """(keys, counts) of occupied cubes kept until merged (bounded by CUBE_ROWS)."""
        for keys, counts in parts:
            self._cubes.append(keys)
            self._counts.append(counts)
            self._rows += len(keys)
        if self._rows > CUBE_ROWS:  # bound the memory: merge what is held
            self._merge()

    def _merge(self) -> None:
        keys, inverse = np.unique(np.concatenate(self._cubes), axis=0, return_inverse=True)
        counts = np.bincount(inverse.ravel(), np.concatenate(self._counts),
                             minlength=len(keys)).astype(np.int64)
        self._cubes, self._counts, self._rows = [keys], [counts], len(keys)

    @property
    def cube_counts(self) -> np.ndarray:
        """(C,) points in each occupied cube, as ``cube_counts`` of all valid points."""
        return self.settled()._counts[0]

    @property
    def centre(self) -> np.ndarray:
        if not self.valid:
            return np.zeros(3)
        return exact_centre_of_bounds(self.lo, self.hi)

    @property
    def mean(self) -> np.ndarray:
        return self.total / max(self.valid, 1)
