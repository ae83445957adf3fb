"""Plain O(N^2) numpy twins of the engine, written from the definitions, not the engine.

Each routine loops over points and uses whole-cloud distance arrays: slow, obvious, and the
reference that the fast engine must match (1e-9).
"""

import numpy as np

DEGENERATE_RATIO = 1e-12
EDGE_ON = 1e-9


def in_ball(pts, i, r):
    d = pts - pts[i]
    return (d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]) + d[:, 2] * d[:, 2] <= r * r


def pca_normal(nb, min_points=3):
    if len(nb) < min_points:
        return np.full(3, np.nan)
    c = nb - nb.mean(axis=0)
    w, v = np.linalg.eigh(c.T @ c / len(nb))
    if not w[1] > DEGENERATE_RATIO * w[2]:
        return np.full(3, np.nan)
    return v[:, 0]


def orient(n, p, origin):
    if not np.isfinite(n).all():
        return n
    view = origin - p
    dot = float(n @ view)
    if abs(dot) <= EDGE_ON * np.linalg.norm(view):
        return -n if n[np.argmax(np.abs(n))] < 0 else n
    return -n if dot < 0 else n


def knn_normals(pts, k, origin, min_points=3):
    d2 = ((pts[:, None, :] - pts[None, :, :]) ** 2).sum(-1)
    out = np.full(pts.shape, np.nan)
    if len(pts) < max(k, min_points):
        return out
    for i in range(len(pts)):
        nb = pts[np.argsort(d2[i], kind="stable")[:k]]
        out[i] = orient(pca_normal(nb, min_points), pts[i], origin)
    return out


def radius_normals(pts, r, origin, min_points=3):
    return np.array([orient(pca_normal(pts[in_ball(pts, i, r)], min_points), pts[i], origin)
                     for i in range(len(pts))])


def ball_std(pts, normals, r, min_points=3):
    has = np.isfinite(normals).all(axis=1)
    out = np.full(pts.shape, np.nan)
    for i in range(len(pts)):
        nb = normals[in_ball(pts, i, r) & has]
        if len(nb) >= min_points:
            out[i] = nb.std(axis=0)
    return out


def score(pts, origin, radii, normals="scale", k=16, min_points=3):
    """Eqs. 1-5 on finite (N, 3) points. Returns (score (N,), tau (2, N, 3), normals)."""
    taus = []
    used = None
    base = knn_normals(pts, k, origin, min_points) if normals == "base" else None
    for r in radii:
        n = base if base is not None else radius_normals(pts, r, origin, min_points)
        used = n if used is None else used
        taus.append(ball_std(pts, n, r, min_points))
    tau = np.abs(taus[0] - taus[1])
    return tau.std(axis=1), np.array(taus), used
