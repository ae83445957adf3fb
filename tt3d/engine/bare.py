"""The bare earth at survey scale: which cells of the ground plane stand off the ground
around them, and how high (method terrain's step; issue 22).

The step envelope (``terrain.ground_envelope``) looks ``REACH`` (1 m) around a point, the
length of a robot's footprint: the inside of a roof wider than 2 m has no lower ground
within reach and reads as flat drivable terrain. This module finds the ground at the scale
of buildings, by progressive morphological filtering (Zhang et al. 2003; Pingel et al.
2013, SMRF) of the cloud's lowest returns, with square windows and no interpolation:

1. The plane normal to ``up`` is cut into cells of ``CELL`` metres (axes
   ``terrain.ground_axes(up)``; the grid covers the whole cloud's box, ``BareGrid.of``).
   Each occupied cell holds its lowest height; empty cells hold nothing and take no part.
2. For each half-width w of ``HALF_WIDTHS`` (cells), the grey opening of those heights by
   a square of 2w + 1 cells over the occupied cells: the erosion is the lowest occupied
   height within w cells, the opening the highest erosion of an occupied cell within w.
   An opening never exceeds the cell's own height; it removes whatever is narrower than
   the window (a roof, a crown, a car) and keeps ground, whose slopes it restores.
3. A cell is **raised** at the first w where its height exceeds the opening by more than
   ``TOLERANCE`` plus ``rise`` x w x cell (what ground no steeper than ``rise``, tan of
   the ground slope, may climb across the window's half-width), and ground that much
   lower lies on two opposite sides of it within w cells (both halves of its square
   along u, or both along v). Ground seen on one side only is the edge of the cloud on a
   slope, or of a lone return far below the rest (a lidar's multipath), not a structure
   narrower than the window. Its bare earth is that opening. A raised cell's points stand
   ``height - bare earth`` above the ground (``BareEarth.height_above``; NaN in every
   other cell).

Everything is a function of the whole cloud's lowest heights on a grid fixed by its box:
a tile that looks its points up in the whole cloud's ``BareEarth`` (``crop``) gets the
whole cloud's values, with no halo. A ToF frame or a robot's lidar scan is filtered the
same way; a cell's lowest return there is almost always the ground beside or under what
stands on it, so few cells are raised (bench/accuracy.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from tt3d.cloud import where_valid

CELL = 1.0  # metres: the cells' side (larger where the box would need too many: max_cells)
HALF_WIDTHS = (1, 2, 4, 8, 16)  # cells: windows doubling up to 33 m (buildings to 32 m)
TOLERANCE = 0.5  # metres: a cell this much above the opening (plus the slope's rise) is off
MAX_CELLS = 2**24  # a 4 x 4 km box at 1 m; wider boxes get coarser cells
CELLS_PER_POINT = 16  # and no more cells than this a point (+ 2^16): a scan with a return
#                       kilometres away gets coarser cells, not a grid of empty ones


def box_corners(lo, hi) -> np.ndarray:
    """(8, 3) float64 the corners of the box ``lo``..``hi`` (3,)."""
    return np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                     for z in (lo[2], hi[2])], np.float64)


def max_cells(points: int) -> int:
    """The most cells a grid for ``points`` points may have."""
    return min(MAX_CELLS, CELLS_PER_POINT * int(points) + 2**16)


@dataclass(frozen=True)
class BareGrid:
    """Cells of ``cell`` metres on the ground axes (e1, e2 of ``terrain.ground_axes(up)``):
    cell (i, j) spans ``origin + (i, j) * cell`` to the next; ``shape`` (nu, nv) cells.
    ``first`` (2,) int: the whole grid's index of this grid's cell (0, 0) (a crop's)."""

    up: np.ndarray
    origin: np.ndarray
    cell: float
    shape: tuple
    first: tuple = (0, 0)

    @classmethod
    def of(cls, lo: np.ndarray, hi: np.ndarray, up: np.ndarray, points: int) -> BareGrid:
        """The grid over the box ``lo``..``hi`` (3,) of ``points`` centred points (its 8
        corners projected on the ground axes), cells of ``CELL`` metres, or coarser where
        that would take more than ``max_cells(points)``."""
        from tt3d.engine.terrain import ground_axes

        up = np.asarray(up, np.float64)
        axes = ground_axes(up)
        a = np.array([box_corners(lo, hi) @ e for e in axes])  # (2, 8)
        start, span = a.min(axis=1), np.ptp(a, axis=1)
        cell = max(CELL, math.sqrt(float(span[0] + CELL) * float(span[1] + CELL)
                                   / max_cells(points)))
        shape = tuple(int(s // cell) + 1 for s in span)
        return cls(up, start, cell, shape)

    def cells(self, points: np.ndarray, ground=None) -> tuple[np.ndarray, np.ndarray]:
        """Cell indices (iu, iv) (M,) int64 of (M, 3) centred points in this grid (those
        outside it clipped to its edge: only rounding can put a point there). ``ground``:
        the points' coordinates (a, b) along the ground axes, where already computed
        (``terrain.along`` of each axis: a tiled run's tile keys)."""
        from tt3d.engine.terrain import along, ground_axes

        if ground is None:
            ground = [along(points, e) for e in ground_axes(self.up)]
        out = []
        for k, g in enumerate(ground):
            i = np.floor((g - self.origin[k]) / self.cell).astype(np.int64)
            out.append(np.clip(i - self.first[k], 0, self.shape[k] - 1))
        return out[0], out[1]

    def heights(self, points: np.ndarray) -> np.ndarray:
        """(M,) heights of (M, 3) centred points along ``up``."""
        from tt3d.engine.terrain import along

        return along(points, self.up)


def lowest(grid: BareGrid, points: np.ndarray, low: np.ndarray | None = None,
           ground=None) -> np.ndarray:
    """(nu, nv) the lowest height of ``points`` (M, 3, centred) in each cell (inf where
    none), lowered into ``low`` if given (chunk by chunk: any chunking, the same);
    ``ground`` as in ``BareGrid.cells``."""
    low = np.full(grid.shape, np.inf) if low is None else low
    iu, iv = grid.cells(points, ground)
    _lower_into(low, iu, iv, grid.heights(points))
    return low


def lower_cells(low: np.ndarray, iu: np.ndarray, iv: np.ndarray, h: np.ndarray) -> None:
    """low[iu[k], iv[k]] = min(itself, h[k]) for every k of the (K,) int64 cells and
    heights, in place (``lowest``'s step, for cells already found)."""
    _lower_into(low, iu, iv, h)


@njit(cache=True, nogil=True)
def _lower_into(low, iu, iv, h):
    """low[iu[k], iv[k]] = min(itself, h[k]) for every k, in place (a chunk's points into
    the whole grid: no grid-sized temporary per chunk)."""
    for k in range(h.shape[0]):
        if h[k] < low[iu[k], iv[k]]:
            low[iu[k], iv[k]] = h[k]


def window_min(a: np.ndarray, lo: int, hi: int, axis: int) -> np.ndarray:
    """The minimum of ``a`` (2D) over [i + lo, i + hi] along ``axis`` (lo <= hi; beyond
    the edges, inf): van Herk's and Gil and Werman's block prefix and suffix minima, O(n)
    per row whatever the window."""
    rows = np.ascontiguousarray(a if axis == 1 else a.T, np.float64)
    out = np.empty_like(rows)
    _window_min_rows(rows, int(lo), int(hi), out)
    return out if axis == 1 else out.T


@njit(cache=True, nogil=True)
def _window_min_rows(a, lo, hi, out):
    """``window_min`` along the rows of (R, n) ``a``, into ``out``: blocks of s = hi - lo
    + 1 padded positions, each position's minimum from its block's start (prefix) and to
    its block's end (suffix); a window of s positions spans at most two blocks."""
    r, n = a.shape
    s = hi - lo + 1
    before = max(0, -lo)
    length = ((n + before + max(0, hi) + s - 1) // s) * s
    padded = np.empty(length)
    prefix = np.empty(length)
    suffix = np.empty(length)
    for k in range(length):
        padded[k] = np.inf
    for row in range(r):
        for k in range(n):  # element by element: a slice assignment took seconds to compile
            padded[before + k] = a[row, k]
        for b0 in range(0, length, s):
            run = np.inf
            for k in range(b0, b0 + s):
                run = min(run, padded[k])
                prefix[k] = run
            run = np.inf
            for k in range(b0 + s - 1, b0 - 1, -1):
                run = min(run, padded[k])
                suffix[k] = run
        for i in range(n):
            start = i + lo + before
            out[row, i] = min(suffix[start], prefix[start + s - 1])


def square_min(a: np.ndarray, w: int) -> np.ndarray:
    """The minimum of (nu, nv) ``a`` over the square of cells within ``w`` of each."""
    return window_min(window_min(a, -w, w, 0), -w, w, 1)


def opening(low: np.ndarray, w: int, eroded: np.ndarray | None = None) -> np.ndarray:
    """(nu, nv) the grey opening of the occupied cells' lowest heights ``low`` (inf where
    empty) by a square of 2w + 1 cells, over occupied cells only (module doc); inf where
    empty. ``eroded``: ``square_min(low, w)`` if already computed."""
    occupied = np.isfinite(low)
    eroded = square_min(low, w) if eroded is None else eroded
    # the maximum as minus the minimum of the negated erosions, +inf at empty cells: an
    # empty cell never wins
    out = -square_min(np.where(occupied, -eroded, np.inf), w)
    out[~occupied] = np.inf
    return out


def raised_cells(low: np.ndarray, cell: float, rise: float
                 ) -> tuple[np.ndarray, np.ndarray]:
    """(nu, nv) bool raised cells of the lowest heights ``low`` (inf where empty) and
    (nu, nv) their bare earth (the opening at which each was raised; NaN elsewhere)."""
    raised = np.zeros(low.shape, bool)
    earth = np.full(low.shape, np.nan)
    occupied = np.isfinite(low)
    for w in HALF_WIDTHS:
        limit = low - (TOLERANCE + rise * w * cell)
        rows = window_min(low, -w, w, 0)  # along u, then v: the square's minimum
        eroded = window_min(rows, -w, w, 1)
        with np.errstate(invalid="ignore"):
            maybe = occupied & ~raised & (eroded < limit)  # no lower ground, no candidate
        if not maybe.any():
            continue
        opened = opening(low, w, eroded)
        # lower ground on both sides along u (the two halves of the square beside the
        # cell's row), or along v
        sides_u = ((window_min(window_min(low, -w, -1, 0), -w, w, 1) < limit)
                   & (window_min(window_min(low, 1, w, 0), -w, w, 1) < limit))
        sides_v = ((window_min(rows, -w, -1, 1) < limit) & (window_min(rows, 1, w, 1) < limit))
        new = maybe & (opened < limit) & (sides_u | sides_v)
        earth[new] = opened[new]
        raised |= new
    return raised, earth


@dataclass(frozen=True)
class BareEarth:
    """The raised cells (nu, nv) bool of ``grid`` and their bare earth (nu, nv) metres."""

    grid: BareGrid
    raised: np.ndarray
    earth: np.ndarray

    @classmethod
    def of(cls, grid: BareGrid, low: np.ndarray, rise: float) -> BareEarth:
        raised, earth = raised_cells(low, grid.cell, rise)
        return cls(grid, raised, earth)

    def height_above(self, points: np.ndarray) -> np.ndarray:
        """(M,) metres each (M, 3) centred point stands above the bare earth of its cell
        where that cell is raised; NaN elsewhere."""
        if not self.raised.any():
            return np.full(len(points), np.nan)
        iu, iv = self.grid.cells(points)
        up = self.raised[iu, iv]
        out = np.full(len(points), np.nan)
        out[up] = self.grid.heights(where_valid(points, up)) - self.earth[iu[up], iv[up]]
        return out

    def crop(self, points: np.ndarray) -> BareEarth:
        """The part of this grid that holds (M, 3) centred ``points`` (a tile's): the same
        values for them, fewer cells to send to a worker."""
        if not len(points):
            return self
        iu, iv = self.grid.cells(points)
        i0, i1, j0, j1 = int(iu.min()), int(iu.max()) + 1, int(iv.min()), int(iv.max()) + 1
        g = self.grid
        sub = BareGrid(g.up, g.origin, g.cell, (i1 - i0, j1 - j0),
                       (g.first[0] + i0, g.first[1] + j0))
        return BareEarth(sub, self.raised[i0:i1, j0:j1].copy(), self.earth[i0:i1, j0:j1].copy())

    def arrays(self) -> dict:
        """Everything as arrays by name (``np.savez``; ``from_arrays`` reads them back)."""
        g = self.grid
        return {"up": g.up, "origin": g.origin, "cell": np.float64(g.cell),
                "shape": np.array(g.shape, np.int64), "first": np.array(g.first, np.int64),
                "raised": self.raised, "earth": self.earth}

    @classmethod
    def from_arrays(cls, a) -> BareEarth:
        grid = BareGrid(np.asarray(a["up"]), np.asarray(a["origin"]), float(a["cell"]),
                        tuple(int(v) for v in a["shape"]), tuple(int(v) for v in a["first"]))
        return cls(grid, np.asarray(a["raised"]), np.asarray(a["earth"]))
