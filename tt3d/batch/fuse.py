"""One world-frame top-down map of a whole sequence (``tt3d batch --fuse``).

Each frame's scored points go to world coordinates through its pose (p_world = R p + t);
the world x-y plane (world +z is up) is cut into cells of ``cell`` metres anchored at the
world origin, cell (i, j) = (floor(x / cell), floor(y / cell)). A frame contributes, per
cell it sees, the max score of its points there, and, for a frame seen from its sensor, the
cells free by ray (``tt3d.freespace``: a beam crossed them low on its way to traversable
ground; score -inf, no point there). The fused map holds per cell: the max score over
frames (NaN where no frame had a point there), how many frames saw it, how many of those
called it an obstacle (their max above their threshold) and the last frame (highest index)
that saw it. Every one of these is
independent of the order frames finish in, so any worker count, and kill + resume, give the
same map.

The label (the PNG) follows ``rule``: ``majority`` (default: obstacle where more than half
of the frames that saw the cell called it one) or ``max`` (obstacle where any frame did; one
noisy or flying pixel in one frame is then enough, and over a long sequence they add up).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace

import numpy as np

from tt3d.errors import ParameterError
from tt3d.maps import MAX_CELLS

NPY_FIELDS = [("score", "<f4"), ("count", "<u4"), ("obstacle_count", "<u4"),
              ("last_frame", "<i8"), ("last_time", "<f8"), ("hole_count", "<u4")]
RULES = ("majority", "max")


def frame_cells(xyz: np.ndarray, score: np.ndarray, pose: np.ndarray, cell: float,
                threshold: float = np.nan, rays=None):
    """(K, 2) int32 world cells the frame saw and (K,) float32 max score each: the cells of
    its scored points, and, with ``rays`` (``tt3d.freespace.Rays`` in the sensor frame),
    the cells free by ray (a beam to a return at most ``threshold`` crossed them low, no
    scored point of the frame lies there), whose score is -inf, and the cells a hole
    vetoed (``tt3d.freespace.free_cells``; no scored point there), whose score is NaN.

    xyz : S + (3,) metres, sensor frame. score : S, NaN where unscored. pose : (4, 4).
    """
    s = score.reshape(-1)
    keep = np.isfinite(s)
    p = xyz.reshape(-1, 3)[keep]
    world = p @ pose[:3, :3].T + pose[:3, 3]
    ij = np.floor(world[:, :2] / cell)
    if len(ij) and np.abs(ij).max() >= 2 ** 31 - 1:
        raise ParameterError("fuse_cell", f"{cell:g} m: the world coordinates are too far "
                             "from the origin for the cell index")
    ij = ij.astype(np.int64)
    cells, inverse = np.unique(ij, axis=0, return_inverse=True)
    best = np.full(len(cells), -np.inf)
    np.maximum.at(best, inverse.reshape(-1), s[keep])
    if rays is not None and len(cells):
        in_world = replace(rays, origin=pose[:3, :3] @ rays.origin + pose[:3, 3])
        free, holes = _free_cells(world, s[keep] <= threshold, in_world, cell, cells)
        cells = np.concatenate([cells, free, holes])
        best = np.concatenate([best, np.full(len(free), -np.inf), np.full(len(holes), np.nan)])
    return cells.astype(np.int32), best.astype(np.float32)


def _free_cells(returns: np.ndarray, traversable: np.ndarray, rays, cell: float,
                held: np.ndarray):
    """(free, holes), (F, 2) and (H, 2) int64 world cells (i, j) free by ray and vetoed by
    a hole (``tt3d.freespace.free_cells``), from the beams of ``rays`` (its origin in the
    world frame) to the (M, 3) scored ``returns`` (world frame, +z up), less ``held`` (the
    cells of the frame's scored points). The window: the cells the free stretches span.
    """
    from tt3d.freespace import free_cells, stretch_starts

    up = np.array([0.0, 0.0, 1.0])
    ground = returns[traversable]
    if not len(ground):
        return np.zeros((0, 2), np.int64), np.zeros((0, 2), np.int64)
    start = stretch_starts(ground, rays, up)
    both = np.concatenate([start[:, :2], ground[:, :2]]) / cell
    i0, j0 = np.floor(both.min(axis=0)).astype(np.int64)
    cols, rows = (np.floor(both.max(axis=0)).astype(np.int64) - (i0, j0) + 1)
    if rows * cols > MAX_CELLS:
        raise ParameterError("fuse_cell", f"{cell:g} m: one frame's free space would span "
                             f"{rows} x {cols} cells; use a larger fuse_cell")
    def uv(p):
        return p[:, 0] / cell - i0, p[:, 1] / cell - j0

    inside = (held[:, 0] >= i0) & (held[:, 0] < i0 + cols) & (held[:, 1] >= j0) & \
        (held[:, 1] < j0 + rows)
    out = []
    for grid in free_cells(returns, traversable, rays, up, uv, rows, cols, cell):
        grid = grid.reshape(rows, cols)
        grid[held[inside, 1] - j0, held[inside, 0] - i0] = False
        r, c = np.nonzero(grid)
        out.append(np.stack([c + i0, r + j0], axis=1))
    return tuple(out)


#: the map products a fused world map is written as (``--fuse-map``)
FUSED_MAPS = (".png", ".yaml")


@dataclass(frozen=True)
class FusedMap:
    """score : (rows, cols) float32 max score, NaN where no frame saw the cell.
    count : (rows, cols) frames that saw the cell; obstacle_count : of those, how many called
    it an obstacle. last_frame : (rows, cols) int64, -1 never.
    last_time : (rows, cols) float64 seconds of that frame, NaN unknown.
    i0, j1 : world cell index of column 0 and of row 0 (rows run toward -y: north up).
    hole_count : (rows, cols) frames that saw the cell as a hole (``tt3d.freespace``): a
        cell no frame had a point in stays unknown if any frame saw a hole there.
    """

    score: np.ndarray
    count: np.ndarray
    obstacle_count: np.ndarray
    last_frame: np.ndarray
    last_time: np.ndarray
    i0: int
    j1: int
    cell: float
    threshold: float
    frames: int
    rule: str = "majority"
    hole_count: np.ndarray | None = None

    @property
    def label(self) -> np.ndarray:
        lab = np.full(self.score.shape, -1, np.int8)
        known = self.count > 0
        if self.hole_count is not None:  # free by ray only, yet a hole in some frame
            known &= ~(np.isnan(self.score) & (self.hole_count > 0))
        if self.rule == "max":
            lab[known] = (self.obstacle_count[known] > 0).astype(np.int8)
        else:
            lab[known] = (2 * self.obstacle_count[known] > self.count[known]).astype(np.int8)
        return lab

    def npy(self) -> np.ndarray:
        """The grid as one structured array: score, count, obstacle_count, last_frame,
        last_time, hole_count."""
        out = np.empty(self.score.shape, NPY_FIELDS)
        out["score"], out["count"] = self.score, self.count
        out["obstacle_count"] = self.obstacle_count
        out["last_frame"], out["last_time"] = self.last_frame, self.last_time
        out["hole_count"] = 0 if self.hole_count is None else self.hole_count
        return out

    @property
    def west_north(self) -> tuple[float, float]:
        """World x of the grid's left edge and y of its top edge, metres (the poses' frame)."""
        return self.i0 * self.cell, (self.j1 + 1) * self.cell

    def caption(self) -> str:
        rows, cols = self.score.shape
        return (f"world map of {self.frames} frames ({self.rule}); cell {self.cell:g} m, "
                f"{rows} x {cols}; top = +y")

    def sidecar(self) -> dict:
        rows, cols = self.score.shape
        return {
            "kind": "fused world map", "shape": [rows, cols], "cell_m": self.cell,
            "frames": self.frames,
            "corner": [self.i0 * self.cell, (self.j1 + 1) * self.cell, 0.0],
            "col_axis": [1.0, 0.0, 0.0], "row_axis": [0.0, -1.0, 0.0], "up": [0.0, 0.0, 1.0],
            "cell_center": "corner + (col + 0.5) * cell * col_axis + (row + 0.5) * cell * "
                           "row_axis (world frame of the poses)",
            "fields": {"score": "max score over frames; NaN where no frame had a point "
                                "there (unknown, or free by ray where count > 0)",
                       "count": "frames that saw the cell",
                       "obstacle_count": "of those, frames whose max there was above their "
                                         "threshold",
                       "last_frame": "highest frame index that saw it (-1: none)",
                       "last_time": "that frame's timestamp, s (NaN unknown)",
                       "hole_count": "frames that saw a hole there (a beam passed below "
                                     "the ground its free beams claimed)"},
            "threshold": self.threshold, "rule": self.rule,
            "label_rule": ("obstacle where obstacle_count > count / 2" if self.rule ==
                           "majority" else "obstacle where obstacle_count > 0") +
                          ", unknown where count = 0, or where score is NaN (free by ray "
                          "only) and hole_count > 0",
        }


def fuse_results(f, rule: str = "majority") -> FusedMap | None:
    """The fused map of every ok frame with fuse data in an open results file; None if
    no frame has any. Two streaming passes: bounds, then the cells."""
    from tt3d.batch.results import config_of

    frames = [g for g in f["results"].values()
              if g.attrs["status"] == "ok" and "fuse" in g]
    if not frames:
        return None
    lo, hi = np.full(2, np.iinfo(np.int64).max), np.full(2, np.iinfo(np.int64).min)
    for g in frames:
        c = g["fuse/cells"][()]
        if len(c):
            lo, hi = np.minimum(lo, c.min(axis=0)), np.maximum(hi, c.max(axis=0))
    if lo[0] > hi[0]:
        return None
    cols, rows = int(hi[0] - lo[0] + 1), int(hi[1] - lo[1] + 1)
    cell = float(config_of(f)["fuse"]["cell"])
    if rows * cols > MAX_CELLS:
        raise ParameterError(f"the fused map would be {rows} x {cols} cells (over "
                             f"{MAX_CELLS}); use a larger fuse_cell than {cell:g} m",
                             params=("fuse_cell",))
    best = np.full(rows * cols, -np.inf)
    count = np.zeros(rows * cols, np.uint32)
    votes = np.zeros(rows * cols, np.uint32)
    holes = np.zeros(rows * cols, np.uint32)
    last = np.full(rows * cols, -1, np.int64)
    thresholds = []
    stamps = np.full(int(f.attrs["frames"]), np.nan)
    for g in frames:
        c, s = g["fuse/cells"][()].astype(np.int64), g["fuse/score"][()]
        flat = (hi[1] - c[:, 1]) * cols + (c[:, 0] - lo[0])
        hole = np.isnan(s)  # cells the frame saw as a hole: counted apart
        holes[flat[hole]] += 1
        flat, s = flat[~hole], s[~hole]
        np.maximum.at(best, flat, s)
        count[flat] += 1  # a frame lists each cell once
        votes[flat] += s > g.attrs["threshold"]
        np.maximum.at(last, flat, int(g.attrs["index"]))
        thresholds.append(float(g.attrs["threshold"]))
        stamps[int(g.attrs["index"])] = float(g.attrs["timestamp"])
    last_time = np.where(last >= 0, stamps[np.maximum(last, 0)], np.nan)
    best[np.isinf(best)] = np.nan
    shape = (rows, cols)
    threshold = float(np.nanmedian(thresholds)) if np.isfinite(thresholds).any() else np.nan
    return FusedMap(best.reshape(shape).astype(np.float32), count.reshape(shape),
                    votes.reshape(shape), last.reshape(shape), last_time.reshape(shape),
                    int(lo[0]), int(hi[1]), cell, threshold, len(frames), rule,
                    holes.reshape(shape))


def fuse_record(fused: FusedMap) -> dict:
    known = np.isfinite(fused.score)
    return {"frames": fused.frames, "shape": list(fused.score.shape), "cell_m": fused.cell,
            "cells_seen": int(known.sum()), "rule": fused.rule,
            "cells_free_by_ray": int(((fused.count > 0) & ~known).sum()),
            "obstacle_cells": int((fused.label == 1).sum()),
            "threshold": fused.threshold, "sidecar": json.loads(json.dumps(fused.sidecar()))}
