"""Unit normals by PCA of a neighbourhood, oriented toward the sensor.

A normal is the eigenvector of the smallest eigenvalue of the neighbourhood's population
covariance: in closed form where the two smallest eigenvalues are well apart (the usual case
on a surface), else by cyclic Jacobi iteration on the 3 x 3 matrix; both agree with LAPACK's
``eigh`` to ~1e-13. It is NaN
where the neighbourhood has fewer than ``min_points`` points or is (numerically) a line:
middle eigenvalue <= 1e-12 x largest. Orientation: the normal n at x is flipped so that
``n . (origin - x) > 0``; where ``|n . (origin - x)| <= 1e-9 |origin - x|`` (a surface seen
edge-on, e.g. a single lidar ring) the sign is a tie, broken by making the largest-magnitude
component of n positive (the first such component on equal magnitudes).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from tt3d.engine import threads
from tt3d.engine.kdtree import KDTree, ball_moments, knn

DEGENERATE_RATIO = 1e-12
EDGE_ON = 1e-9
_CHUNK = 256


def radius_normals(tree: KDTree, origin: np.ndarray, radius: float,
                   min_points: int) -> np.ndarray:
    """Oriented PCA normals of each tree point's ball of ``radius`` metres, (M, 3)."""
    ball = ball_moments(tree, tree.points, np.ones(tree.points.shape[0]), radius)
    return normals_from_cov(ball.comoment, ball.count, tree.xyz, origin, min_points)


def knn_normals(tree: KDTree, origin: np.ndarray, k: int, min_points: int) -> np.ndarray:
    """Oriented PCA normals of the ``k`` nearest neighbours (the point included), (M, 3).

    Where the cloud has fewer than max(k, min_points) points every normal is NaN.
    """
    m = tree.points.shape[0]
    if m < max(k, min_points):
        return np.full((m, 3), np.nan)
    idx = knn(tree, k)
    out = np.empty((m, 3))
    threads.split(_knn_normals, _chunks(m), tree.xyz, idx, np.asarray(origin, np.float64),
                  out)
    return out


@njit(cache=True, nogil=True, inline="always")
def _rotate(a, v, p, q):
    apq = a[p, q]
    if apq == 0.0:
        return
    theta = (a[q, q] - a[p, p]) / (2.0 * apq)
    t = 1.0 / (abs(theta) + np.sqrt(theta * theta + 1.0))
    if theta < 0.0:
        t = -t
    c = 1.0 / np.sqrt(t * t + 1.0)
    s = t * c
    for k in range(3):
        akp = a[k, p]
        akq = a[k, q]
        a[k, p] = c * akp - s * akq
        a[k, q] = s * akp + c * akq
    for k in range(3):
        apk = a[p, k]
        aqk = a[q, k]
        a[p, k] = c * apk - s * aqk
        a[q, k] = s * apk + c * aqk
    a[p, q] = a[q, p] = 0.0  # zero by construction of the rotation (Numerical Recipes)
    for k in range(3):
        vkp = v[k, p]
        vkq = v[k, q]
        v[k, p] = c * vkp - s * vkq
        v[k, q] = s * vkp + c * vkq


@njit(cache=True, nogil=True)
def eigenvalues3(c00, c01, c02, c11, c12, c22):
    """Ascending eigenvalues (l0, l1, l2) of the symmetric 3 x 3 matrix with entries xx xy
    xz yy yz zz (Smith 1961, trigonometric; a diagonal matrix is read off directly)."""
    p1 = c01 * c01 + c02 * c02 + c12 * c12
    q = (c00 + c11 + c22) / 3.0
    if p1 == 0.0:
        lo = min(c00, min(c11, c22))
        hi = max(c00, max(c11, c22))
        return lo, c00 + c11 + c22 - lo - hi, hi
    d0 = c00 - q
    d1 = c11 - q
    d2 = c22 - q
    p2 = d0 * d0 + d1 * d1 + d2 * d2 + 2.0 * p1
    p = np.sqrt(p2 / 6.0)
    b00 = d0 / p
    b11 = d1 / p
    b22 = d2 / p
    b01 = c01 / p
    b02 = c02 / p
    b12 = c12 / p
    det = (b00 * (b11 * b22 - b12 * b12) - b01 * (b01 * b22 - b12 * b02)
           + b02 * (b01 * b12 - b11 * b02))
    r = min(max(det / 2.0, -1.0), 1.0)
    phi = np.arccos(r) / 3.0
    l2 = q + 2.0 * p * np.cos(phi)
    l0 = q + 2.0 * p * np.cos(phi + 2.0 * np.pi / 3.0)
    return l0, 3.0 * q - l0 - l2, l2


@njit(cache=True, nogil=True)
def _analytic(c00, c01, c02, c11, c12, c22):
    """Smallest-eigenvalue eigenvector of a symmetric 3 x 3 matrix in closed form (Smith's
    trigonometric eigenvalues, the null vector of A - l0 I as the largest cross product of
    two of its rows). Returns (n0, n1, n2, ok); ok is False where that is not accurate to
    ~1e-13 (the two smallest eigenvalues closer than 1e-3 x the largest, or a diagonal
    matrix) and Jacobi must decide instead."""
    if c01 * c01 + c02 * c02 + c12 * c12 == 0.0:  # diagonal: Jacobi orders the axes
        return 0.0, 0.0, 0.0, False
    l0, l1, l2 = eigenvalues3(c00, c01, c02, c11, c12, c22)
    if not (l1 - l0) > 1e-3 * abs(l2) or not l1 > DEGENERATE_RATIO * l2:
        return 0.0, 0.0, 0.0, False
    # rows of A - l0 I
    r00 = c00 - l0
    r11 = c11 - l0
    r22 = c22 - l0
    x0 = c01 * c12 - c02 * r11  # row0 x row1
    x1 = c02 * c01 - r00 * c12
    x2 = r00 * r11 - c01 * c01
    y0 = c01 * r22 - c02 * c12  # row0 x row2
    y1 = c02 * c02 - r00 * r22
    y2 = r00 * c12 - c01 * c02
    z0 = r11 * r22 - c12 * c12  # row1 x row2
    z1 = c12 * c02 - c01 * r22
    z2 = c01 * c12 - r11 * c02
    nx = x0 * x0 + x1 * x1 + x2 * x2
    ny = y0 * y0 + y1 * y1 + y2 * y2
    nz = z0 * z0 + z1 * z1 + z2 * z2
    if nx >= ny and nx >= nz:
        f = 1.0 / np.sqrt(nx)
        return x0 * f, x1 * f, x2 * f, True
    if ny >= nz:
        f = 1.0 / np.sqrt(ny)
        return y0 * f, y1 * f, y2 * f, True
    f = 1.0 / np.sqrt(nz)
    return z0 * f, z1 * f, z2 * f, True


@njit(cache=True, nogil=True)
def _jacobi_normal(c00, c01, c02, c11, c12, c22, a, v):
    """The smallest-eigenvalue eigenvector of the symmetric 3 x 3 matrix by cyclic Jacobi
    rotations (``a``, ``v``: (3, 3) scratch), for the matrices ``_analytic`` leaves; ok is
    False for a degenerate one (middle eigenvalue <= DEGENERATE_RATIO x the largest). Not
    inlined: it is rare, and one compiled copy serves every kernel (inlined, each of the
    three call sites compiled it again: 2 s of a first run)."""
    a[0, 0] = c00
    a[0, 1] = a[1, 0] = c01
    a[0, 2] = a[2, 0] = c02
    a[1, 1] = c11
    a[1, 2] = a[2, 1] = c12
    a[2, 2] = c22
    for r in range(3):
        for s in range(3):
            v[r, s] = 1.0 if r == s else 0.0
    for _ in range(30):  # converges quadratically: 4 to 6 sweeps
        off = a[0, 1] * a[0, 1] + a[0, 2] * a[0, 2] + a[1, 2] * a[1, 2]
        diag = a[0, 0] * a[0, 0] + a[1, 1] * a[1, 1] + a[2, 2] * a[2, 2]
        if off <= 1e-36 * diag or off == 0.0:
            break
        _rotate(a, v, 0, 1)
        _rotate(a, v, 0, 2)
        _rotate(a, v, 1, 2)
    lo = 0
    hi = 0
    for r in range(1, 3):
        if a[r, r] < a[lo, lo]:
            lo = r
        if a[r, r] >= a[hi, hi]:
            hi = r
    if lo == hi:
        hi = 2 if lo != 2 else 1
    mid = 3 - lo - hi
    if not a[mid, mid] > DEGENERATE_RATIO * a[hi, hi]:
        return 0.0, 0.0, 0.0, False
    return v[0, lo], v[1, lo], v[2, lo], True


@njit(cache=True, nogil=True, inline="always")
def _normal_of(c00, c01, c02, c11, c12, c22, px, py, pz, origin, a, v, out, i):
    """PCA normal of covariance c, oriented toward origin from p, into out[i] (or NaN)."""
    n0, n1, n2, ok = _analytic(c00, c01, c02, c11, c12, c22)
    if not ok:
        n0, n1, n2, ok = _jacobi_normal(c00, c01, c02, c11, c12, c22, a, v)
        if not ok:
            out[i, 0] = out[i, 1] = out[i, 2] = np.nan
            return
    w0 = origin[0] - px
    w1 = origin[1] - py
    w2 = origin[2] - pz
    dot = n0 * w0 + n1 * w1 + n2 * w2
    if abs(dot) <= EDGE_ON * np.sqrt(w0 * w0 + w1 * w1 + w2 * w2):
        big = n0
        if abs(n1) > abs(big):
            big = n1
        if abs(n2) > abs(big):
            big = n2
        flip = big < 0.0
    else:
        flip = dot < 0.0
    sign = -1.0 if flip else 1.0
    out[i, 0] = sign * n0
    out[i, 1] = sign * n1
    out[i, 2] = sign * n2


def normals_from_cov(cov: np.ndarray, count: np.ndarray, xyz: np.ndarray,
                     origin: np.ndarray, min_points: float) -> np.ndarray:
    """Oriented unit normals (M, 3) of population covariances ``cov`` (M, 6: xx, xy, xz,
    yy, yz, zz) of ``count`` (M,) points around ``xyz`` ((3, M) rows x, y, z); NaN where
    the count is below ``min_points`` or the covariance is degenerate (module doc)."""
    m = cov.shape[0]
    out = np.empty((m, 3))
    threads.split(_normals_from_cov, _chunks(m), cov, count, xyz,
                  np.asarray(origin, np.float64), float(min_points), out)
    return out


def normals_and_slopes(cov: np.ndarray, count: np.ndarray, xyz: np.ndarray,
                       origin: np.ndarray, wide_cov: np.ndarray, wide_count: np.ndarray,
                       up: np.ndarray, min_points: float) -> tuple[np.ndarray, np.ndarray]:
    """The oriented normals (M, 3) of ``normals_from_cov(cov, count, xyz, origin,
    min_points)``, and per point (M,) the smaller of two slopes in degrees (folded to
    0..90) against ``up`` (3,): that normal's and the normal's of the covariance
    ``wide_cov`` (M, 6) of ``wide_count`` (M,) points (NaN where both are NaN). One pass:
    the terrain score's two slopes without a second array of normals."""
    m = cov.shape[0]
    normals = np.empty((m, 3))
    slope = np.empty(m)
    threads.split(_normals_and_slopes, _chunks(m), cov, count, xyz,
                  np.asarray(origin, np.float64), wide_cov, wide_count,
                  np.asarray(up, np.float64), float(min_points), normals, slope)
    return normals, slope


@njit(cache=True, nogil=True)
def _normals_and_slopes(lo, hi, cov, count, xyz, origin, wide_cov, wide_count, up,
                        min_points, out, slope):
    """``normals_and_slopes`` for the chunks ``lo`` to ``hi`` of ``_CHUNK`` rows: the wider
    normal first, through ``out``'s own row, then the chosen one. One call of
    ``_normal_of`` in the loop: each call site of an inlined function is compiled again
    (this kernel takes about 1 s of a first run, its Jacobi fallback another)."""
    m = cov.shape[0]
    for c in range(lo, hi):
        a = np.empty((3, 3))
        v = np.empty((3, 3))
        for i in range(c * _CHUNK, min(m, (c + 1) * _CHUNK)):
            wide = np.nan
            for which in range(2):
                src = wide_cov if which == 0 else cov
                n = wide_count[i] if which == 0 else count[i]
                if not n >= min_points:
                    out[i, 0] = out[i, 1] = out[i, 2] = np.nan
                else:
                    _normal_of(src[i, 0], src[i, 1], src[i, 2], src[i, 3], src[i, 4],
                               src[i, 5], xyz[0, i], xyz[1, i], xyz[2, i], origin, a, v,
                               out, i)
                if which == 0:
                    wide = _cos_to(out, i, up)
            own = _cos_to(out, i, up)
            # the smaller angle is the larger cosine's (arccos and degrees are monotone:
            # one arccos a point, the same value as the smaller of two)
            cos = wide if np.isnan(own) else (own if np.isnan(wide) else max(own, wide))
            slope[i] = np.degrees(np.arccos(min(cos, 1.0))) if cos == cos else np.nan


@njit(cache=True, nogil=True, inline="always")
def _cos_to(n, i, up):
    """|cos| of the angle between the normal ``n[i]`` and ``up`` (NaN for a NaN normal)."""
    return abs(n[i, 0] * up[0] + n[i, 1] * up[1] + n[i, 2] * up[2])


def _chunks(m: int) -> int:
    return (m + _CHUNK - 1) // _CHUNK


@njit(cache=True, nogil=True)
def _normals_from_cov(lo, hi, cov, count, xyz, origin, min_points, out):
    """``normals_from_cov`` for the chunks ``lo`` to ``hi`` of ``_CHUNK`` rows."""
    m = cov.shape[0]
    for c in range(lo, hi):
        a = np.empty((3, 3))
        v = np.empty((3, 3))
        for i in range(c * _CHUNK, min(m, (c + 1) * _CHUNK)):
            if not count[i] >= min_points:
                out[i, 0] = out[i, 1] = out[i, 2] = np.nan
                continue
            _normal_of(cov[i, 0], cov[i, 1], cov[i, 2], cov[i, 3], cov[i, 4], cov[i, 5],
                       xyz[0, i], xyz[1, i], xyz[2, i], origin, a, v, out, i)


@njit(cache=True, nogil=True)
def _knn_normals(lo, hi, xyz, idx, origin, out):
    """Oriented normals of the ``k`` points ``idx`` (M, k) of each row, into ``out`` (M, 3),
    for the chunks ``lo`` to ``hi`` of ``_CHUNK`` rows."""
    m, k = idx.shape
    for c in range(lo, hi):
        a = np.empty((3, 3))
        v = np.empty((3, 3))
        for i in range(c * _CHUNK, min(m, (c + 1) * _CHUNK)):
            s0 = s1 = s2 = 0.0
            for j in range(k):
                t = idx[i, j]
                s0 += xyz[0, t]
                s1 += xyz[1, t]
                s2 += xyz[2, t]
            m0 = s0 / k
            m1 = s1 / k
            m2 = s2 / k
            c00 = c01 = c02 = c11 = c12 = c22 = 0.0
            for j in range(k):
                t = idx[i, j]
                d0 = xyz[0, t] - m0
                d1 = xyz[1, t] - m1
                d2 = xyz[2, t] - m2
                c00 += d0 * d0
                c01 += d0 * d1
                c02 += d0 * d2
                c11 += d1 * d1
                c12 += d1 * d2
                c22 += d2 * d2
            _normal_of(c00 / k, c01 / k, c02 / k, c11 / k, c12 / k, c22 / k,
                       xyz[0, i], xyz[1, i], xyz[2, i], origin, a, v, out, i)
