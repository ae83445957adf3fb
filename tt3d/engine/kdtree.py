"""A k-d tree whose nodes carry moment sums, and exact ball and k-nearest queries over it.

The score needs, for every point and radius r, only the count, mean and (co)variance of some
per-point 3-vector (a normal, or the position itself) over the ball ``||x_j - x_i|| <= r``.
Each tree node stores those moments of its points (count, mean, co-moment about the mean,
merged bottom-up with Chan's formula); a query adds whole nodes that lie inside the ball,
skips nodes outside it and tests single points only in leaves that the ball's surface cuts.
A ball holding the whole cloud is one addition at the root.

Exactness: a point is in the ball iff ``(dx*dx + dy*dy) + dz*dz <= r*r`` with
``d = x_j - x_i`` in float64, the same test as the brute-force definition. A node is taken
whole only if its farthest corner passes that test and skipped only if its nearest point
fails it; floating-point subtraction is monotone, so both decisions agree with the per-point
test for every point inside the node. Moments are accumulated shifted by the query's own
value (``v - s``), which keeps the variance accurate where all values nearly agree.

Layouts: node boxes ``(K, 6)`` as lo_x hi_x lo_y hi_y lo_z hi_z; packed moments ``(K, 10)``
as count (``COUNT``), mean (3, ``MEAN``), co-moment (6, ``COMOMENT``: xx xy xz yy yz zz;
``DIAGONAL`` picks xx yy zz within it). Points, values and weights are in tree order, split
into x, y, z arrays so leaf loops read contiguous memory.

Invariants the kernels rely on (checked where they enter, tested in
tests/test_kdtree_reference.py):

- Points, values and weights are finite (``build_tree`` and ``ball_moments`` refuse
  others): a NaN would make box tests false both ways and poison whole-node sums. Callers
  give a missing value weight 0 and value 0.
- No ``fastmath``, and no reassociation: every kernel is compiled with numba's default
  strict IEEE semantics, so LLVM fuses no multiply-add and the compiled kernels return
  what their own Python code returns, bit for bit (``kernel.py_func``; tested). The
  membership test is written ``(dx*dx + dy*dy) + dz*dz <= r*r`` everywhere, the
  brute-force twin's order.
- The walk stacks (``_STACK`` entries) hold at most depth + 1 nodes; ``build_tree`` checks
  the tree's depth against it (median splits keep the depth near log2(M / LEAF_SIZE)).
- A lane of a grouped query adds exactly the nodes and points a lone query would, in the
  same order (other lanes add +0.0): results per point do not depend on the grouping, and
  a plain Python walk of one query (tests/kdtree_walk.py) gives the same bits.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from tt3d.engine import threads

LEAF_SIZE = 16
_STACK = 128  # tree depth is ~log2(N / LEAF_SIZE); 128 covers any cloud that fits in memory

#: columns of packed moments (K, 10)
COUNT = 0
MEAN = slice(1, 4)
COMOMENT = slice(4, 10)
#: the variances xx, yy, zz within a co-moment (6,)
DIAGONAL = [0, 3, 5]


class KDTree(NamedTuple):
    """Tree over M points; node arrays have one row per node, root first.

    points : (M, 3) float64, the points in tree order (``xyz`` holds them as 3 rows).
    perm : (M,) int64, ``points[k] = input[perm[k]]``.
    start, end : (K,) int64, each node holds tree-order points ``start:end``.
    left, right : (K,) int64 child indices, -1 for a leaf.
    box : (K, 6) float64, tight bounding box of each node's points.
    """

    points: np.ndarray
    xyz: np.ndarray
    perm: np.ndarray
    start: np.ndarray
    end: np.ndarray
    left: np.ndarray
    right: np.ndarray
    box: np.ndarray


class Moments(NamedTuple):
    """Moments of a per-point 3-vector, per node or per ball; row = one node or point.

    count : (K,) float64 number of weight-1 points; mean : (K, 3);
    comoment : (K, 6) entries xx xy xz yy yz zz. For nodes it is the sum of
    (v - mean)(v - mean)^T; for balls (``ball_moments``) the population covariance.
    """

    count: np.ndarray
    mean: np.ndarray
    comoment: np.ndarray

    @classmethod
    def from_packed(cls, packed: np.ndarray) -> Moments:
        return cls(packed[:, COUNT], packed[:, MEAN], packed[:, COMOMENT])


def build_tree(points: np.ndarray, leaf_size: int = LEAF_SIZE) -> KDTree:
    """Build a median-split k-d tree over finite ``points`` ((M, 3) float64, M >= 1)."""
    points = np.ascontiguousarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3 or not points.shape[0]:
        raise ValueError(f"points must be (M >= 1, 3), got {points.shape}")
    if not np.isfinite(points).all():
        raise ValueError("points must be finite (leave invalid points out)")
    perm, start, end, left, right, box, tp = _build(points, leaf_size)
    if tree_depth(left, right) + 2 > _STACK:
        raise ValueError(f"tree deeper than the walk stack ({_STACK})")
    return KDTree(tp, np.ascontiguousarray(tp.T), perm, start, end, left, right, box)


def tree_depth(left: np.ndarray, right: np.ndarray) -> int:
    """Levels below the root (0 for a single leaf)."""
    depth, level = 0, np.array([0])
    while True:
        kids = np.concatenate([left[level], right[level]])
        level = kids[kids >= 0]
        if not level.size:
            return depth
        depth += 1


def ball_moments(tree: KDTree, values: np.ndarray, weights: np.ndarray, radius: float,
                 shifts: np.ndarray | None = None, full: bool = True) -> Moments:
    """Moments of ``values`` over the ball of ``radius`` metres around every tree point.

    values, weights : (M, 3) and (M,), tree order. shifts : (M, 3), a value near each
    query's own (default: its own value); it only affects rounding.
    Returns per-point count, mean and population covariance; a ball that holds no weight
    gets count 0 and NaN mean and covariance. ``full=False`` computes only the variances
    (covariance entries xy, xz, yz are NaN), which is all eq. 3 needs, and is faster.
    """
    vals = np.ascontiguousarray(values, dtype=np.float64)
    w = np.ascontiguousarray(weights, dtype=np.float64)
    if not (np.isfinite(vals).all() and np.isfinite(w).all()):
        raise ValueError("values and weights must be finite (give missing values weight 0)")
    rows = vals.T.copy()  # x, y, z rows: contiguous in the leaf loops
    nodes = _node_moments(tree.start, tree.end, tree.left, tree.right, rows, w)
    shifts = vals if shifts is None else np.ascontiguousarray(shifts, dtype=np.float64)
    out = _walk(_ball_moments_grouped, tree.xyz.shape[1], query_groups(tree), tree.xyz,
                float(radius) * float(radius), tree.start, tree.end, tree.left, tree.right,
                tree.box, rows, w, nodes, shifts, full)
    return Moments.from_packed(out)


def knn(tree: KDTree, k: int, queries: np.ndarray | None = None) -> np.ndarray:
    """Indices (tree order) of the ``k`` nearest tree points of every tree point (or of the
    tree points ``queries`` (Q,), tree order), itself included, nearest first; (M, k) or
    (Q, k) int64. Ties in distance go to the lower tree index."""
    if queries is None:
        queries = np.arange(tree.xyz.shape[1])
    return _knn(tree.xyz, tree.start, tree.end, tree.left, tree.right, tree.box, k,
                np.ascontiguousarray(queries, np.int64))


# --------------------------------------------------------------------------- kernels


@njit(cache=True, nogil=True)
def _select(perm, coords, dim, s, e, k):
    """Reorder perm[s:e] so perm[k] is the k-th smallest by its coordinate ``dim``
    (quickselect). ``coords`` (M, 3) holds the points in perm's order and moves with it:
    the partition reads memory in order instead of gathering through perm."""
    lo = s
    hi = e - 1
    while hi > lo:
        mid = (lo + hi) >> 1
        a = coords[lo, dim]
        b = coords[mid, dim]
        c = coords[hi, dim]
        if a > b:
            a, b = b, a
        if b > c:
            b = c
        pivot = a if a > b else b  # median of three
        i = lo
        j = hi
        while i <= j:
            while coords[i, dim] < pivot:
                i += 1
            while coords[j, dim] > pivot:
                j -= 1
            if i <= j:
                t = perm[i]
                perm[i] = perm[j]
                perm[j] = t
                for d in range(3):
                    x = coords[i, d]
                    coords[i, d] = coords[j, d]
                    coords[j, d] = x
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
    coords = points.copy()  # the points in perm's order, moved with it
    cap = 4 * (n // max(leaf_size // 2, 1)) + 8
    start = np.empty(cap, np.int64)
    end = np.empty(cap, np.int64)
    left = np.full(cap, -1, np.int64)
    right = np.full(cap, -1, np.int64)
    box = np.empty((cap, 6))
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
            box[node, 2 * d] = np.inf
            box[node, 2 * d + 1] = -np.inf
        for t in range(s, e):
            for d in range(3):
                v = coords[t, d]
                if v < box[node, 2 * d]:
                    box[node, 2 * d] = v
                if v > box[node, 2 * d + 1]:
                    box[node, 2 * d + 1] = v
        if e - s <= leaf_size:
            continue
        dim = 0
        extent = box[node, 1] - box[node, 0]
        for d in range(1, 3):
            if box[node, 2 * d + 1] - box[node, 2 * d] > extent:
                extent = box[node, 2 * d + 1] - box[node, 2 * d]
                dim = d
        if extent == 0.0:  # all points identical: one leaf, whatever its size
            continue
        # split so that the left side holds whole leaves: leaves come out full
        nleaves = (e - s + leaf_size - 1) // leaf_size
        mid = s + ((nleaves + 1) // 2) * leaf_size
        _select(perm, coords, dim, s, e, mid)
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
    return (perm, start[:count], end[:count], left[:count], right[:count], box[:count],
            coords)


@njit(cache=True, nogil=True)
def _node_moments(start, end, left, right, v, w):
    k = start.shape[0]
    out = np.zeros((k, 10))
    for node in range(k - 1, -1, -1):  # children always have larger indices than parents
        if right[node] < 0:
            n = 0.0
            s0 = 0.0
            s1 = 0.0
            s2 = 0.0
            for t in range(start[node], end[node]):
                n += w[t]
                s0 += w[t] * v[0, t]
                s1 += w[t] * v[1, t]
                s2 += w[t] * v[2, t]
            out[node, 0] = n
            if n == 0.0:
                continue
            m0 = s0 / n
            m1 = s1 / n
            m2 = s2 / n
            c00 = c01 = c02 = c11 = c12 = c22 = 0.0
            for t in range(start[node], end[node]):
                d0 = v[0, t] - m0
                d1 = v[1, t] - m1
                d2 = v[2, t] - m2
                c00 += w[t] * d0 * d0
                c01 += w[t] * d0 * d1
                c02 += w[t] * d0 * d2
                c11 += w[t] * d1 * d1
                c12 += w[t] * d1 * d2
                c22 += w[t] * d2 * d2
            out[node, 1] = m0
            out[node, 2] = m1
            out[node, 3] = m2
            out[node, 4] = c00
            out[node, 5] = c01
            out[node, 6] = c02
            out[node, 7] = c11
            out[node, 8] = c12
            out[node, 9] = c22
        else:
            _merge_children(out, node, left[node], right[node])
    return out


@njit(cache=True, nogil=True)
def _merge_children(out, node, a, b):
    """Row ``node`` of packed node moments ``out`` from its children's rows a and b: counts
    added, means and co-moments merged exactly (Chan et al.: M2 = M2a + M2b + d d^T na nb /
    n, d the difference of the means)."""
    na = out[a, 0]
    nb = out[b, 0]
    n = na + nb
    out[node, 0] = n
    if n == 0.0:
        return
    d0 = out[b, 1] - out[a, 1]
    d1 = out[b, 2] - out[a, 2]
    d2 = out[b, 3] - out[a, 3]
    f = nb / n
    out[node, 1] = out[a, 1] + d0 * f
    out[node, 2] = out[a, 2] + d1 * f
    out[node, 3] = out[a, 3] + d2 * f
    g = na * nb / n
    out[node, 4] = out[a, 4] + out[b, 4] + d0 * d0 * g
    out[node, 5] = out[a, 5] + out[b, 5] + d0 * d1 * g
    out[node, 6] = out[a, 6] + out[b, 6] + d0 * d2 * g
    out[node, 7] = out[a, 7] + out[b, 7] + d1 * d1 * g
    out[node, 8] = out[a, 8] + out[b, 8] + d1 * d2 * g
    out[node, 9] = out[a, 9] + out[b, 9] + d2 * d2 * g


_LANES = 16  # queries answered together: the points of one small subtree
_BLOCK = 16  # groups per task of a grouped walk (``_blocks``)


@njit(cache=True, nogil=True)
def _ball_moments_grouped(lo, hi, groups, xyz, r2, start, end, left, right, box, v, w,
                          nodes, shifts, full, out):
    """Ball sums for every tree point. The queries of one group (the points of a small
    subtree, <= _LANES) walk the tree together: node tests and sums run across the group's
    lanes in vector loops, and each lane keeps only the nodes still undecided for it (a 0/1
    mask per stack entry). A lane adds exactly the nodes and points a lone query would, in
    the same order (other lanes' work adds +0.0), so results do not depend on grouping.

    Accumulates per lane: n, sum(v - s) (3), sum((v - s)(v - s)^T) (6); returns (M, 10)
    count, mean, population covariance into ``out`` (M, 10), for the blocks of groups
    ``lo`` to ``hi`` (``_walk``)."""
    L = _LANES
    ng = groups.shape[0]
    nb = _blocks(ng)
    stride = _coprime_stride(nb)
    for it in range(lo, hi):
        # threads take contiguous runs of iterations; a coprime stride spreads each run
        # over the whole cloud, so dense and sparse regions are shared out evenly
        blk = (it * stride) % nb
        q0 = np.empty(L)
        q1 = np.empty(L)
        q2 = np.empty(L)
        s0 = np.empty(L)
        s1 = np.empty(L)
        s2 = np.empty(L)
        acc = np.empty((10, L))
        inside = np.empty(L)
        amb = np.empty(L)
        stack = np.empty(_STACK, np.int64)
        masks = np.empty((_STACK, L))
        gbox = np.empty(6)
        for g in range(blk * _BLOCK, min(ng, (blk + 1) * _BLOCK)):
            g0 = groups[g, 0]
            g1 = groups[g, 1]
            _start_group(xyz, g0, g1, acc, gbox, q0, q1, q2, masks)
            for j in range(L):
                i = min(g0 + j, g1 - 1)
                s0[j] = shifts[i, 0]
                s1[j] = shifts[i, 1]
                s2[j] = shifts[i, 2]
            stack[0] = 0
            sp = 1
            while sp > 0:
                sp -= 1
                node = stack[sp]
                cnt = nodes[node, 0]
                if cnt == 0.0:
                    continue
                bx0 = box[node, 0]
                bx1 = box[node, 1]
                by0 = box[node, 2]
                by1 = box[node, 3]
                bz0 = box[node, 4]
                bz1 = box[node, 5]
                n_in = 0
                n_amb = 0
                for j in range(L):
                    lx = bx0 - q0[j]
                    hx = q0[j] - bx1
                    ly = by0 - q1[j]
                    hy = q1[j] - by1
                    lz = bz0 - q2[j]
                    hz = q2[j] - bz1
                    nx = max(max(lx, hx), 0.0)
                    ny = max(max(ly, hy), 0.0)
                    nz = max(max(lz, hz), 0.0)
                    fx = max(-lx, -hx)
                    fy = max(-ly, -hy)
                    fz = max(-lz, -hz)
                    near_ok = (nx * nx + ny * ny) + nz * nz <= r2
                    far_ok = (fx * fx + fy * fy) + fz * fz <= r2
                    mk = masks[sp, j]
                    inside[j] = mk if far_ok else 0.0
                    amb[j] = mk if (near_ok and not far_ok) else 0.0
                    n_in += 1 if inside[j] > 0.0 else 0
                    n_amb += 1 if amb[j] > 0.0 else 0
                if n_in > 0:
                    m0 = nodes[node, 1]
                    m1 = nodes[node, 2]
                    m2 = nodes[node, 3]
                    c00 = nodes[node, 4]
                    c01 = nodes[node, 5]
                    c02 = nodes[node, 6]
                    c11 = nodes[node, 7]
                    c12 = nodes[node, 8]
                    c22 = nodes[node, 9]
                    for j in range(L):
                        f = inside[j]
                        d0 = m0 - s0[j]
                        d1 = m1 - s1[j]
                        d2 = m2 - s2[j]
                        acc[0, j] += f * cnt
                        acc[1, j] += f * (cnt * d0)
                        acc[2, j] += f * (cnt * d1)
                        acc[3, j] += f * (cnt * d2)
                        acc[4, j] += f * (c00 + cnt * d0 * d0)
                        acc[7, j] += f * (c11 + cnt * d1 * d1)
                        acc[9, j] += f * (c22 + cnt * d2 * d2)
                    if full:
                        for j in range(L):
                            f = inside[j]
                            d0 = m0 - s0[j]
                            d1 = m1 - s1[j]
                            d2 = m2 - s2[j]
                            acc[5, j] += f * (c01 + cnt * d0 * d1)
                            acc[6, j] += f * (c02 + cnt * d0 * d2)
                            acc[8, j] += f * (c12 + cnt * d1 * d2)
                if n_amb == 0:
                    continue
                if right[node] >= 0:
                    for j in range(L):
                        masks[sp, j] = amb[j]
                        masks[sp + 1, j] = amb[j]
                    stack[sp] = right[node]
                    stack[sp + 1] = left[node]
                    sp += 2
                    continue
                for t in range(start[node], end[node]):
                    px = xyz[0, t]
                    py = xyz[1, t]
                    pz = xyz[2, t]
                    # farther than r from the group's box: out of every lane's ball
                    ex = max(max(gbox[0] - px, px - gbox[1]), 0.0)
                    ey = max(max(gbox[2] - py, py - gbox[3]), 0.0)
                    ez = max(max(gbox[4] - pz, pz - gbox[5]), 0.0)
                    if (ex * ex + ey * ey) + ez * ez > r2:
                        continue
                    wt = w[t]
                    v0 = v[0, t]
                    v1 = v[1, t]
                    v2 = v[2, t]
                    # two copies of the lane loop, each a straight vector loop: a test of ``full``
                    # inside one loop stops LLVM from vectorizing it
                    if full:
                        for j in range(L):
                            dx = px - q0[j]
                            dy = py - q1[j]
                            dz = pz - q2[j]
                            f = amb[j] * wt if (dx * dx + dy * dy) + dz * dz <= r2 else 0.0
                            d0 = v0 - s0[j]
                            d1 = v1 - s1[j]
                            d2 = v2 - s2[j]
                            acc[0, j] += f
                            acc[1, j] += f * d0
                            acc[2, j] += f * d1
                            acc[3, j] += f * d2
                            acc[4, j] += f * (d0 * d0)
                            acc[5, j] += f * (d0 * d1)
                            acc[6, j] += f * (d0 * d2)
                            acc[7, j] += f * (d1 * d1)
                            acc[8, j] += f * (d1 * d2)
                            acc[9, j] += f * (d2 * d2)
                    else:
                        for j in range(L):
                            dx = px - q0[j]
                            dy = py - q1[j]
                            dz = pz - q2[j]
                            f = amb[j] * wt if (dx * dx + dy * dy) + dz * dz <= r2 else 0.0
                            d0 = v0 - s0[j]
                            d1 = v1 - s1[j]
                            d2 = v2 - s2[j]
                            acc[0, j] += f
                            acc[1, j] += f * d0
                            acc[2, j] += f * d1
                            acc[3, j] += f * d2
                            acc[4, j] += f * (d0 * d0)
                            acc[7, j] += f * (d1 * d1)
                            acc[9, j] += f * (d2 * d2)
            _finish_group(out, acc, g0, g1, s0, s1, s2, full)


@njit(cache=True, nogil=True)
def _start_group(pts, g0, g1, acc, gbox, q0, q1, q2, masks):
    """A grouped walk's start for the queries ``pts[:, g0:g1]`` ((3, M) rows): sums
    zeroed, the group's box, each lane's query point (the last one repeated in unused
    lanes) and the root's lane mask (1 for a used lane)."""
    acc[:] = 0.0
    gbox[0] = gbox[2] = gbox[4] = np.inf
    gbox[1] = gbox[3] = gbox[5] = -np.inf
    for i in range(g0, g1):
        for d in range(3):
            gbox[2 * d] = min(gbox[2 * d], pts[d, i])
            gbox[2 * d + 1] = max(gbox[2 * d + 1], pts[d, i])
    for j in range(q0.shape[0]):
        i = min(g0 + j, g1 - 1)
        q0[j] = pts[0, i]
        q1[j] = pts[1, i]
        q2[j] = pts[2, i]
        masks[0, j] = 1.0 if g0 + j < g1 else 0.0


@njit(cache=True, nogil=True)
def _finish_group(out, acc, g0, g1, s0, s1, s2, full):
    """Rows g0:g1 of ``out`` (count, mean, population covariance) from a group's sums
    shifted by ``s`` per lane; NaN where a ball holds no weight; the covariances xy, xz,
    yz NaN unless ``full``."""
    for j in range(g1 - g0):
        i = g0 + j
        n = acc[0, j]
        out[i, 0] = n
        if n == 0.0:
            for k in range(1, 10):
                out[i, k] = np.nan
            continue
        u0 = acc[1, j] / n
        u1 = acc[2, j] / n
        u2 = acc[3, j] / n
        out[i, 1] = s0[j] + u0
        out[i, 2] = s1[j] + u1
        out[i, 3] = s2[j] + u2
        out[i, 4] = max(acc[4, j] / n - u0 * u0, 0.0)
        out[i, 7] = max(acc[7, j] / n - u1 * u1, 0.0)
        out[i, 9] = max(acc[9, j] / n - u2 * u2, 0.0)
        if full:
            out[i, 5] = acc[5, j] / n - u0 * u1
            out[i, 6] = acc[6, j] / n - u0 * u2
            out[i, 8] = acc[8, j] / n - u1 * u2
        else:
            out[i, 5] = out[i, 6] = out[i, 8] = np.nan


@njit(cache=True, nogil=True)
def _blocks(groups):
    """Tasks of a grouped walk: ``_BLOCK`` query groups each (work arrays are allocated
    once per thread)."""
    return (groups + _BLOCK - 1) // _BLOCK


def _walk(kernel, m: int, groups: np.ndarray, *args) -> np.ndarray:
    """(M, 10) packed moments from the grouped walk ``kernel`` over the query ``groups``,
    its blocks shared out over the engine's threads."""
    out = np.empty((m, 10))
    threads.split(kernel, _blocks(groups.shape[0]), groups, *args, out)
    return out


@njit(cache=True, nogil=True)
def _coprime_stride(n):
    """A stride near 0.618 n that is coprime to n (1 for n <= 2)."""
    if n <= 2:
        return 1
    s = max(1, int(0.6180339887 * n))
    while True:
        a = n
        b = s
        while b:
            a, b = b, a % b
        if a == 1:
            return s
        s += 1


def query_groups(tree: KDTree, lanes: int = _LANES) -> np.ndarray:
    """(G, 2) tree-order ranges start:end covering every point once: the largest subtrees
    of at most ``lanes`` points (a bigger leaf, of identical points, is cut into pieces)."""
    return _query_groups(tree.start, tree.end, tree.left, tree.right, lanes)


@njit(cache=True, nogil=True)
def _query_groups(start, end, left, right, lanes):
    out = np.empty((start.shape[0] + end[0] // lanes + 1, 2), np.int64)
    stack = np.empty(_STACK, np.int64)
    stack[0] = 0
    sp = 1
    g = 0
    while sp > 0:
        sp -= 1
        node = stack[sp]
        size = end[node] - start[node]
        if size > lanes and right[node] >= 0:
            stack[sp] = right[node]
            stack[sp + 1] = left[node]
            sp += 2
            continue
        for a in range(start[node], end[node], lanes):
            out[g, 0] = a
            out[g, 1] = min(a + lanes, end[node])
            g += 1
    return out[:g]


@njit(cache=True, nogil=True)
def _knn(xyz, start, end, left, right, box, k, queries):
    """Serial: its few hundred queries (the ground fit's local planes) take ~2 ms, and a
    parallel loop cost ~3 s more of compiling on a first run."""
    m = xyz.shape[1]
    nq = len(queries)
    out = np.empty((nq, k), np.int64)
    stack = np.empty(_STACK, np.int64)
    best_d = np.empty(k)
    best_i = np.empty(k, np.int64)
    for i in range(nq):
        q0 = xyz[0, queries[i]]
        q1 = xyz[1, queries[i]]
        q2 = xyz[2, queries[i]]
        for j in range(k):
            best_d[j] = np.inf
            best_i[j] = m
        stack[0] = 0
        sp = 1
        while sp > 0:
            sp -= 1
            node = stack[sp]
            nx = max(box[node, 0] - q0, q0 - box[node, 1], 0.0)
            ny = max(box[node, 2] - q1, q1 - box[node, 3], 0.0)
            nz = max(box[node, 4] - q2, q2 - box[node, 5], 0.0)
            if (nx * nx + ny * ny) + nz * nz > best_d[k - 1]:
                continue
            if right[node] >= 0:
                a = left[node]
                b = right[node]
                # visit the child nearer to q first (pushed last)
                ca = max(box[a, 0] - q0, q0 - box[a, 1], 0.0) ** 2 + \
                    max(box[a, 2] - q1, q1 - box[a, 3], 0.0) ** 2 + \
                    max(box[a, 4] - q2, q2 - box[a, 5], 0.0) ** 2
                cb = max(box[b, 0] - q0, q0 - box[b, 1], 0.0) ** 2 + \
                    max(box[b, 2] - q1, q1 - box[b, 3], 0.0) ** 2 + \
                    max(box[b, 4] - q2, q2 - box[b, 5], 0.0) ** 2
                if ca <= cb:
                    stack[sp] = b
                    stack[sp + 1] = a
                else:
                    stack[sp] = a
                    stack[sp + 1] = b
                sp += 2
                continue
            for t in range(start[node], end[node]):
                dx = xyz[0, t] - q0
                dy = xyz[1, t] - q1
                dz = xyz[2, t] - q2
                d = (dx * dx + dy * dy) + dz * dz
                if d < best_d[k - 1] or (d == best_d[k - 1] and t < best_i[k - 1]):
                    j = k - 1  # insertion into the sorted list of the k best
                    while j > 0 and (best_d[j - 1] > d or
                                     (best_d[j - 1] == d and best_i[j - 1] > t)):
                        best_d[j] = best_d[j - 1]
                        best_i[j] = best_i[j - 1]
                        j -= 1
                    best_d[j] = d
                    best_i[j] = t
        for j in range(k):
            out[i, j] = best_i[j]
    return out
