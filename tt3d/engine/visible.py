"""Visible ground: a return seen *through* measured ground is not ground.

A ray stops at the first solid surface it meets. A return whose ray, over its last metre,
runs well below ground the sensor measured nearer along the same ray cannot have come
straight back from where it lies: it is a reflection (multipath off a wet road, a pole, a
car body) or a stray. Taken for the ground, such a return sinks the lower envelope around
it, and everything within the step envelope's reach then stands "above" it: on an urban
HDL-64E scan, four returns 0.5-0.6 m below a sidewalk made a 1 m disc of false obstacles
(issue 39).

A return of the step envelope's grid (``tt3d.engine.terrain.ground_envelope``: cells of
``cell`` metres in the plane normal to up, each holding its lowest height) is **seen
through the ground** when both hold:

1. **It lies in a closed depression**: lower than every occupied cell of the ring of cells
   whose centres lie ``RING_INNER``..``RING_OUTER`` (0.4..1 m) from its own cell's centre,
   each cell's lowest height less ground's ``rise`` (tan 10 degrees) x that distance, and
   the ring holds an occupied cell on the return's far side from the sensor. The cells
   nearer than 0.4 m are left out: strays come in clusters. This keeps ground seen under a
   canopy or a car (level with the ground around it), and the floor of a pit seen from above.
2. **Its ray runs below measured ground**: over the last ``LAST_METRE`` of the segment from
   the return toward the sensor, the ray crosses a cell (other than its own) whose lowest
   height is more than ``BELOW`` (0.1 m) above the ray everywhere within that cell. A ditch's
   floor is seen over its near rim, above it: kept.

Such a return is left out of its cell's lowest height (``drop_seen_through``); a cell left
with none holds no ground of its own (``NO_GROUND``) and takes its envelope from its
neighbours. The return itself stays below the ground (a negative step). It needs the sensor's
position: a cloud in a world or georeferenced frame, or one whose points lie farther than
10 km from its origin, has none (``tt3d.engine.whole.sensor_position``), and the rule is not
applied.

Coordinates here are the grid's: ``gu``, ``gv`` the position along the ground axes in cells
(a cell (a, b) is gu in [a, a + 1), gv in [b, b + 1)), ``h`` the height along up in metres.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from tt3d.engine import threads
from tt3d.engine.lowest import NO_GROUND
from tt3d.engine.lowest import slot as _slot

RING_INNER = 0.4  # metres: the depression's ring starts this far from the return's cell
RING_OUTER = 1.0  # metres: ... and ends here (the step envelope's reach)
BELOW = 0.1  # metres: a ray this far under a nearer cell's lowest return went through it
LAST_METRE = 1.0  # metres of the ray, back from the return, that are checked


def ring_offsets(cell: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cell offsets (du, dv) (K,) int64 whose centres lie RING_INNER..RING_OUTER metres from
    the origin cell's centre, nearest first, and their distances (K,) in metres."""
    k = int(math.floor(RING_OUTER / cell))
    du, dv = np.meshgrid(np.arange(-k, k + 1), np.arange(-k, k + 1), indexing="ij")
    dist = cell * np.hypot(du, dv)
    sel = (dist >= RING_INNER * (1 - 1e-12)) & (dist <= RING_OUTER * (1 + 1e-12))
    du, dv, dist = du[sel].ravel(), dv[sel].ravel(), dist[sel].ravel()
    order = np.argsort(dist, kind="stable")
    return du[order], dv[order], dist[order]


def seen_through(gu: np.ndarray, gv: np.ndarray, h: np.ndarray, iu: np.ndarray,
                 iv: np.ndarray, cell_of: np.ndarray, cells: np.ndarray, low: np.ndarray,
                 lone: np.ndarray, span: int, dense: bool, sensor: np.ndarray, cell: float,
                 rise: float) -> np.ndarray:
    """(M,) bool: which returns are seen through the ground (module doc).

    gu, gv, h : (M,) each return's grid position (cells) and height (metres). iu, iv : (M,)
    int64 its cell; cell_of : (M,) its index into ``low``. cells : (C,) sorted int64 keys
    u x span + v of the occupied cells; low : their lowest heights, (C,) in that order or,
    with ``dense``, the flat grid (nu x span,) of every cell (inf where empty); lone :
    low's shape, bool, the cells whose low was raised over some of their returns
    (``terrain.lone_lows``). sensor : (3,) the sensor's grid position and height (gu, gv,
    h). cell : metres. rise : tan of the ground slope.
    """
    du, dv, dist = ring_offsets(cell)
    ring_low = np.empty(low.shape[0])
    far_side = np.empty(low.shape[0], np.bool_)
    threads.split(_ring_rows, cells.shape[0], cells, low, lone, span, dense, du, dv,
                  rise * dist, sensor, ring_low, far_side)
    candidate = np.flatnonzero(_below_ring(cell_of, h, ring_low, far_side))
    out = np.zeros(h.shape[0], np.bool_)
    if candidate.size:
        reach = int(math.ceil(LAST_METRE / cell)) + 1
        threads.split(_ray_rows, candidate.shape[0], candidate, gu, gv, h, iu, iv, cells,
                      low, span, dense, sensor, cell, reach, out)
    return out


def drop_seen_through(low: np.ndarray, cell_of: np.ndarray, h: np.ndarray,
                      seen: np.ndarray) -> None:
    """Leave the returns ``seen`` (M,) bool out of their cells' lowest heights ``low``, in
    place: each such cell's low becomes the lowest of its other returns that count as its
    ground (no lower than its low so far: a lone low's stay out, ``terrain.lone_lows``), or
    ``NO_GROUND``. ``cell_of`` (M,) is each return's index into ``low``, ``h`` (M,) its
    height."""
    if not seen.any():
        return
    hit = np.zeros(low.shape[0], np.bool_)
    hit[cell_of[seen]] = True
    keep = hit[cell_of] & ~seen & (h >= low[cell_of])
    low[hit] = NO_GROUND
    np.minimum.at(low, cell_of[keep], h[keep])


@njit(cache=True, nogil=True)
def _ring_rows(lo, hi, cells, low, lone, span, dense, du, dv, lowered, sensor, ring_low,
               far_side):
    """For the occupied cells lo..hi (rows of ``cells``), at their index into ``low``: the
    lowest of the ring's lowest heights less ``lowered`` (K,), and whether the ring has an
    occupied cell on the far side from the sensor (its offset's dot product with the cell
    centre's direction from the sensor > 0). The ring is left as soon as its lowest is no
    higher than the cell's own low (then none of the cell's returns lies below it; not for a
    ``lone`` cell, whose low is above some of its returns): the value is then that bound,
    not the minimum, and decides the same."""
    for i in range(lo, hi):
        own = cells[i] if dense else np.int64(i)
        cu = cells[i] // span
        cv = cells[i] % span
        away_u = cu + 0.5 - sensor[0]
        away_v = cv + 0.5 - sensor[1]
        bound = low[own] if not lone[own] else -np.inf
        best = np.inf
        far = False
        for s in range(du.shape[0]):
            j = _slot(cells, low, span, dense, cu + du[s], cv + dv[s])
            if j < 0 or not low[j] < NO_GROUND:
                continue
            cand = low[j] - lowered[s]
            if cand < best:
                best = cand
                if best <= bound:
                    break
            if du[s] * away_u + dv[s] * away_v > 0.0:
                far = True
        ring_low[own] = best
        far_side[own] = far


@njit(cache=True, nogil=True)
def _below_ring(cell_of, h, ring_low, far_side):
    """(M,) bool: the returns lower than their cell's ring, with ring on their far side."""
    out = np.empty(h.shape[0], np.bool_)
    for p in range(h.shape[0]):
        c = cell_of[p]
        out[p] = far_side[c] and h[p] < ring_low[c]
    return out


@njit(cache=True, nogil=True)
def _ray_rows(lo, hi, candidate, gu, gv, h, iu, iv, cells, low, span, dense, sensor, cell,
              reach, out):
    """``seen_through``'s ray test for the returns ``candidate[lo:hi]``: every cell within
    ``reach`` cells of the return's own is tested for the part of the ray's last metre that
    lies over it (a slab clip in the grid's coordinates)."""
    for c in range(lo, hi):
        p = candidate[c]
        ru = sensor[0] - gu[p]  # the ray, return -> sensor, in cells and metres
        rv = sensor[1] - gv[p]
        rh = sensor[2] - h[p]
        length = math.sqrt((ru * cell) ** 2 + (rv * cell) ** 2 + rh * rh)
        if not length > 0.0:
            continue
        t_end = min(1.0, LAST_METRE / length)
        for a in range(iu[p] - reach, iu[p] + reach + 1):
            for b in range(iv[p] - reach, iv[p] + reach + 1):
                if a == iu[p] and b == iv[p]:
                    continue
                j = _slot(cells, low, span, dense, a, b)
                if j < 0 or not low[j] < NO_GROUND:
                    continue
                t0, t1 = _clip(gu[p], ru, a, 0.0, t_end)
                t0, t1 = _clip(gv[p], rv, b, t0, t1)
                if not t0 < t1:
                    continue
                top = max(h[p] + t0 * rh, h[p] + t1 * rh)  # the ray's highest over the cell
                if top < low[j] - BELOW:
                    out[p] = True
                    break
            if out[p]:
                break


@njit(cache=True, nogil=True, inline="always")
def _clip(start, step, lo_edge, t0, t1):
    """The part [t0, t1] of the ray's parameter where ``start + t x step`` lies in
    [lo_edge, lo_edge + 1] (empty: t0 >= t1)."""
    if step == 0.0:
        if start < lo_edge or start > lo_edge + 1.0:
            return 1.0, 0.0
        return t0, t1
    a = (lo_edge - start) / step
    b = (lo_edge + 1.0 - start) / step
    if a > b:
        a, b = b, a
    return max(t0, a), min(t1, b)
