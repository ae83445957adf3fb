"""What a score needs to know about the whole cloud, computed once so that tiles share it.

A tile scored with its neighbours' points within ``reach`` (tt3d.tiles) sees every point's
neighbourhood complete; what it cannot see are the parameters that depend on the whole
cloud. They are these, and nothing else:

- ``centre``: the exact offset subtracted before any arithmetic (``exact_centre``);
- ``size``: the point count N of eq. 2's radii r_c = 2**c / sqrt(N);
- ``up``: the ground's up direction (method terrain);
- ``anchor``: where the step envelope's cells start along the ground axes (method terrain);
- ``corner``: where the support's cells start (method terrain: ``tt3d.engine.cells``).

``WholeCloud.of`` computes them from the valid points in memory; ``CloudStats`` gathers the
same from chunks (any chunking gives the same result: minima, maxima and counts only), so
an out-of-core run and an in-memory run of one cloud agree bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tt3d.params import ScoreParams


def exact_centre(pts: np.ndarray) -> np.ndarray:
    """(3,) an offset near the centre of the points' bounding box whose subtraction is
    exact for every coordinate (``exact_centre_of_bounds``); (M, 3) float64 points."""
    if not len(pts):
        return np.zeros(pts.shape[1])
    return exact_centre_of_bounds(pts.min(axis=0), pts.max(axis=0))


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
    (3,) metres, the smallest centred coordinates: the support cells' first corner."""

    centre: np.ndarray
    size: int
    up: np.ndarray | None = None
    up_from: str | None = None
    anchor: np.ndarray | None = None
    corner: np.ndarray | None = None

    @classmethod
    def of(cls, points: np.ndarray, origin: np.ndarray, size: int,
           params: ScoreParams) -> WholeCloud:
        """From the (M, 3) valid points of a cloud of ``size`` points seen from ``origin``."""
        from tt3d.engine.ground import estimate_up

        centre = exact_centre(points)
        if params.method != "terrain":
            return cls(centre, size)
        up, up_from = given_up(params)
        if not len(points):
            return cls(centre, size, up, up_from)
        pts = points - centre
        if up is None:
            up, up_from = estimate_up(pts, np.asarray(origin, np.float64) - centre)
        return cls(centre, size, up, up_from, ground_anchor(pts, up), pts.min(axis=0))

    @classmethod
    def from_record(cls, rec: dict) -> WholeCloud:
        """The inverse of ``record``."""
        def arr(v):
            return None if v is None else np.array(v, np.float64)

        return cls(arr(rec["centre"]), int(rec["size"]), arr(rec["up"]), rec["up_from"],
                   arr(rec["anchor"]), arr(rec.get("corner")))

    def record(self) -> dict:
        """JSON-ready, for a run's record (and to check a resumed run's)."""
        return {"centre": [float(v) for v in self.centre], "size": int(self.size),
                "up": None if self.up is None else [float(v) for v in self.up],
                "up_from": self.up_from,
                "anchor": None if self.anchor is None else [float(v) for v in self.anchor],
                "corner": None if self.corner is None else [float(v) for v in self.corner]}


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
    """The whole cloud's box, count and mean, gathered chunk by chunk (``add``)."""

    def __init__(self):
        self.lo = np.full(3, np.inf)
        self.hi = np.full(3, -np.inf)
        self.valid = 0
        self.size = 0
        self.total = np.zeros(3)

    def add(self, xyz: np.ndarray) -> None:
        """A chunk's points (K, 3), NaN rows invalid (counted in ``size``, not ``valid``)."""
        ok = np.isfinite(xyz).all(axis=1)
        pts = xyz[ok]
        self.size += len(xyz)
        if len(pts):
            self.lo = np.minimum(self.lo, pts.min(axis=0))
            self.hi = np.maximum(self.hi, pts.max(axis=0))
            self.valid += len(pts)
            self.total += pts.sum(axis=0)

    @property
    def centre(self) -> np.ndarray:
        if not self.valid:
            return np.zeros(3)
        return exact_centre_of_bounds(self.lo, self.hi)

    @property
    def mean(self) -> np.ndarray:
        return self.total / max(self.valid, 1)
