"""Points binned on cubic grids fixed to the cloud's frame, with each cube's moments: the
cubes of the terrain score's support (tt3d.engine.support).

A cube of edge ``e`` metres holds the points ``p`` with ``floor((p - corner) / e)`` equal
per axis (its key); ``corner`` is the whole cloud's smallest (centred) coordinates
(``WholeCloud.corner``), so the cubes move with the cloud and every tile of one cloud sees
the same cubes. A coarser grid of edge 2e takes each key halved (floor): its cube is the
union of 8 finer ones, its moments merged from theirs. A cube's moments are the count, the
mean and the co-moment about the mean (``sum (p - mean)(p - mean)^T``, entries xx xy xz yy
yz zz) of its points, in the packed layout of ``kdtree`` (count, mean (3), co-moment (6)),
summed in the order of the points' indices.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from tt3d.engine import threads
from tt3d.errors import GeometryError

_KEY_LIMIT = 2.0 ** 62  # cube keys (and keys x counts) must fit one int64


class Cubes(NamedTuple):
    """The occupied cubes of one rung, C of them in the order of their keys.

    edge : metres. key : (C, 3) int64 cube indices, floor((p - corner) / edge) for the
    finest cubes of a chain, halved (floor) per level above. flat : (C,) int64 sorted, one
    key a cube (``_flatten``), for lookups. span : (3,) int64 of that key. packed :
    (C, 10) count, mean, co-moment of each cube's points. cube_of : (M,) each point's
    cube (a row)."""

    edge: float
    key: np.ndarray
    flat: np.ndarray
    span: np.ndarray
    packed: np.ndarray
    cube_of: np.ndarray


def _flatten(key: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One int64 a cube key (K, 3), in the keys' lexicographic order, with room for the
    neighbours of every cube (key +- 1 per axis): returns (flat (K,), span (3,)), flat =
    (x span_y + y) span_z + z of coordinates >= 1 and < span - 1.

    The coordinates are the keys less their smallest, plus one; for a cloud too wide for
    that in one int64 (a far outlier in all three axes), each axis's keys are packed
    instead: consecutive values stay consecutive and a wider gap becomes 2, which keeps
    every pair of neighbours (and every non-neighbour) as it was."""
    lo, hi = _key_range(key)
    span = hi - lo + 3
    if float(span[0]) * float(span[1]) * float(span[2]) < _KEY_LIMIT:
        return _flat_keys(key, lo - 1, span), span
    packed = np.empty_like(key)
    for d in range(3):
        values, inverse = np.unique(key[:, d], return_inverse=True)
        place = np.concatenate([[1], 1 + np.cumsum(np.minimum(np.diff(values), 2))])
        packed[:, d] = place[inverse.ravel()]
    span = packed.max(axis=0) + 2
    if float(span[0]) * float(span[1]) * float(span[2]) >= _KEY_LIMIT:
        raise GeometryError(f"the points lie too far apart for the support's grid "
                            f"({int(span[0])} x {int(span[1])} x {int(span[2])} cubes of "
                            f"distinct places): remove the returns far from the rest")
    return _flat_keys(packed, np.zeros(3, np.int64), span), span


@njit(cache=True, nogil=True)
def _key_range(key):
    lo = key[0].copy()
    hi = key[0].copy()
    for i in range(key.shape[0]):
        for d in range(3):
            lo[d] = min(lo[d], key[i, d])
            hi[d] = max(hi[d], key[i, d])
    return lo, hi


@njit(cache=True, nogil=True)
def _flat_keys(key, low, span):
    out = np.empty(key.shape[0], np.int64)
    for i in range(key.shape[0]):
        out[i] = ((key[i, 0] - low[0]) * span[1] + key[i, 1] - low[1]) * span[2] + (
            key[i, 2] - low[2])
    return out


def _sorted_by(flat: np.ndarray) -> np.ndarray:
    """An order of ``flat`` (K,) keys, ties in index order. Keys already in order need no
    sort; keys in long sorted runs (fewer than a quarter of the steps descend: the second
    chain's cubes of points in the first's order, the cubes a level up, a camera frame in
    its row order) a stable sort, which merges the runs (timsort: 1.6-2.5x as fast there);
    others one quicksort of key x K + index while that fits an int64 (2.3x as fast as the
    stable sort on a shuffled cloud), else the stable sort. The same order every way."""
    n = len(flat)
    descents = int(np.count_nonzero(flat[1:] < flat[:-1])) if n > 1 else 0
    if descents == 0:
        return np.arange(n)
    if 4 * descents < n or (float(flat.max()) + 1.0) * n >= _KEY_LIMIT:
        return np.argsort(flat, kind="stable")
    return np.argsort(flat * n + np.arange(n))


def finest_cubes(points: np.ndarray, edge: float, corner: np.ndarray) -> Cubes:
    """The occupied cubes of ``edge`` metres of finite (M >= 1, 3) ``points``, the grid's
    first corner at ``corner`` (3,)."""
    key = _cube_keys(points, corner, float(edge))
    flat, span = _flatten(key)
    order = _sorted_by(flat)
    packed, cube_of = _cell_moments(points, order, key)
    cube_flat, cube_key = _keys_of_cubes(cube_of, flat, key, len(packed))
    return Cubes(float(edge), cube_key, cube_flat, span, packed, cube_of)


@njit(cache=True, nogil=True)
def _keys_of_cubes(cube_of, flat, key, c):
    """Each of the ``c`` cubes' flat key (C,) and key (C, 3), from its members': row i
    (of ``flat`` (K,), ``key`` (K, 3)) belongs to cube ``cube_of[i]`` (numpy's scatter
    ``out[cube_of] = key`` took a millisecond a frame)."""
    cube_flat = np.empty(c, np.int64)
    cube_key = np.empty((c, 3), np.int64)
    for i in range(cube_of.shape[0]):
        j = cube_of[i]
        cube_flat[j] = flat[i]
        cube_key[j, 0] = key[i, 0]
        cube_key[j, 1] = key[i, 1]
        cube_key[j, 2] = key[i, 2]
    return cube_flat, cube_key


@njit(cache=True, nogil=True)
def _cube_keys(points, corner, edge):
    """(M, 3) int64 floor((p - corner) / edge)."""
    m = points.shape[0]
    key = np.empty((m, 3), np.int64)
    for i in range(m):
        for d in range(3):
            key[i, d] = np.int64(np.floor((points[i, d] - corner[d]) / edge))
    return key


def cube_order(points: np.ndarray, edge: float, corner: np.ndarray) -> np.ndarray:
    """(M,) an order of (M >= 1, 3) ``points`` by their cube of ``edge`` metres (keys x,
    then y, then z; ties in index order): neighbours in space come near in memory."""
    flat, _ = _flatten(_cube_keys(points, np.asarray(corner, np.float64), float(edge)))
    return _sorted_by(flat)


def coarser_cubes(fine: Cubes) -> Cubes:
    """The cubes of twice ``fine``'s edge: each the union of the (up to 8) fine cubes whose
    keys halve (floor) to its key, with their moments merged."""
    key = fine.key // 2
    flat, span = _flatten(key)
    order = _sorted_by(flat)
    packed, parent = _merge_cubes(fine.packed, order, flat)
    cube_flat, cube_key = _keys_of_cubes(parent, flat, key, len(packed))
    return Cubes(2.0 * fine.edge, cube_key, cube_flat, span, packed,
                 parent[fine.cube_of])


@njit(cache=True, nogil=True)
def _merge_cubes(packed, order, flat):
    """Packed moments (P, 10) of the runs of equal ``flat[order]`` (sorted) among the cubes
    ``packed`` (C, 10), merged in that order (Chan et al.), and each cube's run (C,)."""
    c = packed.shape[0]
    runs = 0
    for t in range(c):
        if t == 0 or flat[order[t]] != flat[order[t - 1]]:
            runs += 1
    out = np.zeros((runs, 10))
    parent = np.empty(c, np.int64)
    p = -1
    for t in range(c):
        i = order[t]
        if t == 0 or flat[i] != flat[order[t - 1]]:
            p += 1
            for k in range(10):
                out[p, k] = packed[i, k]
        else:
            na = out[p, 0]
            nb = packed[i, 0]
            n = na + nb
            d0 = packed[i, 1] - out[p, 1]
            d1 = packed[i, 2] - out[p, 2]
            d2 = packed[i, 3] - out[p, 3]
            f = nb / n
            g = na * nb / n
            out[p, 0] = n
            out[p, 1] += d0 * f
            out[p, 2] += d1 * f
            out[p, 3] += d2 * f
            out[p, 4] += packed[i, 4] + d0 * d0 * g
            out[p, 5] += packed[i, 5] + d0 * d1 * g
            out[p, 6] += packed[i, 6] + d0 * d2 * g
            out[p, 7] += packed[i, 7] + d1 * d1 * g
            out[p, 8] += packed[i, 8] + d1 * d2 * g
            out[p, 9] += packed[i, 9] + d2 * d2 * g
        parent[i] = p
    return out, parent


def neighbour_cubes(cubes: Cubes, which: np.ndarray) -> np.ndarray:
    """(len(which), 27) int64: for the cubes ``which`` (increasing), the rows of the 27
    cubes around each (offsets -1, 0, 1 per axis, x slowest, z fastest; itself in the
    middle), -1 where a cube holds no point."""
    out = np.empty((len(which), 27), np.int64)
    threads.split(_neighbours, len(which), cubes.flat, np.ascontiguousarray(which, np.int64),
                  cubes.span, out)
    return out


@njit(cache=True, nogil=True)
def _neighbours(lo, hi, flat, which, span, out):
    """``neighbour_cubes`` for the rows lo..hi of ``which``: per (x, y) offset, one forward
    sweep of the sorted keys from a binary search for the first row's column (``which``
    is increasing, so are its cubes' keys and every offset of them). A thread fills its
    own rows whole (sweeps split by offset wrote 3 of every row's 27 entries: the whole
    table through the cache 9 times)."""
    c = flat.shape[0]
    if hi <= lo:
        return
    for ab in range(9):
        a = ab // 3 - 1
        b = ab % 3 - 1
        o = 3 * ab
        shift = (a * span[1] + b) * span[2]
        start = first_at_least(flat, flat[which[lo]] + shift - 1)
        for t in range(lo, hi):
            first = flat[which[t]] + shift - 1  # the column's lowest cube
            while start < c and flat[start] < first:
                start += 1
            j = start
            for dz in range(3):  # the column's three cubes are consecutive keys
                while j < c and flat[j] < first + dz:
                    j += 1
                out[t, o + dz] = j if j < c and flat[j] == first + dz else -1


@njit(cache=True, nogil=True, inline="always")
def first_at_least(flat, key):
    """The first index of the sorted ``flat`` whose key is >= ``key`` (np.searchsorted's
    left side, by hand, for compiled callers: numba's searchsorted took 0.3 s more to
    compile)."""
    lo = 0
    hi = flat.shape[0]
    while lo < hi:
        mid = (lo + hi) // 2
        if flat[mid] < key:
            lo = mid + 1
        else:
            hi = mid
    return lo


@njit(cache=True, nogil=True)
def _cell_moments(pts, order, keys):
    """Packed moments (C, 10) of the cubes of points ``pts[order]``, whose keys
    ``keys[order]`` ((M, 3) rows) are sorted, and each input point's cube (M,)."""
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
