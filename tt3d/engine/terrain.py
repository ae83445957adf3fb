"""tt3d's default score, ``terrain``: slope against the ground's up direction and step height
above a slope-limited local ground, on neighbourhoods grown from the data.

Three parts, each a pure function of (M, 3) float64 points (metres, centred):

1. **Support from the data** (``tt3d.engine.support.grown_support``): each point's
   neighbourhood starts at ``r0`` and grows by sqrt(2) until it holds at least
   ``min_count`` points that spread in two directions (middle covariance eigenvalue >=
   ``spread`` x largest: not one lidar ring). A support still degenerate at ``r_max`` gives
   no normal: the point is unknown. A rung of radius r is the 27 grid cubes of 0.6 r around
   the point, blended by the point's place in its own cube (the grid's corner is the whole
   cloud's, ``corner``). The radius depends on the point spacing around the point, not on
   the cloud's size, so dropping NaN points, shuffling or thinning a cloud leaves it
   (almost) unchanged.
2. **A ground reference obstacles cannot tilt** (tt3d.engine.ground): ``up`` given, else
   a RANSAC plane restricted to a cone around the sensor's usual up axis.
3. **Slope and step** (``slope_degrees``, ``step_height``): slope is the angle between a
   point's normal and up, folded to 0..90 degrees (a normal's sign says nothing about the
   surface); step is the point's height above the lower envelope of the cloud within
   ``reach`` metres, each neighbour cell raised by ``tan(GROUND_SLOPE)`` a metre of distance
   (ground no steeper than that gives no step). A cell whose lowest return lies more than
   ``reach`` below every other occupied cell within ``reach`` holds no ground of its own
   (``lone_lows``): ground does not fall by 45 degrees around one 0.2 m cell, a return
   there came back by multipath (KITTI's reflections 10 m under the road), and taking it
   for the ground would give every point within a metre of it a 10 m step.

The score is ``max(slope / slope_limit, step / step_limit)``: dimensionless, an obstacle
above 1 (either limit crossed). The slope counts only where the point stands above the
ground by more than the ground itself may rise within one cell (``on_ground``:
``cell x tan(ground_slope)``, 3.5 cm): a point on the lower envelope *is* the ground, and
a steep support there is tilted by the obstacle beside it (the foot of a rock, a box, a
trunk), not by its own surface. And only as part of something taller than the step limit
(``near_tall``: 3 points over it within 0.3 m): a rock or a curb lower than that is rough
ground the robot drives over. Except in a hollow (``hollow_cells``: level ground higher
on two opposite sides than ground may rise): there the lowest points are the hollow's own
floor and walls (a ditch, whose floor the sensor often cannot see, so that the foot of its
far wall is the lowest return), and their slope counts. A point whose support never qualified
(a lone ring far away, an isolated return, a degenerate cloud) has no surface and is
unknown (NaN).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from tt3d.engine import cells, threads, visible
from tt3d.engine.lowest import NO_GROUND
from tt3d.engine.lowest import slot as _slot
from tt3d.engine.normals import normals_and_slopes, normals_from_cov
from tt3d.engine.support import EDGE, SPREAD, Support, grown_support

CELL = 0.2  # metres: cells of the lower envelope
REACH = 1.0  # metres: how far the envelope looks for lower ground
GROUND_SLOPE = 10.0  # degrees: ground this steep gives no step
#: the step envelope uses a dense grid of cells while it has at most this many per point
DENSE_CELLS_PER_POINT = 16


def support_normals(points: np.ndarray, support: Support, up: np.ndarray) -> np.ndarray:
    """Unit PCA normals (M, 3) of the grown supports of (M, 3) ``points``, on the side of
    ``up``; NaN where no support qualified."""
    far = np.asarray(up, np.float64) * 1e12  # orientation toward "up": a point far above
    return normals_from_cov(support.cov, _weights(support), np.ascontiguousarray(points.T),
                            far, 3.0)


def _weights(support: Support) -> np.ndarray:
    """(M,) the supports' weights, 0 where none qualified (its covariance, NaN there, is
    then never read: a normal needs 3 points)."""
    return np.where(np.isfinite(support.radius), support.count, 0.0)


def normals_and_slope(points: np.ndarray, support: Support, wider: Support,
                      up: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``support_normals(points, support, up)`` (M, 3), and the slope (M,) in degrees: the
    smaller of those normals' and the ``wider`` supports' normals' ``slope_degrees``
    (NaN where neither support qualified), in one pass."""
    up = np.asarray(up, np.float64)
    return normals_and_slopes(support.cov, _weights(support), np.ascontiguousarray(points.T),
                              up * 1e12, wider.cov, _weights(wider), up, 3.0)


def slope_degrees(normals: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Angle (M,) in degrees between each normal (M, 3) and ``up`` (3,), folded to 0..90.

    >>> slope_degrees(np.array([[0, 0, -1.0], [1, 0, 0], [0.6, 0, 0.8]]), np.r_[0, 0, 1.0])
    array([ 0.        , 90.        , 36.86989765])
    """
    c = np.abs(normals @ np.asarray(up, np.float64))
    return np.degrees(np.arccos(np.minimum(c, 1.0)))


class Envelope(NamedTuple):
    """Per point (M,): ``step`` metres above the slope-limited lower envelope
    (``ground_envelope``); ``hollow`` True where the point's cell is a hollow
    (``hollow_cells``); ``over_cell`` metres above its own cell's lowest return (the ground
    under it, where the sensor saw that ground; negative in a cell with no ground of its
    own). The grid it was found on (``tt3d.engine.lowest``): ``low`` the cells' lowest
    heights (dense: every cell of the grid, inf where empty; else the occupied ones),
    ``cell_of`` (M,) int64 each point's index into ``low``, ``cells`` (C,) the sorted keys
    u x ``span`` + v of the occupied cells, ``dense``."""

    step: np.ndarray
    hollow: np.ndarray
    over_cell: np.ndarray
    low: np.ndarray
    cell_of: np.ndarray
    cells: np.ndarray
    span: int
    dense: bool


def step_height(points: np.ndarray, up: np.ndarray, cell: float, reach: float,
                rise: float, anchor: np.ndarray | None = None) -> np.ndarray:
    """Height (M,) in metres of each point above the slope-limited lower envelope: the
    ``step`` of ``ground_envelope`` (see there)."""
    return ground_envelope(points, up, cell, reach, rise, anchor).step


def ground_envelope(points: np.ndarray, up: np.ndarray, cell: float, reach: float,
                    rise: float, anchor: np.ndarray | None = None,
                    sensor: np.ndarray | None = None) -> Envelope:
    """Each point's step above the slope-limited lower envelope, and whether it lies in a
    hollow.

    points : (M, 3) float64. up : (3,) unit vector. The plane normal to ``up`` is cut into
    square cells of ``cell`` metres (axes ``ground_axes(up)``, corner at ``anchor`` (2,) along
    them, default the points' smallest coordinates: a tile passes the whole cloud's, so its
    cells are the whole cloud's); each occupied cell holds its
    lowest height. The envelope at a cell is the minimum, over occupied cells whose centres
    lie within ``reach`` metres of its centre, of that cell's lowest height plus ``rise`` x
    the centre distance; a point's step is its height minus its own cell's envelope (>= 0,
    except below a lone low: ``lone_lows``, with drop = ``reach``). The hollows are
    ``hollow_cells`` of the same lowest heights. With ``sensor`` (3,), the sensor's centred
    position, the returns seen through the ground are left out of their cells' lowest
    heights first (``tt3d.engine.visible``; after the lone lows).
    """
    up = np.asarray(up, np.float64)
    e1, e2 = ground_axes(up)
    h, u, v = (along(points, axis) for axis in (up, e1, e2))
    if anchor is None:  # anchored at the points: the grid moves with a translation
        anchor = (u.min(), v.min())
    gu = (u - anchor[0]) / cell  # the grid's coordinates, in cells
    gv = (v - anchor[1]) / cell
    iu = np.floor(gu).astype(np.int64)
    iv = np.floor(gv).astype(np.int64)
    first = (iu.min(), iv.min())
    iu -= first[0]  # the cells' numbering, not their place: the same cells
    iv -= first[1]
    du, dv, dist = _offsets_within(reach, cell)
    nu, nv = int(iu.max()) + 1, int(iv.max()) + 1
    away = (du != 0) | (dv != 0)  # the other cells: every offset but the cell's own
    du_o, dv_o, zero = du[away], dv[away], np.zeros(int(away.sum()))
    dense = nu * nv <= DENSE_CELLS_PER_POINT * len(h) + 2**20  # a grid of every cell: direct
    key = iu * nv + iv  # each point's index into the lowest heights (sparse: below)
    if dense:
        low = _lowest_dense(iu, iv, h, nu, nv)
        flat = low.reshape(-1)
        cells = np.flatnonzero(np.isfinite(flat))
        others = _envelope_dense(low, du_o, dv_o, zero)
        lone = lone_lows(flat, others.reshape(-1), key, h, reach)
    else:  # a survey's sparse cells: sorted keys, binary searches
        cells, inverse = np.unique(key, return_inverse=True)
        key = inverse.ravel()
        flat = low = np.full(len(cells), np.inf)
        np.minimum.at(low, key, h)
        others = _envelope(cells, low, nv, du_o, dv_o, zero)
        lone = lone_lows(low, others, key, h, reach)
    if sensor is not None:
        s_h, s_u, s_v = (along(np.asarray(sensor, np.float64)[None], axis)[0]
                         for axis in (up, e1, e2))
        grid_sensor = np.array([(s_u - anchor[0]) / cell - first[0],
                                (s_v - anchor[1]) / cell - first[1], s_h])
        seen = visible.seen_through(gu - first[0], gv - first[1], h, iu, iv, key, cells,
                                    flat, lone, nv, dense, grid_sensor, cell, rise)
        visible.drop_seen_through(flat, key, h, seen)
    if dense:
        env = _envelope_dense(low, du, dv, rise * dist)
        hollow = hollow_cells(cells, flat, nv, True, reach, cell, rise)
        return Envelope(h - env[iu, iv], hollow[key], h - flat[key], flat, key, cells, nv,
                        True)
    env = _envelope(cells, low, nv, du, dv, rise * dist)
    hollow = hollow_cells(cells, low, nv, False, reach, cell, rise)
    return Envelope(h - env[key], hollow[key], h - low[key], low, key, cells, nv, False)


def _offsets_within(reach: float, cell: float):
    """Cell offsets (du, dv) (K,) int64 whose centres lie within ``reach`` metres of the
    origin cell's (the origin included), and their distances (K,) in metres."""
    k = int(math.floor(reach / cell))
    du, dv = np.meshgrid(np.arange(-k, k + 1), np.arange(-k, k + 1), indexing="ij")
    dist = cell * np.hypot(du, dv)
    sel = dist <= reach * (1 + 1e-12)
    return du[sel].ravel(), dv[sel].ravel(), dist[sel].ravel()


#: the four lines through a cell along which a hollow is sought: the two axes, the diagonals
HOLLOW_LINES = np.array([(1, 0), (0, 1), (1, 1), (1, -1)])
#: a cell's 8 neighbours
RING = np.array([(a, b) for a in (-1, 0, 1) for b in (-1, 0, 1) if a or b])


def hollow_cells(cells: np.ndarray, low: np.ndarray, span: int, dense: bool, reach: float,
                 cell: float, rise: float) -> np.ndarray:
    """Which occupied cells lie in a hollow: along one of ``HOLLOW_LINES``, level ground
    on *both* sides within ``reach`` metres stands higher than the cell's lowest height by
    more than ground may rise over that distance (``rise`` x distance). Level ground: an
    occupied cell no higher than its lowest occupied 8-neighbour plus the rise over a
    diagonal, and not a lone low (a cell that sees only tree tops or a wall top is not
    ground). A ditch's floor, and the foot of its far wall where the floor is hidden, lie
    in a hollow; the ground at a rock's or a box's foot does not (open on one side).

    cells : (C,) sorted int64 keys u x span + v of the occupied cells. low : their lowest
    heights: (C,) in the order of ``cells``, or with ``dense`` a flat grid (nu x span,) of
    every cell, inf where empty. Returns bool, low's shape.
    """
    steps = int(math.floor(reach / cell))
    level = np.zeros(low.shape[0], np.bool_)
    threads.split(_level_rows, cells.shape[0], cells, low, span, dense, RING, cell, rise,
                  level)
    out = np.zeros(low.shape[0], np.bool_)
    threads.split(_hollow_rows, cells.shape[0], cells, low, span, dense, HOLLOW_LINES,
                  steps, reach, cell, rise, level, out)
    return out


@njit(cache=True, nogil=True)
def _level_rows(lo, hi, cells, low, span, dense, ring, cell, rise, level):
    """``hollow_cells``' first pass for the occupied cells lo..hi: level ground."""
    for i in range(lo, hi):
        own = cells[i] if dense else np.int64(i)
        cu = cells[i] // span
        cv = cells[i] % span
        lowest = np.inf
        for r in range(ring.shape[0]):
            j = _slot(cells, low, span, dense, cu + ring[r, 0], cv + ring[r, 1])
            if j >= 0 and low[j] < lowest:
                lowest = low[j]
        level[own] = low[own] < NO_GROUND and low[own] <= lowest + rise * cell * math.sqrt(2.0)


@njit(cache=True, nogil=True)
def _hollow_rows(lo, hi, cells, low, span, dense, lines, steps, reach, cell, rise, level,
                 out):
    """``hollow_cells``' second pass for the occupied cells lo..hi: along the lines."""
    for i in range(lo, hi):
        own = cells[i] if dense else np.int64(i)
        cu = cells[i] // span
        cv = cells[i] % span
        for a in range(lines.shape[0]):
            length = cell * math.sqrt(float(lines[a, 0] ** 2 + lines[a, 1] ** 2))
            lower_side = np.inf
            for sign in (1, -1):
                side = -np.inf  # the highest level rim, less the rise to it
                for s in range(1, steps + 1):
                    if length * s > reach * (1 + 1e-12):
                        break
                    j = _slot(cells, low, span, dense, cu + sign * s * lines[a, 0],
                              cv + sign * s * lines[a, 1])
                    if j >= 0 and level[j] and low[j] - rise * length * s > side:
                        side = low[j] - rise * length * s
                lower_side = min(lower_side, side)
                if not lower_side > low[own]:  # not higher on this side: not along this
                    break                      # line, whatever the other side holds
            if lower_side > low[own]:
                out[own] = True
                break


def lone_lows(low: np.ndarray, others: np.ndarray, cell: np.ndarray, h: np.ndarray,
              drop: float) -> np.ndarray:
    """Raise, in place, the lowest height ``low`` (C,) of every cell that lies more than
    ``drop`` metres below ``others`` (C,), the lowest of the other occupied cells within
    reach (inf where there is none): the cell's low becomes its lowest point (``cell`` (M,)
    its index, ``h`` (M,) its height) within ``drop`` of ``others``, or NO_GROUND if it has
    none. Its points below that stay below the ground (a negative step). Returns the lone
    cells, (C,) bool."""
    lone = np.isfinite(others) & (low < others - drop)
    if not lone.any():
        return lone
    keep = lone[cell] & (h >= others[cell] - drop)
    low[lone] = NO_GROUND
    np.minimum.at(low, cell[keep], h[keep])
    return lone


@njit(cache=True, nogil=True)
def _lowest_dense(iu, iv, h, nu, nv):
    """(nu, nv) the lowest height in each cell, inf where empty."""
    low = np.full((nu, nv), np.inf)
    for i in range(h.shape[0]):
        if h[i] < low[iu[i], iv[i]]:
            low[iu[i], iv[i]] = h[i]
    return low


def _envelope_dense(low: np.ndarray, du: np.ndarray, dv: np.ndarray,
                    raise_by: np.ndarray) -> np.ndarray:
    """(nu, nv) per occupied cell, ``_envelope`` on a dense grid (the same candidates, so
    the same minimum); empty cells stay inf."""
    out = np.full(low.shape, np.inf)
    threads.split(_envelope_dense_rows, low.shape[0], low, du, dv, raise_by, out)
    return out


@njit(cache=True, nogil=True)
def _envelope_dense_rows(lo, hi, low, du, dv, raise_by, out):
    nu, nv = low.shape
    for a in range(lo, hi):
        for b in range(nv):
            if low[a, b] == np.inf:
                continue
            best = np.inf
            for s in range(du.shape[0]):
                u = a + du[s]
                v = b + dv[s]
                if u < 0 or v < 0 or u >= nu or v >= nv:
                    continue
                cand = low[u, v] + raise_by[s]
                if cand < best:
                    best = cand
            out[a, b] = best


def along(points: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """(M,) coordinates of (M, 3) points along ``axis`` (3,), each from the same three
    products in the same order, (x a0 + y a1) + z a2 (a BLAS product may round a row
    differently by its place in memory: a tile and the whole cloud must agree bit for
    bit). One compiled pass: numpy's five strided column temporaries took 1.2 ms of a
    frame."""
    return _along(np.asarray(points, np.float64), np.asarray(axis, np.float64))


@njit(cache=True, nogil=True)
def _along(points, axis):
    out = np.empty(points.shape[0])
    a0, a1, a2 = axis[0], axis[1], axis[2]
    for i in range(points.shape[0]):
        out[i] = (points[i, 0] * a0 + points[i, 1] * a1) + points[i, 2] * a2
    return out


def ground_axes(up: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors (3,) spanning the plane normal to ``up``: e1 from the world axis
    least aligned with up, e2 = up x e1."""
    axes = np.eye(3)
    a = axes[int(np.argmin(np.abs(axes @ up)))]
    e1 = a - (a @ up) * up
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(up, e1)


def _envelope(cells: np.ndarray, low: np.ndarray, span: int, du: np.ndarray,
              dv: np.ndarray, raise_by: np.ndarray) -> np.ndarray:
    """(C,) per occupied cell (sorted keys ``cells``, lowest heights ``low``): the minimum
    of ``low`` + ``raise_by`` over the occupied cells at offsets (du, dv) (inf where none
    is). With the offset (0, 0) among them (raise 0) this is the envelope; without it, the
    lowest of the other cells."""
    out = np.empty(cells.shape[0])
    threads.split(_envelope_rows, cells.shape[0], cells, low, span, du, dv, raise_by, out)
    return out


@njit(cache=True, nogil=True)
def _envelope_rows(lo, hi, cells, low, span, du, dv, raise_by, out):
    for i in range(lo, hi):
        cu = cells[i] // span
        cv = cells[i] % span
        best = np.inf
        for s in range(du.shape[0]):
            j = _slot(cells, low, span, False, cu + du[s], cv + dv[s])
            if j >= 0:
                cand = low[j] + raise_by[s]
                if cand < best:
                    best = cand
        out[i] = best


#: metres: a steep surface counts where points whose step exceeds the step limit lie in
#: cells within this of its own (``near_tall``): it is part of something taller
TALL_REACH = 0.3
#: ... at least this many of them: a surface, not one noisy or flying return (a PCA normal's
#: fewest points)
TALL_POINTS = 3


def near_tall(env: Envelope, step: np.ndarray, step_limit: float, cell: float,
              reach: float = TALL_REACH, fewest: int = TALL_POINTS) -> np.ndarray:
    """(M,) bool: whether the cells whose centres lie within ``reach`` metres of the point's
    cell's hold at least ``fewest`` points (its own cell's included) whose ``step`` (M,)
    exceeds ``step_limit``. ``env``: the grid of ``ground_envelope``; ``cell``: its cells'
    side, metres."""
    size = env.low.shape[0]
    tall = np.bincount(env.cell_of[step > step_limit], minlength=size)  # NaN: not tall
    du, dv, _ = _offsets_within(reach, cell)
    out = np.zeros(size, np.bool_)
    threads.split(_near_tall_rows, env.cells.shape[0], env.cells, env.low, tall, env.span,
                  env.dense, du, dv, fewest, out)
    return out[env.cell_of]


@njit(cache=True, nogil=True)
def _near_tall_rows(lo, hi, cells, low, tall, span, dense, du, dv, fewest, out):
    """``near_tall`` for the occupied cells lo..hi (rows of ``cells``), at their index:
    ``tall`` holds each cell's count of points over the step limit."""
    for i in range(lo, hi):
        own = cells[i] if dense else np.int64(i)
        cu = cells[i] // span
        cv = cells[i] % span
        count = 0
        for s in range(du.shape[0]):
            j = _slot(cells, low, span, dense, cu + du[s], cv + dv[s])
            if j >= 0:
                count += tall[j]
                if count >= fewest:
                    out[own] = True
                    break


def on_ground(step: np.ndarray, cell: float, rise: float) -> np.ndarray:
    """(M,) bool: points no higher above the lower envelope (``step`` (M,), metres) than
    ground may rise within one cell (``cell`` x ``rise``, rise = tan of the ground slope):
    the ground itself, whose slope is not counted.

    >>> on_ground(np.array([0.0, 0.03, 0.04]), 0.2, math.tan(math.radians(10)))
    array([ True,  True, False])
    """
    return step <= cell * rise


class TerrainParts(NamedTuple):
    """Per point: score (M,) (max of the two ratios below; NaN where no support
    qualified), slope (M,) degrees (NaN there too), step (M,) metres, normals (M, 3),
    support radius (M,), overhead (M,) 1.0 where the point stands more than the clearance
    above the ground under it (its own step cell's lowest return: a canopy over the ground
    the sensor saw under it), else 0.0; never without a sensor (a survey seen from above);
    NaN where no support qualified."""

    score: np.ndarray
    slope: np.ndarray
    step: np.ndarray
    normals: np.ndarray
    radius: np.ndarray
    overhead: np.ndarray


def terrain_parts(points: np.ndarray, up: np.ndarray, *, r0: float, r_max: float,
                  min_count: int, slope_limit: float, step_limit: float,
                  spread: float = SPREAD, cell: float = CELL, reach: float = REACH,
                  ground_slope: float = GROUND_SLOPE,
                  anchor: np.ndarray | None = None,
                  corner: np.ndarray | None = None, bare=None,
                  sensor: np.ndarray | None = None,
                  clearance: float = math.inf) -> TerrainParts:
    """The terrain score's parts for every point of (M, 3) ``points`` (metres, centred; see
    the module doc); ``up`` (3,) is a unit vector, ``anchor`` the step cells' corner
    (``step_height``), ``corner`` (3,) the support cubes' (``support.grown_support``);
    ``bare`` the whole cloud's bare earth
    (``tt3d.engine.bare.BareEarth``, or None): a point's step is the larger of its height
    above the local envelope and above the bare earth; ``sensor`` (3,) the centred sensor
    position the points were seen from, or None (``ground_envelope``)."""
    parts, order = terrain_parts_in_cube_order(
        points, up, r0=r0, r_max=r_max, min_count=min_count, slope_limit=slope_limit,
        step_limit=step_limit, spread=spread, cell=cell, reach=reach,
        ground_slope=ground_slope, anchor=anchor, corner=corner, bare=bare, sensor=sensor,
        clearance=clearance)
    return TerrainParts(*(_unordered(a, order) for a in parts))


def terrain_parts_in_cube_order(points: np.ndarray, up: np.ndarray, *, r0: float,
                                r_max: float, min_count: int, slope_limit: float,
                                step_limit: float, spread: float = SPREAD,
                                cell: float = CELL, reach: float = REACH,
                                ground_slope: float = GROUND_SLOPE,
                                anchor: np.ndarray | None = None,
                                corner: np.ndarray | None = None, bare=None,
                                sensor: np.ndarray | None = None,
                                clearance: float = math.inf
                                ) -> tuple[TerrainParts, np.ndarray]:
    """``terrain_parts`` as computed: the parts of ``points[order]``, and ``order`` (M,),
    the points sorted by their finest support cube. A caller that places the parts
    somewhere else anyway (``score_cloud``) scatters them once instead of twice."""
    first = support_in_cube_order(points, r0=r0, r_max=r_max, min_count=min_count,
                                  spread=spread, corner=corner)
    parts = parts_of_support(first, up, slope_limit=slope_limit, step_limit=step_limit,
                             cell=cell, reach=reach, ground_slope=ground_slope,
                             anchor=anchor, bare=bare, sensor=sensor, clearance=clearance)
    return parts, first.order


class CubeOrderSupport(NamedTuple):
    """The part of the terrain score that needs no up direction: ``order`` (M,) the points
    sorted by their finest support cube, ``points`` (M, 3) float64 in that order, and the
    ``support`` and ``wider`` rung of each (``support.grown_support``), in that order."""

    order: np.ndarray
    points: np.ndarray
    support: Support
    wider: Support


def support_in_cube_order(points: np.ndarray, *, r0: float, r_max: float, min_count: int,
                          spread: float = SPREAD, corner: np.ndarray | None = None
                          ) -> CubeOrderSupport:
    """The supports of (M, 3) centred ``points`` (``terrain_parts``'s arguments), computed
    in the order of their finest support cubes (``CubeOrderSupport``). Nothing here depends
    on the ground's up, so a caller may fit the ground meanwhile (``score_cloud``)."""
    points = np.ascontiguousarray(points, np.float64)
    if corner is None:  # the cubes at the points' own corner: they move with a translation
        corner = np.array([points[:, k].min() for k in range(3)]) if len(points) else None
    # computed in the order of the finest support cubes, so that neighbours in space are
    # near in memory (10^6 shuffled points 1.4x as fast). The support builds those cubes
    # again from the sorted points: building them once from the unsorted ones and
    # reordering was measured slower (10^6 shuffled: 313 against 260 ms; the moments then
    # gather the points out of order)
    order = cells.cube_order(points, EDGE * r0, corner) if len(points) else np.arange(0)
    ordered = points[order]
    support, wider = grown_support(ordered, r0, r_max, min_count, spread, corner)
    return CubeOrderSupport(order, ordered, support, wider)


def parts_of_support(first: CubeOrderSupport, up: np.ndarray, *, slope_limit: float,
                     step_limit: float, cell: float = CELL, reach: float = REACH,
                     ground_slope: float = GROUND_SLOPE, anchor: np.ndarray | None = None,
                     bare=None, sensor: np.ndarray | None = None,
                     clearance: float = math.inf) -> TerrainParts:
    """The terrain parts of ``first.points`` (in that order) from their supports, against
    ``up`` (3,): ``terrain_parts``'s other arguments; ``sensor`` (3,) the centred sensor
    position the points were seen from, or None (``ground_envelope``); ``clearance``
    metres, the robot's height (``TerrainParts.overhead``)."""
    points, support, wider = first.points, first.support, first.wider
    normals, slope = normals_and_slope(points, support, wider, up)
    rise = math.tan(math.radians(ground_slope))
    env = ground_envelope(points, up, cell, reach, rise, anchor, sensor)
    step, hollow = env.step, env.hollow
    if bare is not None:
        step = np.fmax(step, bare.height_above(points))  # NaN: not raised
    # a steep surface counts off the ground, as part of something taller than the step
    # limit (a rock or curb lower than it is rough ground the robot drives over), or in a
    # hollow (a ditch's depth is its obstacle)
    steep = ~on_ground(step, cell, rise) & near_tall(env, step, step_limit, cell) | hollow
    score = np.fmax(np.where(steep, slope / slope_limit, 0.0), step / step_limit)
    score[~np.isfinite(slope)] = np.nan  # no surface: unknown, never an obstacle
    # only what a sensor saw from below: from above (a survey), a roof's edge and an
    # overhang look alike, and a cell at a wall's foot may hold ground beside it
    high = env.over_cell > clearance if sensor is not None else np.zeros(len(score), bool)
    overhead = np.where(np.isfinite(score), high.astype(np.float64), np.nan)
    return TerrainParts(score, slope, step, normals, support.radius, overhead)


def _unordered(a: np.ndarray, order: np.ndarray) -> np.ndarray:
    out = np.empty_like(a)
    out[order] = a
    return out
