"""The terrain score's support: each point's neighbourhood, grown from the data, as blended
grid cells.

A rung of radius r cuts space into cubes of edge ``EDGE`` x r (``EDGE`` = 0.6), anchored at
``corner`` (the whole cloud's smallest centred coordinates, so the cubes move with the cloud
and every tile of it sees the same cubes). A point's support at that rung is the moments of
the points of the 3 x 3 x 3 cubes around its own, each cube weighted per axis by 1 - f, 1
and f for the cubes below, at and above the point's, f in [0, 1] the point's place within
its own cube along that axis. The weights move smoothly with the point (a point at the top
of its cube weighs the cube above fully, the one below not at all), so the support is
centred on the point like a ball of about r, and the sums come from the cubes' moments
(count, mean, co-moment about the mean) instead of a walk over the points. The count is the
sum of the weights (a real number).

The rungs are r0, r0 sqrt 2, r0 2, ... (``radius_ladder``). Their cubes form two chains:
the even rungs' edges are EDGE r0 times 2^j, the odd rungs' EDGE r0 sqrt 2 times 2^j, and
each coarser cube of a chain is the union of the 8 cubes of the rung two below (its integer
key halved), its moments merged from theirs (Chan et al.). A point's fractional place is
taken against its cube's own key, so the chain's cubes and the points' weights stay one
consistent grid.

Every point within its support lies within 2 x ``EDGE`` x r of the point along each axis
(the far side of a neighbour cube), so within ``REACH_FACTOR`` x r in 3D: a tile's halo
holds every point that can enter a support (``tt3d.tiles.grid.reach``).

Measured against the exact balls (and the two cube rungs) it replaced, every cloud of
``bench/accuracy.py`` in one run: docs/accuracy.md and docs/performance.md.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from tt3d.engine import threads
from tt3d.engine.cells import Cubes, coarser_cubes, finest_cubes, neighbour_cubes
from tt3d.engine.normals import eigenvalues3

GROWTH = math.sqrt(2.0)
SPREAD = 0.05  # a support qualifies when its middle eigenvalue >= SPREAD x the largest
EDGE = 0.6  # cube edge / rung radius
#: every point in a support lies within this many rung-top radii of the point (3D)
REACH_FACTOR = 2.0 * EDGE * math.sqrt(3.0)
#: the weight a support gathers on a level surface of unit density, per r^2: 2 EDGE r
#: along each axis (1 - f + 1 + f cube edges), where a ball of r would gather pi r^2
FOOTPRINT = (2.0 * EDGE) ** 2


class Support(NamedTuple):
    """Per point: covariance (M, 6: xx xy xz yy yz zz) of the chosen support, its weight
    (M,) and nominal radius (M,) in metres; NaN (weight 0) where no rung qualified."""

    cov: np.ndarray
    count: np.ndarray
    radius: np.ndarray

    @classmethod
    def empty(cls, m: int) -> Support:
        return cls(np.full((m, 6), np.nan), np.zeros(m), np.full(m, np.nan))


def radius_ladder(r0: float, r_max: float) -> list[float]:
    """r0, r0 sqrt 2, r0 2, ... up to and including the last radius <= r_max (+1e-9).

    >>> [round(r, 3) for r in radius_ladder(0.15, 0.6)]
    [0.15, 0.212, 0.3, 0.424, 0.6]
    """
    out = []
    k = 0
    while True:
        r = r0 * GROWTH ** k
        if r > r_max * (1 + 1e-9):
            return out
        out.append(r)
        k += 1


def blended_moments(points: np.ndarray, rows: np.ndarray, cubes: Cubes,
                    corner: np.ndarray) -> np.ndarray:
    """Packed moments (R, 10: weight, mean, population covariance) of the supports of the
    points ``points[rows]`` over ``cubes`` (see the module doc)."""
    own = cubes.cube_of[rows]
    need, slot = _used_cubes(own, len(cubes.flat))
    around = neighbour_cubes(cubes, need)
    out = np.empty((len(rows), 10))
    threads.split(_blend_rows, len(rows), np.ascontiguousarray(rows, np.int64), points,
                  np.asarray(corner, np.float64), cubes.edge, cubes.key, own,
                  slot, around, cubes.packed, out)
    return out


@njit(cache=True, nogil=True)
def _used_cubes(own, c):
    """The cubes (increasing) among ``c`` that hold a row's point, ``own`` (R,) each row's
    cube, and each row's place (R,) among them (numpy's mask, nonzero, cumsum and gather
    took 0.3 ms a rung)."""
    rank = np.full(c, -1, np.int64)
    for t in range(own.shape[0]):
        rank[own[t]] = 0
    n = 0
    for j in range(c):
        if rank[j] == 0:
            rank[j] = n
            n += 1
    need = np.empty(n, np.int64)
    for j in range(c):
        if rank[j] >= 0:
            need[rank[j]] = j
    slot = np.empty(own.shape[0], np.int64)
    for t in range(own.shape[0]):
        slot[t] = rank[own[t]]
    return need, slot


@njit(cache=True, nogil=True)
def _blend_rows(lo, hi, rows, points, corner, edge, key, own, slot, around, packed, out):
    """``blended_moments`` for rows lo..hi: sums shifted by the point itself."""
    w = np.empty((3, 3))
    for t in range(lo, hi):
        i = rows[t]
        c = own[t]
        for d in range(3):
            f = (points[i, d] - corner[d]) / edge - key[c, d]
            f = min(max(f, 0.0), 1.0)
            w[d, 0] = 1.0 - f
            w[d, 1] = 1.0
            w[d, 2] = f
        p0 = points[i, 0]
        p1 = points[i, 1]
        p2 = points[i, 2]
        a0 = a1 = a2 = a3 = a4 = a5 = a6 = a7 = a8 = a9 = 0.0
        o = 0
        for a in range(3):
            for b in range(3):
                wab = w[0, a] * w[1, b]
                for e in range(3):
                    n = around[slot[t], o]
                    o += 1
                    if n < 0:
                        continue
                    f = wab * w[2, e]
                    fc = f * packed[n, 0]
                    d0 = packed[n, 1] - p0
                    d1 = packed[n, 2] - p1
                    d2 = packed[n, 3] - p2
                    a0 += fc
                    a1 += fc * d0
                    a2 += fc * d1
                    a3 += fc * d2
                    a4 += f * packed[n, 4] + fc * (d0 * d0)
                    a5 += f * packed[n, 5] + fc * (d0 * d1)
                    a6 += f * packed[n, 6] + fc * (d0 * d2)
                    a7 += f * packed[n, 7] + fc * (d1 * d1)
                    a8 += f * packed[n, 8] + fc * (d1 * d2)
                    a9 += f * packed[n, 9] + fc * (d2 * d2)
        u0 = a1 / a0
        u1 = a2 / a0
        u2 = a3 / a0
        out[t, 0] = a0
        out[t, 1] = p0 + u0
        out[t, 2] = p1 + u1
        out[t, 3] = p2 + u2
        out[t, 4] = max(a4 / a0 - u0 * u0, 0.0)
        out[t, 5] = a5 / a0 - u0 * u1
        out[t, 6] = a6 / a0 - u0 * u2
        out[t, 7] = max(a7 / a0 - u1 * u1, 0.0)
        out[t, 8] = a8 / a0 - u1 * u2
        out[t, 9] = max(a9 / a0 - u2 * u2, 0.0)


def grown_support(points: np.ndarray, r0: float, r_max: float, min_count: int,
                  spread: float, corner: np.ndarray | None = None
                  ) -> tuple[Support, Support]:
    """Grow each point's support over ``radius_ladder(r0, r_max)`` until it qualifies: a
    weight of at least ``min_count`` points whose middle covariance eigenvalue is at least
    ``spread`` x the largest (spread in two directions: not one lidar ring). Returns that
    support's moments and the next rung's (the same where the ladder ends), per point of
    the (M, 3) ``points``; the cubes start at ``corner`` (3,), default the points' smallest
    coordinates. Each rung is computed only for the points that still need it."""
    points = np.ascontiguousarray(points, np.float64)
    m = points.shape[0]
    chosen, wider = Support.empty(m), Support.empty(m)
    level = np.full(m, -1)  # ladder index of the chosen support, -1 while none
    if corner is None:  # the grid at the points' own corner: it moves with a translation
        corner = points.min(axis=0)
    corner = np.asarray(corner, np.float64)
    rows = np.arange(m)
    chains: list[Cubes] = []
    for k, r in enumerate(radius_ladder(r0, r_max)):
        if not len(rows):
            break
        if k < 2:  # the two chains' finest cubes: r0 and r0 sqrt 2
            chains.append(finest_cubes(points, EDGE * r0 * GROWTH ** k, corner))
        else:
            chains[k % 2] = coarser_cubes(chains[k % 2])
        packed = blended_moments(points, rows, chains[k % 2], corner)
        keep = np.empty(len(rows), np.bool_)
        threads.split(_climb, len(rows), rows, packed, level, k, float(r), float(min_count),
                      float(spread), *chosen, *wider, keep)
        rows = rows[keep]
    # chosen at the ladder's top rung (rows by index: a boolean mask of the (M, 6)
    # covariances took 1.6 times as long)
    last = np.flatnonzero((level >= 0) & ~np.isfinite(wider.radius))
    for mine, theirs in zip(wider, chosen):
        mine[last] = theirs[last]
    return chosen, wider


@njit(cache=True, nogil=True)
def _climb(lo, hi, rows, packed, level, k, r, min_count, spread, cov, count, radius,
           wide_cov, wide_count, wide_radius, keep):
    """Rung ``k`` (radius ``r``) for rows lo..hi of ``rows`` and their ``packed`` moments:
    a point chosen at rung k - 1 takes it as its wider support; a point with none yet
    takes it as its chosen one if it qualifies (``level`` = k). ``keep``: the point still
    needs the next rung (none yet, or chosen here)."""
    for t in range(lo, hi):
        i = rows[t]
        if level[i] == k - 1 and k > 0:
            _put(packed, t, r, wide_cov, wide_count, wide_radius, i)
        elif level[i] < 0 and _qualifying(packed, t, min_count, spread):
            _put(packed, t, r, cov, count, radius, i)
            level[i] = k
        keep[t] = level[i] < 0 or level[i] == k


@njit(cache=True, nogil=True, inline="always")
def _put(packed, t, r, cov, count, radius, i):
    for c in range(6):
        cov[i, c] = packed[t, 4 + c]
    count[i] = packed[t, 0]
    radius[i] = r


@njit(cache=True, nogil=True, inline="always")
def _qualifying(packed, i, min_count, spread):
    """Weight >= ``min_count`` and middle eigenvalue >= ``spread`` x largest. Most supports
    are decided by the covariance's trace T and the sum M of its principal 2 x 2 minors,
    without the eigenvalues (l0 <= l1 <= l2; M = l2 (l0 + l1) + l0 l1, l2 <= T <= 3 l2):
    l1 < s l2 would give M < (2 s + s^2) T^2, and l1 >= s l2 gives M >= s T^2 / 9. The
    bounds have slack wherever they decide (a factor 1 + 1e-9 keeps rounding out), so
    the answer is the eigenvalues' (86 % of the OS1 scan's tests, all of a frame's)."""
    if not packed[i, 0] >= min_count:
        return False
    c00, c01, c02 = packed[i, 4], packed[i, 5], packed[i, 6]
    c11, c12, c22 = packed[i, 7], packed[i, 8], packed[i, 9]
    t = c00 + c11 + c22
    m = (c00 * c11 - c01 * c01) + (c00 * c22 - c02 * c02) + (c11 * c22 - c12 * c12)
    if t > 0.0 and m >= (2.0 * spread + spread * spread) * t * t * (1.0 + 1e-9):
        return True
    if m < spread * t * t / 9.0 * (1.0 - 1e-9):
        return False
    _, mid, big = eigenvalues3(c00, c01, c02, c11, c12, c22)
    return big > 0.0 and mid >= spread * big
