"""The up direction of the ground, found so that obstacles cannot tilt it.

In order:

1. ``up`` given by the caller (``--up``, a pose, the sensor's mounting): used as it is.
2. Georeferenced clouds whose sensor position is unknown (the points' centre farther than
   ``GEO_OFFSET`` from the stated sensor origin, as an airborne LAS tile in UTM with the
   default origin 0): +z, the map frame's up by convention.
3. Otherwise a prior from the sensor's frame: a camera frame (optical axis z, image y down:
   most points lie ahead along +z) has up near -y; anything else (lidar, robot frames,
   upright depth frames) near +z. The ground plane is fitted by RANSAC among planes whose
   normal lies within ``CONE_DEG`` of that prior, then refitted by least squares on its
   inliers. Walls and box faces are outside the cone; a plane tilted by a robot's pitch or
   roll (up to the cone) is found. If no plane holds ``MIN_INLIERS`` of the points the
   prior is used.
"""

from __future__ import annotations

import math

import numpy as np

GEO_OFFSET = 10_000.0  # metres
CONE_DEG = 35.0
MIN_INLIERS = 0.05
_HYPOTHESES = 256
_SAMPLE = 20_000
_PROBE = 4_000


def prior_up(points: np.ndarray, origin: np.ndarray) -> tuple[np.ndarray, str]:
    """The sensor frame's usual up axis (see the module doc) and its name."""
    view = points - origin
    rng = np.linalg.norm(view, axis=1)
    ok = rng > 0
    ahead = np.median(view[ok, 2] / rng[ok]) if ok.any() else 0.0
    if ahead > 0.5:
        return np.array([0.0, -1.0, 0.0]), "-y (camera frame)"
    return np.array([0.0, 0.0, 1.0]), "+z"


def _coordinate_order(points: np.ndarray) -> np.ndarray:
    """The order of (M, 3) points by x, then y, then z (``np.lexsort``); one sort by x when
    no two x are equal (the same order, a quarter of the time)."""
    order = np.argsort(points[:, 0], kind="stable")
    x = points[order, 0]
    if len(x) < 2 or np.all(x[1:] != x[:-1]):
        return order
    return np.lexsort((points[:, 2], points[:, 1], points[:, 0]))


def estimate_up(points: np.ndarray, origin: np.ndarray, tol: float | None = None,
                seed: int = 0) -> tuple[np.ndarray, str]:
    """Unit up vector (3,) of the ground of (M, 3) ``points`` (metres, any frame) seen from
    ``origin`` (3,), and how it was found. ``tol`` is the RANSAC inlier distance in metres
    (default: 2 % of the bounding-box diagonal, clipped to 0.02..0.3 m). Deterministic for a
    given ``seed``; a translation of points and origin together changes nothing."""
    if len(points) and np.linalg.norm(points.mean(axis=0) - origin) > GEO_OFFSET:
        return np.array([0.0, 0.0, 1.0]), "+z (georeferenced, sensor position unknown)"
    prior, name = prior_up(points, origin)
    if len(points) < 3:
        return prior, f"{name} (too few points to fit)"
    rng = np.random.default_rng(seed)
    # sampled in coordinate order, not input order: the same points are drawn whatever the
    # order of the cloud, and after any translation (which keeps the order)
    points = points[_coordinate_order(points)]
    sample = points if len(points) <= _SAMPLE else points[np.sort(
        rng.choice(len(points), _SAMPLE, replace=False))]
    if tol is None:
        diag = float(np.linalg.norm(np.ptp(sample, axis=0)))
        tol = min(max(0.02 * diag, 0.02), 0.3)
    triples = rng.integers(0, len(sample), (_HYPOTHESES, 3))
    a, b, c = (sample[triples[:, k]] for k in range(3))
    n = np.cross(b - a, c - a)
    norm = np.linalg.norm(n, axis=1)
    good = norm > 0
    n = n[good] / norm[good, None]
    a = a[good]
    n *= np.where(n @ prior < 0, -1.0, 1.0)[:, None]
    in_cone = n @ prior >= math.cos(math.radians(CONE_DEG))
    n, a = n[in_cone], a[in_cone]
    if not len(n):
        return prior, f"{name} (no plane in the cone)"
    probe = sample if len(sample) <= _PROBE else sample[rng.choice(len(sample), _PROBE,
                                                                    replace=False)]
    offset = np.einsum("ij,ij->i", a, n)
    counts = (np.abs(probe @ n.T - offset) < tol).sum(axis=0)
    best = int(np.argmax(counts))
    if counts[best] < MIN_INLIERS * len(probe):
        return prior, f"{name} (no ground plane found)"
    inliers = sample[np.abs(sample @ n[best] - offset[best]) < tol]
    _, vecs = np.linalg.eigh(np.cov((inliers - inliers.mean(axis=0)).T))
    up = vecs[:, 0]
    if up @ prior < 0:
        up = -up
    if up @ prior < math.cos(math.radians(CONE_DEG)):
        up = n[best]
    return up / np.linalg.norm(up), f"ground plane (RANSAC near {name})"
