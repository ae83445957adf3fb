"""Unit normals by PCA of a neighbourhood, oriented toward the sensor.

A normal is the eigenvector of the smallest eigenvalue of the neighbourhood's population
covariance. It is NaN where the neighbourhood has fewer than ``min_points`` points or is
(numerically) a line: middle eigenvalue <= 1e-12 x largest. Orientation: the normal n at x
is flipped so that ``n . (origin - x) > 0``; where ``|n . (origin - x)| <= 1e-9 |origin - x|``
(a surface seen edge-on, e.g. a single lidar ring) the sign is a tie, broken by making the
largest-magnitude component of n positive (the first such component on equal magnitudes).
"""

from __future__ import annotations

import numpy as np

DEGENERATE_RATIO = 1e-12
EDGE_ON = 1e-9


def covariance_matrices(cov6: np.ndarray) -> np.ndarray:
    """(M, 6) entries xx xy xz yy yz zz -> (M, 3, 3) symmetric matrices."""
    m = np.empty(cov6.shape[:-1] + (3, 3))
    m[..., 0, 0] = cov6[..., 0]
    m[..., 0, 1] = m[..., 1, 0] = cov6[..., 1]
    m[..., 0, 2] = m[..., 2, 0] = cov6[..., 2]
    m[..., 1, 1] = cov6[..., 3]
    m[..., 1, 2] = m[..., 2, 1] = cov6[..., 4]
    m[..., 2, 2] = cov6[..., 5]
    return m


def normals_from_covariance(cov: np.ndarray, count: np.ndarray, min_points: int) -> np.ndarray:
    """Smallest-eigenvalue eigenvectors of (M, 3, 3) ``cov``; NaN where degenerate.

    count : (M,) neighbourhood sizes. Returns (M, 3) unit vectors (not yet oriented).
    """
    out = np.full(cov.shape[:-1], np.nan)
    ok = (count >= min_points) & np.isfinite(cov).all(axis=(-1, -2))
    if not ok.any():
        return out
    w, v = np.linalg.eigh(cov[ok])
    line = ~(w[:, 1] > DEGENERATE_RATIO * w[:, 2])
    n = v[:, :, 0]
    n[line] = np.nan
    out[ok] = n
    return out


def orient_toward(normals: np.ndarray, points: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """Flip (M, 3) ``normals`` to face ``origin`` from (M, 3) ``points``; see module doc."""
    view = origin - points
    dot = np.einsum("ij,ij->i", normals, view)
    tie = np.abs(dot) <= EDGE_ON * np.linalg.norm(view, axis=1)
    big = np.argmax(np.abs(np.nan_to_num(normals)), axis=1)
    canonical = np.take_along_axis(normals, big[:, None], axis=1)[:, 0]
    flip = np.where(tie, canonical < 0, dot < 0)
    return np.where(flip[:, None], -normals, normals)


def knn_normals(points: np.ndarray, k: int, origin: np.ndarray, workers: int,
                min_points: int = 3) -> np.ndarray:
    """Oriented PCA normals of the ``k`` nearest neighbours (the point itself included).

    points : (M, 3) float64 metres, all finite. Uses SciPy's cKDTree. Returns (M, 3).
    Where M < k every neighbourhood is too small and all normals are NaN.
    """
    from scipy.spatial import cKDTree

    m = points.shape[0]
    if m < max(k, min_points):
        return np.full((m, 3), np.nan)
    _, idx = cKDTree(points).query(points, k=k, workers=workers)
    nb = points[idx]  # (M, k, 3)
    centred = nb - nb.mean(axis=1, keepdims=True)
    cov = np.einsum("mki,mkj->mij", centred, centred) / k
    n = normals_from_covariance(cov, np.full(m, k), min_points)
    return orient_toward(n, points, origin)
