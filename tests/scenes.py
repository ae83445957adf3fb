"""Small synthetic clouds with known geometry, for tests."""

import numpy as np


def rough_ground(n, size=2.0, rough=0.01, seed=0):
    """(n, 3) points on z = gentle undulation + noise over a size x size square."""
    rng = np.random.default_rng(seed)
    xy = rng.uniform(-size / 2, size / 2, (n, 2))
    z = 0.05 * np.sin(1.3 * xy[:, 0]) * np.cos(0.7 * xy[:, 1]) + rough * rng.normal(size=n)
    return np.c_[xy, z]


def box_on_ground(n_ground=400, n_box=200, size=2.0, box=0.5, seed=0):
    """Ground points plus the top and four faces of a box of side ``box`` at the centre.

    Returns (points (N, 3), is_box (N,) bool).
    """
    rng = np.random.default_rng(seed)
    g = rough_ground(n_ground, size, 0.003, seed)
    g = g[(np.abs(g[:, 0]) > box / 2) | (np.abs(g[:, 1]) > box / 2)]
    h = box / 2
    faces = []
    per = n_box // 5
    u = rng.uniform(-h, h, (per, 2))
    faces.append(np.c_[u, np.full(per, box)])  # top
    for axis in (0, 1):
        for sign in (-1, 1):
            u = rng.uniform(-h, h, per)
            z = rng.uniform(0, box, per)
            f = np.zeros((per, 3))
            f[:, axis] = sign * h
            f[:, 1 - axis] = u
            f[:, 2] = z
            faces.append(f)
    b = np.concatenate(faces) + rng.normal(0, 0.002, (5 * per, 3))
    pts = np.concatenate([g, b])
    return pts, np.r_[np.zeros(len(g), bool), np.ones(len(b), bool)]


def ditch(n, seed, hidden_floor=False, depth=0.4):
    """Flat ground 4 m x 4 m with a ditch 0.5 m wide across x = 0 (``depth`` deep); with
    ``hidden_floor`` the floor and the lower part of the near wall are not seen (a sensor
    at x < 0 looking over the rim): only the far wall's upper 0.25 m and the two banks.
    Returns (N, 3) points."""
    rng = np.random.default_rng(seed)
    xy = rng.uniform(-2, 2, (n, 2))
    inside = np.abs(xy[:, 0]) < 0.25
    z = np.where(inside, -depth, 0.0) + 0.003 * rng.normal(size=n)
    ground = np.c_[xy, z][~(inside & hidden_floor)]
    wall = np.c_[np.full(n // 4, 0.25), rng.uniform(-2, 2, n // 4),
                 -rng.uniform(0.0, 0.25 if hidden_floor else depth, n // 4)]
    return np.concatenate([ground, wall])
