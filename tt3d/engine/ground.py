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
   prior is used. A plane scores its inliers less the points more than the tolerance
   below it: the ground carries the scene, so little lies under it (a plane cutting
   through a wall's foot has half the wall below it; an indoor camera on a table finds
   the table, not a plane through the walls). The winner is refined by least squares on
   its inliers, the tolerance shrinking to three robust deviations of their residuals, so
   points of an obstacle's foot within a loose tolerance do not tilt it.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from tt3d.engine import threads

GEO_OFFSET = 10_000.0  # metres
CONE_DEG = 35.0
MIN_INLIERS = 0.05
_HYPOTHESES = 256
_SAMPLE = 20_000
_PROBE = 4_000
_REFINE = 4  # least-squares refits of the chosen plane
_LOCAL_K = 24  # neighbours of a local plane hypothesis


def prior_up(points: np.ndarray, origin: np.ndarray) -> tuple[np.ndarray, str]:
    """The sensor frame's usual up axis (see the module doc) and its name."""
    x, y, z = (points[:, k] - origin[k] for k in range(3))  # columns: 3x as fast
    rng = np.sqrt((x * x + y * y) + z * z)  # np.linalg.norm's sum, term for term
    ok = rng > 0
    if ok.any() and median_above(z[ok] / rng[ok], 0.5):
        return np.array([0.0, -1.0, 0.0]), "-y (camera frame)"
    return np.array([0.0, 0.0, 1.0]), "+z"


def median_above(values: np.ndarray, level: float) -> bool:
    """``np.median(values) > level`` for (K >= 1,) finite values, by counting the values
    above ``level`` where the count decides it (more than K // 2 of them: the middle value,
    or both middle values, are above; fewer than K - K // 2: the middle value, or the
    upper of the two, is not), the median itself only where the two middle values
    straddle it (a median of a scan's 78,000 points took 1 ms)."""
    n = len(values)
    above = int(np.count_nonzero(values > level))
    if above > n // 2:
        return True
    if above < n - n // 2:  # fewer than the upper middle's rank: that value is not above
        return False
    return bool(np.median(values) > level)


def _coordinate_order(points: np.ndarray) -> np.ndarray:
    """An order of (M, 3) points by x, then y, then z: ``np.lexsort``'s, but for the order
    among identical points (the same values, so the ordered points are the same array).
    One sort by x (numpy's quicksort, 2.7 times as fast as its stable sort at 10^6), then
    only the runs of equal x sorted again by y and z (a lidar scan has few: a full lexsort
    took 3.5 times as long on the RELLIS-3D OS1 scan)."""
    order = np.argsort(points[:, 0])
    x = points[order, 0]
    if len(x) < 2:
        return order
    same = x[1:] == x[:-1]
    if not same.any():
        return order
    # positions (in x order) that share their x with a neighbour: whole runs, in x order
    tied = np.flatnonzero(np.r_[same, False] | np.r_[False, same])
    run = np.cumsum(np.r_[True, ~same])[tied]  # which run each belongs to (increasing)
    sub = order[tied]
    order[tied] = sub[np.lexsort((points[sub, 2], points[sub, 1], run))]
    return order


def estimate_up(points: np.ndarray, origin: np.ndarray, tol: float | None = None,
                seed: int = 0) -> tuple[np.ndarray, str]:
    """Unit up vector (3,) of the ground of (M, 3) ``points`` (metres, any frame) seen from
    ``origin`` (3,), and how it was found. ``tol`` is the RANSAC inlier distance in metres
    (default: 0.5 % of the bounding-box diagonal, clipped to 0.02..0.1 m). Deterministic for a
    given ``seed``; a translation of points and origin together changes nothing."""
    # the centre a column at a time: numpy's mean along axis 0 took 0.7 ms of a frame's fit
    centre = np.array([points[:, k].mean() for k in range(3)]) if len(points) else None
    if centre is not None and np.linalg.norm(centre - origin) > GEO_OFFSET:
        return np.array([0.0, 0.0, 1.0]), "+z (georeferenced, sensor position unknown)"
    prior, name = prior_up(points, origin)
    if len(points) < 3:
        return prior, f"{name} (too few points to fit)"
    rng = np.random.default_rng(seed)
    # sampled in coordinate order, not input order: the same points are drawn whatever the
    # order of the cloud, and after any translation (which keeps the order)
    order = _coordinate_order(points)
    sample = points[order if len(points) <= _SAMPLE else order[np.sort(
        rng.choice(len(points), _SAMPLE, replace=False))]]  # only the sample gathered
    if tol is None:
        diag = float(np.linalg.norm([np.ptp(sample[:, k]) for k in range(3)]))
        tol = min(max(0.005 * diag, 0.02), 0.1)
    n, a = _hypotheses(sample, rng)
    n *= np.where(n @ prior < 0, -1.0, 1.0)[:, None]
    in_cone = n @ prior >= math.cos(math.radians(CONE_DEG))
    n, a = n[in_cone], a[in_cone]
    if not len(n):
        return prior, f"{name} (no plane in the cone)"
    probe = sample if len(sample) <= _PROBE else sample[rng.choice(len(sample), _PROBE,
                                                                    replace=False)]
    offset = np.einsum("ij,ij->i", a, n)
    inlying, below = plane_counts(probe, n, offset, tol)
    best = int(np.argmax(inlying - below))
    if inlying[best] < MIN_INLIERS * len(probe):
        return prior, f"{name} (no ground plane found)"
    up = _refine(sample, n[best], offset[best], tol, prior)
    if up @ prior < math.cos(math.radians(CONE_DEG)):
        up = n[best]
    return up / np.linalg.norm(up), f"ground plane (RANSAC near {name})"


def plane_counts(probe: np.ndarray, normals: np.ndarray, offset: np.ndarray, tol: float
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Per plane (H,): how many of the (P, 3) ``probe`` points lie within ``tol`` metres of
    it, and how many more than ``tol`` below it. Plane j is ``normals[j]`` (H, 3, unit) and
    ``offset[j]`` (H,): a point's height is (x n0 + y n1) + z n2 - offset. One pass over the
    planes on the engine's threads, no (P, H) temporaries (the matrix of heights was 16 MB
    a frame, and writing and reading it cost more than the comparisons)."""
    columns = np.ascontiguousarray(np.asarray(probe, np.float64).T)
    normals = np.ascontiguousarray(normals, np.float64)
    inside = np.zeros(len(normals), np.int64)
    under = np.zeros(len(normals), np.int64)
    threads.split(_plane_counts, len(normals), columns, normals,
                  np.ascontiguousarray(offset, np.float64), float(tol), inside, under)
    return inside, under


@njit(cache=True, nogil=True)
def _plane_counts(lo, hi, columns, normals, offset, tol, inside, under):
    """``plane_counts`` for the planes lo..hi; ``columns`` (3, P) the probe's x, y, z."""
    x, y, z = columns[0], columns[1], columns[2]
    for j in range(lo, hi):
        n0, n1, n2, off = normals[j, 0], normals[j, 1], normals[j, 2], offset[j]
        a = 0
        b = 0
        for i in range(x.shape[0]):
            height = (x[i] * n0 + y[i] * n1) + z[i] * n2 - off
            a += abs(height) < tol
            b += height < -tol
        inside[j] = a
        under[j] = b


def _hypotheses(sample: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray,
                                                                        np.ndarray]:
    """Candidate planes through (M, 3) ``sample``: unit normals (H, 3) and a point on each
    (H, 3). Half are planes through three random points; half are the least-squares planes
    of a random point's ``_LOCAL_K`` nearest neighbours, so a ground that holds a tenth of
    the points (a table seen at a grazing angle) is still proposed: three random points lie
    on it once in a thousand draws, a local plane once in ten."""
    triples = rng.integers(0, len(sample), (_HYPOTHESES, 3))
    a, b, c = (sample[triples[:, k]] for k in range(3))
    n = np.cross(b - a, c - a)
    k = min(_LOCAL_K, len(sample))
    seeds = rng.integers(0, len(sample), _HYPOTHESES)
    centres, scatter = _local_moments(sample, nearest_in_x_order(sample, seeds, k))
    _, vecs = np.linalg.eigh(scatter)
    n = np.concatenate([n, vecs[:, :, 0]])
    a = np.concatenate([a, centres])
    norm = np.linalg.norm(n, axis=1)
    good = norm > 0
    return n[good] / norm[good, None], a[good]


@njit(cache=True, nogil=True)
def _local_moments(points, idx):
    """Per row of ``idx`` (S, k): the mean (S, 3) of the points ``points[idx[s]]`` and
    their scatter matrix about it (S, 3, 3), in one pass each (numpy's mean over the
    gathered (S, k, 3) array and an einsum took 0.7 ms of a frame's ground fit)."""
    s_n, k = idx.shape
    centres = np.zeros((s_n, 3))
    scatter = np.zeros((s_n, 3, 3))
    for s in range(s_n):
        for j in range(k):
            for d in range(3):
                centres[s, d] += points[idx[s, j], d]
        for d in range(3):
            centres[s, d] /= k
        for j in range(k):
            p = idx[s, j]
            for a in range(3):
                da = points[p, a] - centres[s, a]
                for b in range(a, 3):
                    scatter[s, a, b] += da * (points[p, b] - centres[s, b])
        for a in range(3):
            for b in range(a):
                scatter[s, a, b] = scatter[s, b, a]
    return centres, scatter


def nearest_in_x_order(points: np.ndarray, seeds: np.ndarray, k: int) -> np.ndarray:
    """(S, k) int64: the indices of the ``k`` points of (M, 3) ``points``, sorted by x,
    nearest each of ``points[seeds]`` (S,), itself included, nearest first, ties to the
    lower index (a stable argsort of the distances). Each seed scans outward along x on
    both sides until the x gap alone exceeds its k-th distance: the ground fit's 256 seeds
    in 20,000 points in a fraction of a millisecond, where a k-d tree took 5 ms to build
    (and 4 s to compile on a first run)."""
    pts = np.ascontiguousarray(points, np.float64)
    if len(pts) > 1 and not (np.diff(pts[:, 0]) >= 0).all():
        raise ValueError("points must be sorted by x")
    out = np.empty((len(seeds), k), np.int64)
    threads.split(_nearest_rows, len(seeds), pts, np.ascontiguousarray(seeds, np.int64),
                  out)
    return out


@njit(cache=True, nogil=True)
def _nearest_rows(lo, hi, points, seeds, out):
    k = out.shape[1]
    m = points.shape[0]
    best = np.empty(k)
    for s in range(lo, hi):
        q = seeds[s]
        filled = 0
        for side in (1, -1):
            i = q if side == 1 else q - 1
            while 0 <= i < m:
                dx = points[i, 0] - points[q, 0]
                if filled == k and dx * dx > best[k - 1]:
                    break  # every point farther along this side is farther in x alone
                dy = points[i, 1] - points[q, 1]
                dz = points[i, 2] - points[q, 2]
                d = (dx * dx + dy * dy) + dz * dz
                if filled < k or d < best[k - 1] or (d == best[k - 1]
                                                     and i < out[s, k - 1]):
                    j = filled if filled < k else k - 1
                    while j > 0 and (best[j - 1] > d or (best[j - 1] == d
                                                         and out[s, j - 1] > i)):
                        best[j] = best[j - 1]
                        out[s, j] = out[s, j - 1]
                        j -= 1
                    best[j] = d
                    out[s, j] = i
                    if filled < k:
                        filled += 1
                i += side


def _refine(sample: np.ndarray, normal: np.ndarray, offset: float, tol: float,
            prior: np.ndarray) -> np.ndarray:
    """The plane (``normal`` (3,), ``offset``) refitted by least squares to the (M, 3)
    ``sample`` points within ``tol`` of it, ``_REFINE`` times, the tolerance shrinking to
    three robust deviations (1.4826 MAD) of the inliers' residuals (never below 1 mm);
    the unit normal (3,) on the side of ``prior``."""
    up = normal
    pts = np.ascontiguousarray(sample, np.float64)
    for _ in range(_REFINE):
        inside, centre, cov = _inlier_moments(pts, np.ascontiguousarray(up, np.float64),
                                              float(offset), float(tol))
        if inside.sum() < 3:
            break
        _, vecs = np.linalg.eigh(cov)
        up = vecs[:, 0] if vecs[:, 0] @ prior >= 0 else -vecs[:, 0]
        offset = float(centre @ up)
        spread = 1.4826 * float(np.median(_abs_heights(pts, inside, up, offset)))
        tol = max(min(tol, 3.0 * spread), 1e-3)
    return up


@njit(cache=True, nogil=True)
def _abs_heights(pts, inside, up, offset):
    """(K,) |height| above the plane (``up``, ``offset``) of the K points of (M, 3) ``pts``
    where ``inside``, in their order (a boolean gather of the points and a product took
    half a millisecond a refit on a frame)."""
    out = np.empty(pts.shape[0])
    k = 0
    for i in range(pts.shape[0]):
        if inside[i]:
            out[k] = abs((pts[i, 0] * up[0] + pts[i, 1] * up[1]) + pts[i, 2] * up[2] - offset)
            k += 1
    return out[:k]


@njit(cache=True, nogil=True)
def _inlier_moments(pts, up, offset, tol):
    """The points of (M, 3) ``pts`` within ``tol`` of the plane (``up``, ``offset``): a
    mask (M,), their mean (3,) and sample covariance (3, 3) (``np.cov``'s normalisation,
    M - 1); one pass for the mask and the sums, one for the co-moments."""
    m = pts.shape[0]
    inside = np.zeros(m, np.bool_)
    n = 0
    s = np.zeros(3)
    for i in range(m):
        h = pts[i, 0] * up[0] + pts[i, 1] * up[1] + pts[i, 2] * up[2] - offset
        if abs(h) < tol:
            inside[i] = True
            n += 1
            for d in range(3):
                s[d] += pts[i, d]
    centre = np.empty(3)
    for d in range(3):  # element by element: an array expression compiles slowly
        centre[d] = s[d] / max(n, 1)
    cov = np.zeros((3, 3))
    for i in range(m):
        if inside[i]:
            for a in range(3):
                da = pts[i, a] - centre[a]
                for b in range(a, 3):
                    cov[a, b] += da * (pts[i, b] - centre[b])
    for a in range(3):
        for b in range(a, 3):
            cov[a, b] /= max(n - 1, 1)
            cov[b, a] = cov[a, b]
    return inside, centre, cov
