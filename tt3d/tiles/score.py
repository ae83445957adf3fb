"""One tile's score (``score_tile``: any worker, local or on a cluster, runs it), and a
cloud in memory scored tile by tile (``score_tiled``)."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from tt3d.cloud import Cloud, in_world_frame, where_valid
from tt3d.engine.classify import classify
from tt3d.engine.score import ScoreResult, assemble, score_cloud
from tt3d.engine.whole import WholeCloud
from tt3d.errors import ParameterError
from tt3d.params import ScoreParams
from tt3d.tiles.grid import TileGrid, check_positive, grouped, lattice
from tt3d.tiles.outputs import PARTS


@dataclass(frozen=True)
class TileJob:
    """key : (2,) the tile's index. points : (K, 3) float64 metres, the tile's core points
    first, then its halo. core : how many are core. origin : (3,) the sensor origin of the
    whole cloud. params, whole : the score's parameters and the whole cloud's."""

    key: tuple
    points: np.ndarray
    core: int
    origin: np.ndarray
    params: ScoreParams
    whole: WholeCloud

    def run(self) -> TileScore:
        return score_tile(self)


@dataclass(frozen=True)
class TileScore:
    """The core points' results, in the job's order: score (C,) float64, normals (C, 3),
    tau (T, C, 3) (method paper: T = 2), parts by name (C,) (method terrain), seconds."""

    key: tuple
    score: np.ndarray
    normals: np.ndarray
    tau: np.ndarray
    parts: dict = field(default_factory=dict)
    seconds: float = 0.0
    points: int = 0


def score_tile(job: TileJob) -> TileScore:
    """Score the tile's core and halo points with the whole cloud's parameters; keep the
    core's results."""
    t0 = time.perf_counter()
    c = job.core
    r = score_cloud(Cloud.from_xyz(job.points, origin=job.origin), job.params, job.whole)
    return TileScore(job.key, r.score[:c], r.normals[:c], r.tau[:, :c],
                     {k: v[:c] for k, v in r.parts.items()}, time.perf_counter() - t0,
                     len(job.points))


def tile_members(grid: TileGrid, centred: np.ndarray) -> dict:
    """{key: (core indices, halo indices)} of (K, 3) centred points on ``grid``
    (``TileGrid.assign``); tiles of halo points only score nothing and are left out."""
    keys, rows, core = grid.assign(*grid.ground(centred))
    halos = {key: np.sort(rows[~core][pos]) for key, pos in grouped(keys[~core])}
    return {key: (rows[core][pos], halos.get(key, rows[:0]))
            for key, pos in grouped(keys[core])}


def score_tiled(cloud: Cloud, params: ScoreParams = ScoreParams(), *, tile_m: float,
                halo_m: float | None = None, progress=None) -> ScoreResult:
    """Score ``cloud`` tile by tile (``tile_m`` metres a side, ``halo_m`` default ``reach``):
    the same ScoreResult as ``score_cloud`` (docs/cluster.md: how equal), with the tiles'
    count and points in ``timings`` (``tiles``, ``tile_points``)."""
    from tt3d.arrays import cloud_of

    if not isinstance(params, ScoreParams):
        raise ParameterError("params", f"must be a tt3d.ScoreParams, got "
                                       f"{type(params).__name__}")
    check_positive("tile_m", tile_m)
    if halo_m is not None:
        check_positive("halo_m", halo_m)
    params = params.validate()
    cloud = cloud_of(cloud, name="cloud", method=params.method)
    valid = cloud.valid
    pts = where_valid(cloud.xyz, valid)
    whole = WholeCloud.of(pts, cloud.origin, cloud.size, params, in_world_frame(cloud))
    grid = lattice(whole, params, pts - whole.centre, tile_m, halo_m)
    m = len(pts)
    flat_score, flat_normals = np.full(m, np.nan), np.full((m, 3), np.nan)
    n_tau = 2 if params.method == "paper" else 0
    flat_tau = np.full((n_tau, m, 3), np.nan)
    flat_parts: dict = {}
    members = tile_members(grid, pts - whole.centre)
    seen = 0
    for key, (core, halo) in members.items():
        idx = np.r_[core, halo]
        r = score_tile(TileJob(key, pts[idx], len(core), cloud.origin, params,
                               whole.for_points(pts[idx] - whole.centre)))
        flat_score[core], flat_normals[core], flat_tau[:, core] = r.score, r.normals, r.tau
        for k, v in r.parts.items():
            flat_parts.setdefault(k, np.full(m, np.nan))[core] = v
        seen += r.points
        if progress is not None:
            progress(key)
    threshold, _ = classify(flat_score, params.threshold, params.auto_mads)
    if params.method == "terrain" and not flat_parts:
        flat_parts = {k: np.full(m, np.nan) for k in PARTS}
    return assemble(valid, params, whole, threshold, flat_score, flat_normals, flat_tau,
                    flat_parts, {"tiles": len(members), "tile_points": seen})
