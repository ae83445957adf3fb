"""Simulated survey tiles at any scale: airborne-lidar-like points over rolling terrain with
buildings and rocks, and their ground truth (issue 14: benchmarks and tests with no download).

Everything is a function of world coordinates and the seed, never of the tiling: the terrain
height is a sum of seeded sinusoids, and the obstacles of each 50 m block of the world are
drawn from a generator seeded by (seed, block), so a building across a tile border is the same
building in both tiles, and any tiling of a region gives the same terrain. The points of a
tile are drawn from a generator seeded by (seed, tile), uniformly over the tile at
``density`` points per square metre.

World frame: x east, y north, z up (metres, relative to ``SurveySpec.offset``, which the
writer adds: UTM 32N eastings and northings by default).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: side of the world blocks that own obstacles, metres
BLOCK_M = 50.0
GROUND, BUILDING, ROCK = 0, 1, 2
#: LAS classifications written for them (ASPRS: 2 ground, 6 building; 64 a user class)
LAS_CLASS = {GROUND: 2, BUILDING: 6, ROCK: 64}


@dataclass(frozen=True, kw_only=True)
class SurveySpec:
    """seed : everything random follows from it. tile_m : tile side, metres.
    density : points per square metre. buildings, rocks : per 50 m block (on average).
    relief_m : amplitude of the rolling terrain, metres. noise_m : height noise, 1 sigma.
    offset : (3,) metres added on writing (easting, northing, height). crs : EPSG code."""

    seed: int = 0
    tile_m: float = 100.0
    density: float = 10.0
    buildings: float = 1.0
    rocks: float = 6.0
    relief_m: float = 3.0
    noise_m: float = 0.03
    offset: tuple = (500000.0, 5400000.0, 100.0)
    crs: str = "EPSG:32632"

    def points_per_tile(self) -> int:
        return int(round(self.density * self.tile_m * self.tile_m))


def terrain(spec: SurveySpec, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Ground height (m) at world ``x``, ``y`` (arrays of one shape): four seeded waves of
    120-400 m wavelength, slopes under about 10 degrees."""
    rng = np.random.default_rng([spec.seed, 7])
    z = np.zeros(np.broadcast(x, y).shape)
    for _ in range(4):
        length = rng.uniform(120.0, 400.0)
        angle, phase = rng.uniform(0, 2 * np.pi, 2)
        k = 2 * np.pi / length
        z += 0.25 * spec.relief_m * np.sin(k * (np.cos(angle) * x + np.sin(angle) * y) + phase)
    return z


@dataclass(frozen=True)
class Obstacles:
    """Boxes (buildings) and domes (rocks) in world coordinates: centre (K, 2), half sizes
    (K, 2) for boxes or radius (K,) for domes, height (K,) above the ground, kind (K,)."""

    centre: np.ndarray
    half: np.ndarray
    height: np.ndarray
    kind: np.ndarray


def block_obstacles(spec: SurveySpec, bi: int, bj: int) -> Obstacles:
    """The obstacles of world block (bi, bj) (x in [bi, bi + 1) * 50 m, same for y)."""
    rng = np.random.default_rng([spec.seed, 11, bi + 2**31, bj + 2**31])
    nb = rng.poisson(spec.buildings)
    nr = rng.poisson(spec.rocks)
    lo = np.array([bi, bj], float) * BLOCK_M
    centre = np.concatenate([lo + rng.uniform(8, BLOCK_M - 8, (nb, 2)),
                             lo + rng.uniform(0, BLOCK_M, (nr, 2))])
    half = np.concatenate([rng.uniform(3.0, 8.0, (nb, 2)),
                           np.repeat(rng.uniform(0.4, 1.2, (nr, 1)), 2, axis=1)])
    height = np.concatenate([rng.uniform(3.0, 9.0, nb), rng.uniform(0.4, 1.2, nr)])
    kind = np.r_[np.full(nb, BUILDING), np.full(nr, ROCK)].astype(np.int8)
    return Obstacles(centre, half, height, kind)


def obstacles_near(spec: SurveySpec, x0: float, y0: float, x1: float, y1: float) -> Obstacles:
    """Every obstacle that may reach into [x0, x1) x [y0, y1) (from this or a next block)."""
    parts = [block_obstacles(spec, bi, bj)
             for bi in range(int(np.floor(x0 / BLOCK_M)) - 1, int(np.floor(x1 / BLOCK_M)) + 1)
             for bj in range(int(np.floor(y0 / BLOCK_M)) - 1, int(np.floor(y1 / BLOCK_M)) + 1)]
    return Obstacles(*(np.concatenate([getattr(p, f) for p in parts])
                       for f in ("centre", "half", "height", "kind")))


def tile(spec: SurveySpec, i: int, j: int) -> tuple[np.ndarray, np.ndarray]:
    """Tile (i, j) (x in [i, i + 1) * tile_m, y likewise): (N, 3) float64 world points and
    (N,) int8 kind (GROUND, BUILDING, ROCK) of what each point lies on."""
    n = spec.points_per_tile()
    rng = np.random.default_rng([spec.seed, 13, i + 2**31, j + 2**31])
    x0, y0 = i * spec.tile_m, j * spec.tile_m
    x = x0 + rng.uniform(0, spec.tile_m, n)
    y = y0 + rng.uniform(0, spec.tile_m, n)
    z = terrain(spec, x, y) + rng.normal(0, spec.noise_m, n)
    kind = np.full(n, GROUND, np.int8)
    obs = obstacles_near(spec, x0, y0, x0 + spec.tile_m, y0 + spec.tile_m)
    for (cx, cy), (hx, hy), h, k in zip(obs.centre, obs.half, obs.height, obs.kind):
        near = (np.abs(x - cx) < hx) & (np.abs(y - cy) < hy)
        if not near.any():
            continue
        if k == BUILDING:  # a flat roof on the terrain at its centre
            top = terrain(spec, np.array(cx), np.array(cy)) + h
            z[near] = top + rng.normal(0, spec.noise_m, int(near.sum()))
            kind[near] = BUILDING
        else:  # a dome
            d2 = ((x[near] - cx) ** 2 + (y[near] - cy) ** 2) / (hx * hx)
            inside = d2 < 1
            idx = np.flatnonzero(near)[inside]
            z[idx] += h * np.sqrt(1 - d2[inside])
            kind[idx] = np.where(h * np.sqrt(1 - d2[inside]) > 0.15, ROCK, kind[idx])
    return np.c_[x, y, z], kind
