"""One tile's score (``score_tile``: any worker, local or on a cluster, runs it), and a
cloud in memory scored tile by tile (``score_tiled``)."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from tt3d.cloud import Cloud
from tt3d.engine.classify import classify
from tt3d.engine.score import ScoreResult, score_cloud
from tt3d.engine.whole import WholeCloud
from tt3d.params import ScoreParams
from tt3d.tiles.grid import TileGrid, reach, tile_axes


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
    """{key: (core indices, halo indices)} of (K, 3) centred points on ``grid``: each point
    is core in its own tile and halo in every neighbour tile whose grown box holds it."""
    a, b = grid.ground(centred)
    own = grid.keys(a, b)
    targets, index, is_core = [own], [np.arange(len(a))], [np.ones(len(a), bool)]
    for offset, mask in grid.halo_keys(a, b, own):
        targets.append(own[mask] + np.asarray(offset))
        index.append(np.flatnonzero(mask))
        is_core.append(np.zeros(int(mask.sum()), bool))
    targets, index, is_core = (np.concatenate(x) for x in (targets, index, is_core))
    order = np.lexsort((index, ~is_core, targets[:, 1], targets[:, 0]))
    targets, index, is_core = targets[order], index[order], is_core[order]
    starts = np.flatnonzero(np.r_[True, np.any(targets[1:] != targets[:-1], axis=1)])
    out = {}
    for s, e in zip(starts, np.r_[starts[1:], len(targets)]):
        core = index[s:e][is_core[s:e]]
        if len(core):  # a tile of halo points only scores nothing
            out[tuple(int(v) for v in targets[s])] = (core, index[s:e][~is_core[s:e]])
    return out


def plan_grid(whole: WholeCloud, params: ScoreParams, centred: np.ndarray, side: float,
              halo: float | None = None) -> TileGrid:
    """The tile lattice of a cloud's (K, 3) centred valid points: from the smallest ground
    coordinates, ``halo`` (default ``reach``) around each tile."""
    axes = tile_axes(whole.up)
    a, b = (centred @ axes[0], centred @ axes[1])
    corner = np.array([a.min(), b.min()]) if len(a) else np.zeros(2)
    return TileGrid(axes, corner, float(side), reach(params, whole.size) if halo is None
                    else float(halo))


def score_tiled(cloud: Cloud, params: ScoreParams = ScoreParams(), *, tile_m: float,
                halo_m: float | None = None, progress=None) -> ScoreResult:
    """Score ``cloud`` tile by tile (``tile_m`` metres a side, ``halo_m`` default ``reach``):
    the same ScoreResult as ``score_cloud`` (docs/cluster.md: how equal), with the tiles'
    count and points in ``timings`` (``tiles``, ``tile_points``)."""
    params = params.validate()
    cloud = Cloud.of(cloud)
    valid = cloud.valid
    pts = cloud.xyz[valid]
    whole = WholeCloud.of(pts, cloud.origin, cloud.size, params)
    grid = plan_grid(whole, params, pts - whole.centre, tile_m, halo_m)
    m = len(pts)
    flat_score, flat_normals = np.full(m, np.nan), np.full((m, 3), np.nan)
    n_tau = 2 if params.method == "paper" else 0
    flat_tau = np.full((n_tau, m, 3), np.nan)
    flat_parts: dict = {}
    members = tile_members(grid, pts - whole.centre)
    seen = 0
    for key, (core, halo) in members.items():
        idx = np.r_[core, halo]
        r = score_tile(TileJob(key, pts[idx], len(core), cloud.origin, params, whole))
        flat_score[core], flat_normals[core], flat_tau[:, core] = r.score, r.normals, r.tau
        for k, v in r.parts.items():
            flat_parts.setdefault(k, np.full(m, np.nan))[core] = v
        seen += len(idx)
        if progress is not None:
            progress(key)
    threshold, flat_label = classify(flat_score, params.threshold, params.auto_mads)

    def full(a, fill=np.nan):
        if a.ndim == 3:  # tau: (T, M, 3)
            out = np.full(a.shape[:1] + cloud.shape + a.shape[2:], fill, a.dtype)
            out[:, valid] = a
            return out
        out = np.full(cloud.shape + a.shape[1:], fill, a.dtype)
        out[valid] = a
        return out

    scales = () if params.method == "terrain" else tuple(params.scales)
    if params.method == "terrain" and not flat_parts:
        flat_parts = {k: np.full(m, np.nan) for k in ("slope_deg", "step_m", "support_m")}
    return ScoreResult(full(flat_score), full(flat_label, -1), full(flat_normals),
                       full(flat_tau), scales, params.radii_for(whole.size), threshold,
                       valid, params, {"tiles": len(members), "tile_points": seen},
                       {k: full(v) for k, v in flat_parts.items()}, whole.up, whole.up_from)
