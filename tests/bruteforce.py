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


# ---------------------------------------------------------------- method "terrain"

def cells_of(pts, edge, corner):
    """Each point's cell (cubes of ``edge`` metres, the grid's first corner at ``corner``)
    as an index (N,), and each cell's centroid (C, 3)."""
    keys = np.floor((pts - corner) / edge).astype(np.int64)
    _, cell = np.unique(keys, axis=0, return_inverse=True)
    cell = cell.reshape(-1)
    return cell, np.array([pts[cell == c].mean(axis=0) for c in range(cell.max() + 1)])


def cube_keys(pts, r0, k, corner):
    """Each point's cube key (N, 3) at rung k of the support (tt3d.engine.support): the
    chain's finest edge 0.6 r0 (even k) or 0.6 r0 sqrt 2 (odd k), halved k // 2 times
    (floor), and that rung's edge."""
    edge = 0.6 * r0 * np.sqrt(2.0) ** (k % 2)
    key = np.floor((pts - corner) / edge).astype(np.int64) // 2 ** (k // 2)
    return key, edge * 2 ** (k // 2)


def support_weights(pts, i, r0, k, corner):
    """(N,) weights of every point in point i's support at rung k, from the definition:
    the 27 cubes around point i's own, per axis 1 - f below, 1 at, f above, f point i's
    place in its own cube along that axis (clipped to 0..1)."""
    key, edge = cube_keys(pts, r0, k, corner)
    f = np.clip((pts[i] - corner) / edge - key[i], 0.0, 1.0)
    w = np.ones(len(pts))
    for d in range(3):
        off = key[:, d] - key[i, d]
        w *= np.select([off == -1, off == 0, off == 1], [1.0 - f[d], 1.0, f[d]], 0.0)
    return w


def grown_support(pts, r0, r_max, min_count, spread):
    """Per point: the first rung r0 * sqrt(2)^k (<= r_max) whose support (``support_weights``)
    weighs >= min_count with middle covariance eigenvalue >= spread x largest, that
    support's weighted population covariance (3, 3), the next rung's (the same where the
    ladder ends), and the chosen support's weight; NaN if none. The cubes start at the
    points' smallest coordinates."""
    ladder = []
    k = 0
    while r0 * np.sqrt(2.0) ** k <= r_max * (1 + 1e-9):
        ladder.append(r0 * np.sqrt(2.0) ** k)
        k += 1
    n = len(pts)
    corner = pts.min(axis=0)
    radius = np.full(n, np.nan)
    weight = np.full(n, np.nan)
    cov = np.full((n, 3, 3), np.nan)
    wider = np.full((n, 3, 3), np.nan)
    for i in range(n):
        covs = []
        for k in range(len(ladder)):
            w = support_weights(pts, i, r0, k, corner)
            mean = (w[:, None] * pts).sum(axis=0) / w.sum()
            c = pts - mean
            covs.append((w.sum(), (w[:, None] * c).T @ c / w.sum()))
        for k, (cnt, c) in enumerate(covs):
            e = np.linalg.eigvalsh(c)
            if cnt >= min_count and e[2] > 0 and e[1] >= spread * e[2]:
                radius[i] = ladder[k]
                weight[i] = cnt
                cov[i] = c
                wider[i] = covs[min(k + 1, len(covs) - 1)][1]
                break
    return radius, cov, wider, weight


def slope_of(c, up):
    """Degrees between the smallest-eigenvalue eigenvector of c and up, folded to 0..90."""
    if not np.isfinite(c).all():
        return np.nan
    w, v = np.linalg.eigh(c)
    if not w[1] > DEGENERATE_RATIO * w[2]:
        return np.nan
    return np.degrees(np.arccos(min(abs(v[:, 0] @ up), 1.0)))


def lowest_heights(pts, up, e1, e2, cell, reach):
    """Per point its cell (iu, iv) and height h; per occupied cell {(a, b): lowest height},
    lone lows (more than ``reach`` below every other cell within reach) set aside."""
    h = pts @ up
    u, v = pts @ e1, pts @ e2
    iu = np.floor((u - u.min()) / cell).astype(int)
    iv = np.floor((v - v.min()) / cell).astype(int)
    low = {}
    for a, b, z in zip(iu, iv, h):
        low[(a, b)] = min(low.get((a, b), np.inf), z)
    keys = np.array(list(low), float).reshape(-1, 2)  # every cell against every other
    lows = np.array(list(low.values()))
    others = {}
    for n, k in enumerate(low):
        d = cell * np.hypot(keys[:, 0] - k[0], keys[:, 1] - k[1])
        near = d <= reach * (1 + 1e-12)
        near[n] = False
        others[k] = lows[near].min() if near.any() else np.inf
    for k in low:  # a lone low (more than reach below every other cell): not ground
        if low[k] < others[k] - reach:
            kept = [z for a, b, z in zip(iu, iv, h) if (a, b) == k and z >= others[k] - reach]
            low[k] = min(kept, default=1e300)
    return iu, iv, h, low


def seen_through(pts, up, e1, e2, cell, reach, rise, sensor, inner=0.4, outer=1.0,
                 below=0.1, last=1.0):
    """Per point: is it a return seen through the ground (tt3d.engine.visible's definition),
    by loops over every occupied cell: in a closed depression of the ring of cells
    ``inner``..``outer`` metres around its own (each cell's low less ``rise`` x distance),
    with a ring cell on its far side from the sensor, and its ray's last ``last`` metres
    more than ``below`` under the lowest return of a cell it crosses (not its own), all
    along that crossing. Lowest heights after the lone lows (``lowest_heights``)."""
    iu, iv, h, low = lowest_heights(pts, up, e1, e2, cell, reach)
    u0, v0 = (pts @ e1).min(), (pts @ e2).min()
    gu, gv = (pts @ e1 - u0) / cell, (pts @ e2 - v0) / cell
    su, sv, sh = (sensor @ e1 - u0) / cell, (sensor @ e2 - v0) / cell, sensor @ up
    ground = {k: z for k, z in low.items() if z < 1e300}
    ku = np.array([k[0] for k in ground], float)  # every cell with ground, as arrays: each
    kv = np.array([k[1] for k in ground], float)  # point is still compared with all of them
    kz = np.array(list(ground.values()))
    out = np.zeros(len(pts), bool)
    for p in range(len(pts)):
        own = (iu[p], iv[p])
        d = cell * np.hypot(ku - own[0], kv - own[1])
        ring = (d >= inner * (1 - 1e-12)) & (d <= outer * (1 + 1e-12))
        if not ring.any() or not h[p] < (kz[ring] - rise * d[ring]).min():
            continue
        away = (own[0] + 0.5 - su, own[1] + 0.5 - sv)
        if not ((ku[ring] - own[0]) * away[0] + (kv[ring] - own[1]) * away[1] > 0).any():
            continue
        ray = np.array([su - gu[p], sv - gv[p], sh - h[p]])
        length = np.sqrt((ray[0] * cell) ** 2 + (ray[1] * cell) ** 2 + ray[2] ** 2)
        t_end = min(1.0, last / length)
        for k, z in ground.items():
            if k == own:
                continue
            lo, hi = 0.0, t_end
            for start, step, edge in ((gu[p], ray[0], k[0]), (gv[p], ray[1], k[1])):
                if step == 0:
                    if not edge <= start <= edge + 1:
                        lo, hi = 1.0, 0.0
                    continue
                a, b = sorted(((edge - start) / step, (edge + 1 - start) / step))
                lo, hi = max(lo, a), min(hi, b)
            if lo < hi and max(h[p] + lo * ray[2], h[p] + hi * ray[2]) < z - below:
                out[p] = True
                break
    return out


def visible_lowest_heights(pts, up, e1, e2, cell, reach, rise, sensor=None):
    """``lowest_heights``, then (with a ``sensor``) every cell's low without the returns
    ``seen_through`` the ground: the lowest of its other returns no lower than its low so
    far, or 1e300 (no ground)."""
    iu, iv, h, low = lowest_heights(pts, up, e1, e2, cell, reach)
    if sensor is None:
        return iu, iv, h, low
    seen = seen_through(pts, up, e1, e2, cell, reach, rise, sensor)
    for k in {(a, b) for a, b, s in zip(iu, iv, seen) if s}:
        low[k] = min((z for a, b, z, s in zip(iu, iv, h, seen)
                      if (a, b) == k and not s and z >= low[k]), default=1e300)
    return iu, iv, h, low


def step_height(pts, up, e1, e2, cell, reach, rise, sensor=None):
    """Height of each point above the slope-limited lower envelope (tt3d.engine.terrain's
    definition, lone lows more than ``reach`` below every other cell within reach set aside,
    and with a ``sensor`` the returns seen through the ground), by a loop over cells."""
    iu, iv, h, low = visible_lowest_heights(pts, up, e1, e2, cell, reach, rise, sensor)
    env = {}
    for (a, b) in low:
        best = low[(a, b)]
        for (c, d), z in low.items():
            dist = cell * np.hypot(c - a, d - b)
            if dist <= reach * (1 + 1e-12):
                best = min(best, z + rise * dist)
        env[(a, b)] = best
    return np.array([z - env[(a, b)] for a, b, z in zip(iu, iv, h)])


def hollow(pts, up, e1, e2, cell, reach, rise, sensor=None):
    """Per point: is its cell a hollow (tt3d.engine.terrain.hollow_cells' definition), by
    a walk along each line from each cell."""
    iu, iv, h, low = visible_lowest_heights(pts, up, e1, e2, cell, reach, rise, sensor)

    def level(k):
        ring = [low[(k[0] + a, k[1] + b)] for a in (-1, 0, 1) for b in (-1, 0, 1)
                if (a or b) and (k[0] + a, k[1] + b) in low]
        return low[k] < 1e300 and low[k] <= min(ring, default=np.inf) + rise * cell * 2 ** 0.5

    out = {}
    for k in low:
        out[k] = False
        for da, db in ((1, 0), (0, 1), (1, 1), (1, -1)):
            sides = []
            for sign in (1, -1):
                best, s = -np.inf, 1
                while cell * np.hypot(da, db) * s <= reach * (1 + 1e-12):
                    j = (k[0] + sign * s * da, k[1] + sign * s * db)
                    if j in low and level(j):
                        best = max(best, low[j] - rise * cell * np.hypot(da, db) * s)
                    s += 1
                sides.append(best)
            out[k] = out[k] or min(sides) > low[k]
    return np.array([out[(a, b)] for a, b in zip(iu, iv)])


def segment_cells(u0, v0, u1, v1):
    """The cells (c, r) = (floor(u), floor(v)) of every point of the closed segment
    (u0, v0)-(u1, v1), exactly (Fractions): the points where it crosses a grid line, its
    ends, and one point inside each stretch between them (a stretch lies in one cell)."""
    import math
    from fractions import Fraction

    a = (Fraction(u0), Fraction(v0))
    d = (Fraction(u1) - a[0], Fraction(v1) - a[1])
    ts = {Fraction(0), Fraction(1)}
    for axis in (0, 1):
        if d[axis]:
            lo, hi = sorted((a[axis], a[axis] + d[axis]))
            ts |= {(k - a[axis]) / d[axis] for k in range(math.ceil(lo), math.floor(hi) + 1)}
    ts = sorted(ts)
    ts += [(p + q) / 2 for p, q in zip(ts, ts[1:])]
    return {(a[0] + t * d[0], a[1] + t * d[1]) for t in ts}


def cells_crossed(u0, v0, u1, v1, rows, cols):
    """(rows * cols,) bool: the cells holding a point of any segment, the grid's far edges
    counted in its last column and row (as tt3d.freespace says)."""
    import math

    out = np.zeros((rows, cols), bool)
    for k in range(len(u0)):
        for u, v in segment_cells(u0[k], v0[k], u1[k], v1[k]):
            if 0 <= u <= cols and 0 <= v <= rows:
                out[min(math.floor(v), rows - 1), min(math.floor(u), cols - 1)] = True
    return out.ravel()


def free_cells(points, traversable, origin, up, clearance, uv, rows, cols, cell, reach):
    """(free, holes), (rows, cols) bool: the cells free by ray and those a hole vetoed,
    before a cell's own points win, from the definition, beam by beam and cell by cell
    (tt3d.freespace.free_cells):

    - each traversable return x frees every cell that holds a point o + t (x - o) of its
      beam within ``clearance`` of x's height along up and within ``reach`` of x across up
      (on the ground plane), and claims ground in that cell at
      x's height less tan(10 degrees) x the distance from the cell's centre to x;
    - a return y (any) more than tan(10 degrees) x cell below the highest claim of its own
      cell vetoes every cell holding a point of its beam that runs below that claim (the
      whole beam where the beam rises toward y)."""
    import math

    rise = math.tan(math.radians(10.0))
    rows, cols = int(rows), int(cols)  # plain ints: Fractions compare with them exactly
    free = np.zeros((rows, cols), bool)
    claim = np.full((rows, cols), -np.inf)

    def cells_of(a, b):
        out = set()
        for u, v in segment_cells(*a, *b):
            if 0 <= u <= cols and 0 <= v <= rows:
                out.add((min(math.floor(v), rows - 1), min(math.floor(u), cols - 1)))
        return out

    for x, ok in zip(points, traversable):
        if not ok:
            continue
        h = abs((x - origin) @ up)
        t0 = 0.0 if h <= clearance else 1.0 - clearance / h
        flat = np.linalg.norm((x - origin) - ((x - origin) @ up) * up)
        t0 = max(t0, 1.0 - reach / flat)
        end = np.array(uv(x[None]))[:, 0]
        for r, c in cells_of(np.array(uv((origin + t0 * (x - origin))[None]))[:, 0], end):
            free[r, c] = True
            far = math.hypot(c + 0.5 - end[0], r + 0.5 - end[1]) * cell
            claim[r, c] = max(claim[r, c], x @ up - rise * far)
    veto = np.zeros((rows, cols), bool)
    for y in points:
        u, v = (float(a[0]) for a in uv(y[None]))
        if not (0 <= u <= cols and 0 <= v <= rows):
            continue
        below = claim[min(math.floor(v), rows - 1), min(math.floor(u), cols - 1)] - y @ up
        if not below > rise * cell:
            continue
        h = (y - origin) @ up
        t1 = 0.0 if h > 0 or -h <= below else 1.0 - below / -h
        for r, c in cells_of(np.array(uv((origin + t1 * (y - origin))[None]))[:, 0],
                             (u, v)):
            veto[r, c] = True
    return free & ~veto, free & veto


def free_by_ray(xyz, score, threshold, origin, up, clearance, corner, right, forward, cell,
                rows, cols, reach=1.0):
    """(rows, cols) bool: the map cells free by ray (``free_cells`` of the scored returns),
    unless the cell holds a scored point (points win)."""
    held = np.zeros((rows, cols), bool)

    def uv(p):
        d = p - corner
        return d @ right / cell, -(d @ forward) / cell

    scored = np.isfinite(score)
    for x in xyz[scored]:
        u, v = uv(x)
        held[min(int(v), rows - 1), min(int(u), cols - 1)] = True
    free, _ = free_cells(xyz[scored], score[scored] <= threshold, origin, up, clearance, uv,
                         rows, cols, cell, reach)
    return free & ~held


def near_tall(pts, up, e1, e2, cell, step, step_limit, reach=0.3, fewest=3):
    """Per point: do at least ``fewest`` points whose ``step`` exceeds ``step_limit`` lie in
    cells whose centres are within ``reach`` metres of its own cell's (terrain.near_tall's
    definition), by a loop over every pair of points."""
    u, v = pts @ e1, pts @ e2
    iu = np.floor((u - u.min()) / cell).astype(int)
    iv = np.floor((v - v.min()) / cell).astype(int)
    tall = step > step_limit
    out = np.zeros(len(pts), bool)
    for p in range(len(pts)):
        d = cell * np.hypot(iu - iu[p], iv - iv[p])
        out[p] = int((tall & (d <= reach * (1 + 1e-12))).sum()) >= fewest
    return out
