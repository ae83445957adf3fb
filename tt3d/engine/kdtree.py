"""A k-d tree whose nodes carry moment sums, and exact ball queries over it.

The score needs, for every point and radius r, only the count, mean and (co)variance of some
per-point 3-vector (a normal, or the position itself) over the ball ``||x_j - x_i|| <= r``.
Each tree node stores those moments of its points (count, mean, co-moment about the mean);
a query adds whole nodes that lie inside the ball, skips nodes outside it and tests single
points only in leaves that the ball's surface cuts. A ball holding the whole cloud is one
addition at the root.

Exactness: a point is in the ball iff ``(dx*dx + dy*dy) + dz*dz <= r*r`` with
``d = x_j - x_i`` in float64, the same test as the brute-force definition. A node is taken
whole only if its farthest corner passes that test and skipped only if its nearest point
fails it; floating-point subtraction is monotone, so both decisions agree with the per-point
test for every point inside the node. Moments are accumulated shifted by the query's own
value (``v - s``), which keeps the variance accurate where all values nearly agree.

Co-moments are stored as 6 entries in the order xx, xy, xz, yy, yz, zz.
"""

from __future__ import annotations

from typing import NamedTuple

import numba
import numpy as np
from numba import njit, prange

# OpenMP, else numba's own work queue; TBB last (an old system TBB only warns)
numba.config.THREADING_LAYER_PRIORITY = ["omp", "workqueue", "tbb"]

LEAF_SIZE = 12
_STACK = 128  # tree depth is ~log2(N / LEAF_SIZE); 128 covers any cloud that fits in memory


class KDTree(NamedTuple):
    """Tree over M points; node arrays have one row per node, root first.

    points : (M, 3) float64, the points in tree order.
    perm : (M,) int64, ``points[k] = input[perm[k]]``.
    start, end : (K,) int64, each node holds tree-order points ``start:end``.
    left, right : (K,) int64 child indices, -1 for a leaf.
    lo, hi : (K, 3) float64, tight bounding box of each node's points.
    """

    points: np.ndarray
    perm: np.ndarray
    start: np.ndarray
    end: np.ndarray
    left: np.ndarray
    right: np.ndarray
    lo: np.ndarray
    hi: np.ndarray


class Moments(NamedTuple):
    """Moments of a per-point 3-vector, per node (or per ball).

    count : (K,) float64, number of points with weight 1.
    mean : (K, 3) float64.
    comoment : (K, 6) float64, sum of (v - mean)(v - mean)^T, entries xx xy xz yy yz zz.
    """

    count: np.ndarray
    mean: np.ndarray
    comoment: np.ndarray


def build_tree(points: np.ndarray, leaf_size: int = LEAF_SIZE) -> KDTree:
    """Build a median-split k-d tree over finite ``points`` ((M, 3) float64, M >= 1)."""
    points = np.ascontiguousarray(points, dtype=np.float64)
    perm, start, end, left, right, lo, hi = _build(points, leaf_size)
    return KDTree(np.ascontiguousarray(points[perm]), perm, start, end, left, right, lo, hi)


def node_moments(tree: KDTree, values: np.ndarray, weights: np.ndarray) -> Moments:
    """Moments of ``values`` ((M, 3), tree order) over each node, counting weight-1 points."""
    count, mean, com = _node_moments(
        tree.start, tree.end, tree.right, tree.left,
        np.ascontiguousarray(values, dtype=np.float64),
        np.ascontiguousarray(weights, dtype=np.float64),
    )
    return Moments(count, mean, com)


def ball_moments(tree: KDTree, moments: Moments, values: np.ndarray, weights: np.ndarray,
                 radius: float, shifts: np.ndarray) -> Moments:
    """Moments of ``values`` over the ball of ``radius`` (metres) around every tree point.

    values, weights : (M, 3) and (M,), tree order, the same arrays ``moments`` was built from.
    shifts : (M, 3), a value near each query's own (its own value); only affects rounding.
    Returns per-point count, mean and *population* covariance (co-moment / count); points
    whose ball holds no weight get count 0 and NaN mean and covariance.
    """
    r2 = float(radius) * float(radius)
    return Moments(*_ball_moments(
        tree.points, r2, tree.start, tree.end, tree.left, tree.right, tree.lo, tree.hi,
        np.ascontiguousarray(values, dtype=np.float64),
        np.ascontiguousarray(weights, dtype=np.float64),
        moments.count, moments.mean, moments.comoment,
        np.ascontiguousarray(shifts, dtype=np.float64),
    ))


# --------------------------------------------------------------------------- kernels


@njit(cache=True, nogil=True)
def _select(perm, points, dim, s, e, k):
    """Reorder perm[s:e] so perm[k] is the k-th smallest by points[:, dim] (quickselect)."""
    lo = s
    hi = e - 1
    while hi > lo:
        mid = (lo + hi) >> 1
        a = points[perm[lo], dim]
        b = points[perm[mid], dim]
        c = points[perm[hi], dim]
        if a > b:
            a, b = b, a
        if b > c:
            b = c
        pivot = a if a > b else b  # median of three
        i = lo
        j = hi
        while i <= j:
            while points[perm[i], dim] < pivot:
                i += 1
            while points[perm[j], dim] > pivot:
                j -= 1
            if i <= j:
                t = perm[i]
                perm[i] = perm[j]
                perm[j] = t
                i += 1
                j -= 1
        if k <= j:
            hi = j
        elif k >= i:
            lo = i
        else:
            return


@njit(cache=True, nogil=True)
def _build(points, leaf_size):
    n = points.shape[0]
    perm = np.arange(n)
    cap = 4 * (n // max(leaf_size // 2, 1)) + 8
    start = np.empty(cap, np.int64)
    end = np.empty(cap, np.int64)
    left = np.full(cap, -1, np.int64)
    right = np.full(cap, -1, np.int64)
    lo = np.empty((cap, 3))
    hi = np.empty((cap, 3))
    stack = np.empty(_STACK, np.int64)
    start[0] = 0
    end[0] = n
    count = 1
    stack[0] = 0
    sp = 1
    while sp > 0:
        sp -= 1
        node = stack[sp]
        s = start[node]
        e = end[node]
        for d in range(3):
            lo[node, d] = np.inf
            hi[node, d] = -np.inf
        for t in range(s, e):
            p = perm[t]
            for d in range(3):
                v = points[p, d]
                if v < lo[node, d]:
                    lo[node, d] = v
                if v > hi[node, d]:
                    hi[node, d] = v
        if e - s <= leaf_size:
            continue
        dim = 0
        extent = hi[node, 0] - lo[node, 0]
        for d in range(1, 3):
            if hi[node, d] - lo[node, d] > extent:
                extent = hi[node, d] - lo[node, d]
                dim = d
        if extent == 0.0:  # all points identical: one leaf, whatever its size
            continue
        mid = (s + e) >> 1
        _select(perm, points, dim, s, e, mid)
        lc = count
        rc = count + 1
        count += 2
        start[lc] = s
        end[lc] = mid
        start[rc] = mid
        end[rc] = e
        left[node] = lc
        right[node] = rc
        stack[sp] = rc
        stack[sp + 1] = lc
        sp += 2
    return perm, start[:count], end[:count], left[:count], right[:count], lo[:count], hi[:count]


@njit(cache=True, nogil=True)
def _node_moments(start, end, right, left, values, weights):
    k = start.shape[0]
    count = np.zeros(k)
    mean = np.zeros((k, 3))
    com = np.zeros((k, 6))
    for node in range(k - 1, -1, -1):  # children always have larger indices than parents
        if right[node] < 0:
            n = 0.0
            s0 = 0.0
            s1 = 0.0
            s2 = 0.0
            for t in range(start[node], end[node]):
                w = weights[t]
                n += w
                s0 += w * values[t, 0]
                s1 += w * values[t, 1]
                s2 += w * values[t, 2]
            count[node] = n
            if n == 0.0:
                continue
            m0 = s0 / n
            m1 = s1 / n
            m2 = s2 / n
            mean[node, 0] = m0
            mean[node, 1] = m1
            mean[node, 2] = m2
            for t in range(start[node], end[node]):
                w = weights[t]
                d0 = values[t, 0] - m0
                d1 = values[t, 1] - m1
                d2 = values[t, 2] - m2
                com[node, 0] += w * d0 * d0
                com[node, 1] += w * d0 * d1
                com[node, 2] += w * d0 * d2
                com[node, 3] += w * d1 * d1
                com[node, 4] += w * d1 * d2
                com[node, 5] += w * d2 * d2
        else:
            a = left[node]
            b = right[node]
            na = count[a]
            nb = count[b]
            n = na + nb
            count[node] = n
            if n == 0.0:
                continue
            d0 = mean[b, 0] - mean[a, 0]
            d1 = mean[b, 1] - mean[a, 1]
            d2 = mean[b, 2] - mean[a, 2]
            f = nb / n
            mean[node, 0] = mean[a, 0] + d0 * f
            mean[node, 1] = mean[a, 1] + d1 * f
            mean[node, 2] = mean[a, 2] + d2 * f
            g = na * nb / n  # Chan et al.: M2 = M2a + M2b + d d^T na nb / n
            com[node, 0] = com[a, 0] + com[b, 0] + d0 * d0 * g
            com[node, 1] = com[a, 1] + com[b, 1] + d0 * d1 * g
            com[node, 2] = com[a, 2] + com[b, 2] + d0 * d2 * g
            com[node, 3] = com[a, 3] + com[b, 3] + d1 * d1 * g
            com[node, 4] = com[a, 4] + com[b, 4] + d1 * d2 * g
            com[node, 5] = com[a, 5] + com[b, 5] + d2 * d2 * g
    return count, mean, com


@njit(cache=True, nogil=True)
def _query_one(q0, q1, q2, r2, s0, s1, s2, pts, start, end, left, right, lo, hi,
               values, weights, ncount, nmean, ncom, acc, stack):
    """Accumulate into acc[0:10] = n, sum(v - s) (3), sum((v - s)(v - s)^T) (6)."""
    for k in range(10):
        acc[k] = 0.0
    stack[0] = 0
    sp = 1
    while sp > 0:
        sp -= 1
        node = stack[sp]
        if ncount[node] == 0.0:
            continue
        # nearest and farthest squared distance from q to the node's box
        a0 = lo[node, 0] - q0
        b0 = q0 - hi[node, 0]
        a1 = lo[node, 1] - q1
        b1 = q1 - hi[node, 1]
        a2 = lo[node, 2] - q2
        b2 = q2 - hi[node, 2]
        n0 = max(a0, b0, 0.0)
        n1 = max(a1, b1, 0.0)
        n2 = max(a2, b2, 0.0)
        if (n0 * n0 + n1 * n1) + n2 * n2 > r2:
            continue
        f0 = max(-a0, -b0)
        f1 = max(-a1, -b1)
        f2 = max(-a2, -b2)
        if (f0 * f0 + f1 * f1) + f2 * f2 <= r2:
            n = ncount[node]
            d0 = nmean[node, 0] - s0
            d1 = nmean[node, 1] - s1
            d2 = nmean[node, 2] - s2
            acc[0] += n
            acc[1] += n * d0
            acc[2] += n * d1
            acc[3] += n * d2
            acc[4] += ncom[node, 0] + n * d0 * d0
            acc[5] += ncom[node, 1] + n * d0 * d1
            acc[6] += ncom[node, 2] + n * d0 * d2
            acc[7] += ncom[node, 3] + n * d1 * d1
            acc[8] += ncom[node, 4] + n * d1 * d2
            acc[9] += ncom[node, 5] + n * d2 * d2
            continue
        if right[node] >= 0:
            stack[sp] = right[node]
            stack[sp + 1] = left[node]
            sp += 2
            continue
        for t in range(start[node], end[node]):
            w = weights[t]
            if w == 0.0:
                continue
            dx = pts[t, 0] - q0
            dy = pts[t, 1] - q1
            dz = pts[t, 2] - q2
            if (dx * dx + dy * dy) + dz * dz <= r2:
                d0 = values[t, 0] - s0
                d1 = values[t, 1] - s1
                d2 = values[t, 2] - s2
                acc[0] += w
                acc[1] += d0
                acc[2] += d1
                acc[3] += d2
                acc[4] += d0 * d0
                acc[5] += d0 * d1
                acc[6] += d0 * d2
                acc[7] += d1 * d1
                acc[8] += d1 * d2
                acc[9] += d2 * d2


@njit(cache=True, parallel=True)
def _ball_moments(pts, r2, start, end, left, right, lo, hi, values, weights,
                  ncount, nmean, ncom, shifts):
    m = pts.shape[0]
    count = np.zeros(m)
    mean = np.full((m, 3), np.nan)
    cov = np.full((m, 6), np.nan)
    chunk = 256
    nchunks = (m + chunk - 1) // chunk
    for c in prange(nchunks):
        acc = np.empty(10)
        stack = np.empty(_STACK, np.int64)
        for i in range(c * chunk, min(m, (c + 1) * chunk)):
            s0 = shifts[i, 0]
            s1 = shifts[i, 1]
            s2 = shifts[i, 2]
            _query_one(pts[i, 0], pts[i, 1], pts[i, 2], r2, s0, s1, s2, pts, start, end,
                       left, right, lo, hi, values, weights, ncount, nmean, ncom, acc, stack)
            n = acc[0]
            count[i] = n
            if n == 0.0:
                continue
            u0 = acc[1] / n
            u1 = acc[2] / n
            u2 = acc[3] / n
            mean[i, 0] = s0 + u0
            mean[i, 1] = s1 + u1
            mean[i, 2] = s2 + u2
            cov[i, 0] = max(acc[4] / n - u0 * u0, 0.0)
            cov[i, 1] = acc[5] / n - u0 * u1
            cov[i, 2] = acc[6] / n - u0 * u2
            cov[i, 3] = max(acc[7] / n - u1 * u1, 0.0)
            cov[i, 4] = acc[8] / n - u1 * u2
            cov[i, 5] = max(acc[9] / n - u2 * u2, 0.0)
    return count, mean, cov
