"""Free space from rays: the map cells a sensor's beams crossed low over the ground.

A return on traversable ground at x, seen from the sensor at o, says more than its own
cell holds: the beam from o to x passed through every cell under its path. Where it ran
at most ``clearance`` above or below x's height along up, anything in its way standing
taller than that would have stopped it there, so when ``clearance`` is the score's step
limit (0.2 m), no obstacle a robot cannot step over stands on its path over that stretch
(``free_stretches``), as far as the return vouches for the ground: its last ``reach``
(1 m, the score's own ground reach) across up. The map cells that stretch crosses
(``cells_crossed``) are free by ray: on a spinning lidar's scan they fill the gaps between
the rings on a road, while the ground right behind a car or a wall, which no beam came
down to, stays unknown. A beam that ends on an obstacle, or on a point left unscored,
frees nothing, and a hole vetoes (``free_cells``): a return found below the ground the
free beams claim in its cell shows a ditch, and the cells its beam crossed below that
claim stay unknown. The map (``tt3d.maps.top_down_map``) lets a cell's own points win: a
cell holding an obstacle point stays an obstacle, whatever beams crossed it.

What rays cannot see: the part of a ditch or a drop that no beam came down into below its
rim (the strip behind the near rim, as wide as the gap between two beams there), and
anything thinner than the gap between two beams.

Geometry in cell units, as ``tt3d.maps`` lays out its grid: u grows along the columns, v
along the rows, cell (r, c) is the half-open square [c, c + 1) x [r, r + 1), as a point is
put in a cell (each point of the plane lies in one cell); a segment crosses the cells that
hold one of its points.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from tt3d.cloud import where_valid

#: how far ground may rise or fall a metre (tan 10 degrees, the terrain score's allowance;
#: ``Rays.rise``'s default: ``tt3d.frame.sensor_rays`` passes the score's own)
RISE = float(np.tan(np.radians(10.0)))


@dataclass(frozen=True)
class Rays:
    """How a map finds free space from rays: ``origin`` (3,) the sensor position in the
    cloud's frame, metres; ``clearance`` metres: the stretch of each beam within this
    height of its return counts (the step limit); ``reach`` metres: and within this
    horizontal distance of it (the score's own ground reach: a return vouches for the
    ground that far around it, no farther); ``rise``: how far ground may rise or fall a
    metre (the score's, tan 10 degrees)."""

    origin: np.ndarray
    clearance: float
    reach: float = 1.0
    rise: float = RISE


def free_stretches(returns: np.ndarray, origin: np.ndarray, up: np.ndarray,
                   clearance) -> np.ndarray:
    """(K,) parameter t0 of each beam o -> x where its free stretch begins: the beam's
    points o + t (x - o), t0 <= t <= 1, lie within ``clearance`` of x's height along the
    unit vector ``up``: t0 = max(0, 1 - clearance / |(x - o) . up|); 0 for a level beam.

    returns : (K, 3) metres. origin, up : (3,). clearance : metres, a number or (K,).

    >>> free_stretches(np.array([[4.0, 0, -1], [4.0, 0, 0]]), np.zeros(3),
    ...                np.array([0, 0, 1.0]), 0.25).tolist()
    [0.75, 0.0]
    """
    rise = np.abs((returns - origin) @ up)
    with np.errstate(divide="ignore"):
        return np.maximum(0.0, 1.0 - clearance / rise)


def across(d: np.ndarray, up: np.ndarray) -> np.ndarray:
    """(K,) length of (K, 3) vectors ``d`` across the unit vector ``up`` (on the ground
    plane), metres."""
    return np.linalg.norm(d - np.outer(d @ up, up), axis=1)


def stretch_starts(ground: np.ndarray, rays: Rays, up: np.ndarray) -> np.ndarray:
    """(K, 3) where the free stretch of each beam from ``rays.origin`` to the (K, 3)
    traversable returns ``ground`` begins: ``free_stretches`` within ``rays.clearance``,
    cut to the last ``rays.reach`` metres across ``up`` (no cut for a return right below
    the sensor)."""
    d = ground - rays.origin
    with np.errstate(divide="ignore"):
        t0 = np.maximum(free_stretches(ground, rays.origin, up, rays.clearance),
                        1.0 - rays.reach / across(d, up))
    return rays.origin + t0[:, None] * d


def cells_crossed(u0, v0, u1, v1, rows: int, cols: int) -> np.ndarray:
    """(rows * cols,) bool: the cells of a rows x cols grid that hold a point of any segment
    (u0, v0)-(u1, v1) ((K,) float arrays, cell units; see the module doc). Points on the
    grid's far edges (u = cols, v = rows) count in its last column and row.

    >>> cells_crossed(np.array([0.5]), np.array([0.5]), np.array([2.5]), np.array([1.5]),
    ...               2, 3).reshape(2, 3).astype(int).tolist()
    [[1, 1, 0], [0, 1, 1]]
    """
    out = np.zeros(rows * cols, bool)
    walk = _walk(u0, v0, u1, v1, rows, cols)
    if walk is not None:
        _mark(*walk, rows, cols, out, _NONE, _NONE, _NONE, _NONE, 0.0, 0.0)
    return out


_NONE = np.zeros(0)  # no claims: ``_mark`` only marks


def _walk(u0, v0, u1, v1, rows: int, cols: int):
    """The segments ready for ``_mark``: each from its lower end (so that both directions
    round alike), clipped to the grid (Liang-Barsky), with its first and last column and
    its index in the input; None if none is left."""
    if rows == 0 or cols == 0 or len(u0) == 0:
        return None
    u0, v0, u1, v1 = (np.ascontiguousarray(a, np.float64) for a in (u0, v0, u1, v1))
    out = np.empty((4, len(u0)))
    c_lo = np.empty(len(u0), np.int64)
    c_hi = np.empty(len(u0), np.int64)
    index = np.empty(len(u0), np.int64)
    n = _clipped(u0, v0, u1, v1, float(rows), float(cols), out, c_lo, c_hi, index)
    if not n:
        return None
    return out[0, :n], out[1, :n], out[2, :n], out[3, :n], c_lo[:n], c_hi[:n], index[:n]


@njit(cache=True, nogil=True)
def _clipped(u0, v0, u1, v1, rows, cols, out, c_lo, c_hi, index):
    """``_walk``'s segments into ``out`` (4, K) (u0, v0, u1, v1), their columns and input
    index; returns how many are left. Numpy's arithmetic, operation for operation (the
    ``maximum`` and ``minimum`` of the clip keep the first of equals, as numpy's do)."""
    n = 0
    for k in range(u0.shape[0]):
        a0, b0, a1, b1 = u0[k], v0[k], u1[k], v1[k]
        if a1 < a0 or (a1 == a0 and b1 < b0):  # from the lower end
            a0, a1 = a1, a0
            b0, b1 = b1, b0
        du = a1 - a0
        dv = b1 - b0
        lo = 0.0
        hi = 1.0
        keep = True
        for side in range(4):
            if side == 0:
                p, q = -du, a0
            elif side == 1:
                p, q = du, cols - a0
            elif side == 2:
                p, q = -dv, b0
            else:
                p, q = dv, rows - b0
            if p == 0.0:
                if q < 0.0:
                    keep = False
                continue
            t = q / p
            if p < 0.0:
                lo = lo if lo >= t else t
            else:
                hi = hi if hi <= t else t
        if not keep or not lo <= hi:
            continue
        out[0, n] = a0 + lo * du
        out[1, n] = b0 + lo * dv
        out[2, n] = a0 + hi * du
        out[3, n] = b0 + hi * dv
        # clipped ends may lie a rounding outside the grid: clamp the columns
        c_lo[n] = np.int64(min(max(np.floor(out[0, n]), 0.0), cols - 1.0))
        c_hi[n] = np.int64(min(max(np.floor(out[2, n]), 0.0), cols - 1.0))
        index[n] = k
        n += 1
    return n


@njit(cache=True, nogil=True)
def _mark(u0, v0, u1, v1, c_lo, c_hi, index, rows, cols, out, claim, a1, b1, h1, rise,
          cell):
    """Set in ``out`` every cell each segment (u0, v0) <= (u1, v1) crosses; where ``claim``
    has cells, also claim[cell] = max(itself, h1 - rise x cell x the distance from the
    cell's centre to (a1, b1)), of the segment's input ``index``.

    Column by column: a segment's part over column c spans u in [max(u0, c), min(u1,
    c + 1)], and there the rows from the floor of its lowest v to the floor of its highest.
    A column's part is closed at its left end and open at its right where it runs on into
    the next column: the cells are half-open, so a segment that only touches a cell's far
    edge or corner does not cross it (multiply first: exact on lattices)."""
    with_claim = claim.shape[0] > 0
    for k in range(u0.shape[0]):
        s0 = u0[k]
        s1 = u1[k]
        du = s1 - s0
        dv = v1[k] - v0[k]
        level = du > 0
        for c in range(c_lo[k], c_hi[k] + 1):
            ua = max(s0, float(c))
            ub = min(s1, c + 1.0)
            if level:
                va = v0[k] + ((ua - s0) * dv) / du
                vb = v0[k] + ((ub - s0) * dv) / du
            else:
                va = v0[k]
                vb = v1[k]
            open_end = level and s1 >= c + 1.0 and c + 1 < cols
            low = min(va, vb)
            high = max(va, vb)
            r_lo = np.floor(low)
            # rising toward an open end: its top is not reached; a row starting there is
            # not crossed
            r_hi = np.ceil(high) - 1.0 if open_end and vb > va else np.floor(high)
            r_lo = min(max(r_lo, 0.0), rows - 1.0)
            r_hi = min(max(max(r_hi, r_lo), 0.0), rows - 1.0)
            for r in range(int(r_lo), int(r_hi) + 1):
                at = r * cols + c
                out[at] = True
                if with_claim:
                    i = index[k]
                    if rise >= 0.0 and not claim[at] < h1[i]:
                        continue  # this claim, h1 less a fall, cannot raise the cell's
                    far = np.hypot(c + 0.5 - a1[i], r + 0.5 - b1[i]) * cell
                    h = h1[i] - rise * far
                    if h > claim[at]:
                        claim[at] = h


def free_cells(points: np.ndarray, traversable: np.ndarray, rays: Rays, up: np.ndarray,
               uv, rows: int, cols: int, cell: float) -> tuple[np.ndarray, np.ndarray]:
    """(free, holes), each (rows * cols,) bool: the cells free by ray, and the cells a beam
    would have freed but a hole vetoed (2. below), before a cell's own points win.

    points : (M, 3) the scored returns, metres, in the frame of ``rays.origin``;
    traversable : (M,) bool; up : (3,); uv : a function of (K, 3) points giving their
    (u, v) in the grid's cell units; cell : the grid's cell, metres.

    1. Each beam to a traversable return frees the cells its free stretch crosses
       (``stretch_starts``), and claims ground there at its return's height along up less
       what ground falling at ``rays.rise`` a metre from the return could drop by there (a
       cell keeps the highest claim).
    2. A hole vetoes: a return (any label) lying below the ground claimed in its own cell
       by more than ground may fall across a cell (``rays.rise`` x ``cell`` metres) shows
       that the ground is not where the claims put it: a ditch, whose far wall or floor the
       beams reach below the rim. Its beam, over the stretch where it runs below that
       claim, frees none of the cells it crosses: it passed through where the ground was
       claimed, so there is none there, and what lies below is unknown.
    """
    size = rows * cols
    free = np.zeros(size, bool)
    claim = np.full(size, -np.inf)
    ground = where_valid(points, traversable)
    if not len(ground):
        return free, free.copy()
    height = points @ up
    u, v = uv(points)
    a1, b1, h1 = u[traversable], v[traversable], height[traversable]
    a0, b0 = uv(stretch_starts(ground, rays, up))
    walk = _walk(a0, b0, a1, b1, rows, cols)
    if walk is not None:  # the lowest the ground may lie, falling from the return at rise
        _mark(*walk, rows, cols, free, claim, a1, b1, h1, float(rays.rise), float(cell))
    inside = (u >= 0) & (u <= cols) & (v >= 0) & (v <= rows)
    own = np.full(len(points), -1)
    own[inside] = (np.minimum(np.floor(v[inside]), rows - 1) * cols
                   + np.minimum(np.floor(u[inside]), cols - 1)).astype(np.int64)
    below = np.where(own >= 0, claim[np.maximum(own, 0)], -np.inf) - height
    hole = below > rays.rise * cell
    if hole.any():
        x = where_valid(points, hole)
        origin = rays.origin
        rising = (x - origin) @ up > 0  # the whole beam ran lower than its end
        t1 = np.where(rising, 0.0, free_stretches(x, origin, up, below[hole]))
        a0, b0 = uv(origin + t1[:, None] * (x - origin))
        holes = free & cells_crossed(a0, b0, u[hole], v[hole], rows, cols)
        return free & ~holes, holes
    return free, np.zeros(size, bool)
