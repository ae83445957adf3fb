"""Points binned on a cubic grid fixed to the cloud's frame, with each cell's moments.

A cell of edge ``size`` metres holds the points ``p`` with ``floor((p - corner) / size)``
equal per axis; ``corner`` is the whole cloud's smallest (centred) coordinates
(``WholeCloud.corner``), so the cells move with the cloud and every tile of one cloud sees
the same cells. Its moments are the count, the mean and the co-moment about the mean
(``sum (p - mean)(p - mean)^T``, entries xx xy xz yy yz zz) of its points: the packed
layout of ``kdtree`` (count, mean (3), co-moment (6)).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from tt3d.engine import kdtree

ONE_KEY = 2.0 ** 62  # cells x points below this: one int64 sort key


class Cells(NamedTuple):
    """C occupied cells. packed : (C, 10) count, mean, co-moment of each cell's points.
    cell_of : (M,) int64, each input point's cell (a row of ``packed``)."""

    packed: np.ndarray
    cell_of: np.ndarray

    @property
    def centroid(self) -> np.ndarray:
        """(C, 3) metres, the mean of each cell's points (a view of ``packed``)."""
        return self.packed[:, kdtree.MEAN]


def bin_points(points: np.ndarray, size: float, corner: np.ndarray) -> Cells:
    """The occupied cells of edge ``size`` (> 0) metres of finite (M >= 1, 3) ``points``,
    the grid's first corner at ``corner`` (3,); cells in the order of their keys."""
    pts = np.ascontiguousarray(points, np.float64)
    keys, span = _grid_keys(pts, np.asarray(corner, np.float64), float(size))
    m = len(pts)
    if float(span[0]) * float(span[1]) * float(span[2]) * m < ONE_KEY:
        # the point's index in the key makes every key distinct: any sort, one order
        order = np.argsort(_flat_keys(keys, span))
    else:  # too many cells for one 64-bit key: the same order, sorted by columns
        order = np.lexsort((np.arange(m), keys[:, 2], keys[:, 1], keys[:, 0]))
    packed, cell_of = _cell_moments(pts, order, keys)
    return Cells(packed, cell_of)


def cell_balls(tree: kdtree.KDTree, radius: float, edge: float, groups: np.ndarray,
               corner: np.ndarray) -> np.ndarray:
    """Packed moments (M, 10: count, mean, population covariance) of the points of
    ``tree`` that lie in the cells of ``edge`` metres whose centroid is within ``radius``
    metres of each point, for the points of ``groups`` (rows of ``kdtree.query_groups``;
    other rows undefined); the grid starts at ``corner`` (3,). Rows are in tree order,
    like ``kdtree.ball_moments_groups``."""
    cells = bin_points(tree.points, edge, corner)
    cell_tree = kdtree.build_tree(cells.centroid)
    items = cells.packed[cell_tree.perm]
    nodes = kdtree.item_node_moments(cell_tree, items)
    return kdtree.item_balls(cell_tree, nodes, items, tree.xyz, groups, radius)


@njit(cache=True, nogil=True)
def _grid_keys(pts, corner, size):
    """Each point's cell indices (M, 3) int64, ``floor((p - corner) / size)`` less their
    minimum per axis, and the span (3,) of each axis."""
    m = pts.shape[0]
    keys = np.empty((m, 3), np.int64)
    lo = np.full(3, np.iinfo(np.int64).max)
    hi = np.full(3, np.iinfo(np.int64).min)
    for i in range(m):
        for d in range(3):
            k = np.int64(np.floor((pts[i, d] - corner[d]) / size))
            keys[i, d] = k
            lo[d] = min(lo[d], k)
            hi[d] = max(hi[d], k)
    for i in range(m):
        for d in range(3):
            keys[i, d] -= lo[d]
    return keys, hi - lo + 1


@njit(cache=True, nogil=True)
def _flat_keys(keys, span):
    """One int64 key a point, distinct and in the order of (cell key, point index)."""
    m = keys.shape[0]
    out = np.empty(m, np.int64)
    for i in range(m):
        out[i] = ((keys[i, 0] * span[1] + keys[i, 1]) * span[2] + keys[i, 2]) * m + i
    return out


@njit(cache=True, nogil=True)
def _cell_moments(pts, order, keys):
    """Packed moments (C, 10) of the cells of points ``pts[order]``, whose cell keys
    ``keys[order]`` ((M, 3) rows) are sorted, and each input point's cell (M,)."""
    m = pts.shape[0]
    n_cells = 0
    for t in range(m):
        if t == 0 or _differ(keys, order[t], order[t - 1]):
            n_cells += 1
    out = np.zeros((n_cells, 10))
    cell_of = np.empty(m, np.int64)
    c = -1
    a = 0
    while a < m:
        c += 1
        b = a
        s0 = s1 = s2 = 0.0
        while b < m and (b == a or not _differ(keys, order[b], order[a])):
            i = order[b]
            cell_of[i] = c
            s0 += pts[i, 0]
            s1 += pts[i, 1]
            s2 += pts[i, 2]
            b += 1
        n = float(b - a)
        m0 = s0 / n
        m1 = s1 / n
        m2 = s2 / n
        c00 = c01 = c02 = c11 = c12 = c22 = 0.0
        for t in range(a, b):
            i = order[t]
            d0 = pts[i, 0] - m0
            d1 = pts[i, 1] - m1
            d2 = pts[i, 2] - m2
            c00 += d0 * d0
            c01 += d0 * d1
            c02 += d0 * d2
            c11 += d1 * d1
            c12 += d1 * d2
            c22 += d2 * d2
        out[c, 0] = n
        out[c, 1] = m0
        out[c, 2] = m1
        out[c, 3] = m2
        out[c, 4] = c00
        out[c, 5] = c01
        out[c, 6] = c02
        out[c, 7] = c11
        out[c, 8] = c12
        out[c, 9] = c22
        a = b
    return out, cell_of


@njit(cache=True, nogil=True, inline="always")
def _differ(keys, i, j):
    return keys[i, 0] != keys[j, 0] or keys[i, 1] != keys[j, 1] or keys[i, 2] != keys[j, 2]
