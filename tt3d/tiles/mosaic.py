"""The map of a whole tile set, gathered input by input: every layer of ``TopDownMap``
(max and mean score, obstacle fraction, count, min and max height, label) on one grid of
the world's x (east) and y (north), its lines on whole multiples of the cell."""

from __future__ import annotations

import math

import numpy as np

from tt3d.errors import ParameterError
from tt3d.maps import MAX_CELLS, WORLD, GroundFrame, TopDownMap


def mosaic_grid(lo, hi, cell: float) -> tuple[float, float, int, int]:
    """(west, north, rows, cols) of a mosaic of ``cell`` metres over the box ``lo``..``hi``
    ((3,) metres), its lines on whole multiples of the cell; ParameterError naming
    ``map_cell`` unless it is at most ``MAX_CELLS`` cells (counted in floats: a 5e-324 m
    cell or inputs 4e8 m apart are refused, not overflowed)."""
    if not (isinstance(cell, (int, float)) and math.isfinite(cell) and cell > 0):
        raise ParameterError("map_cell", f"must be positive metres, got {cell}")
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        west = np.floor(np.float64(lo[0]) / cell) * cell
        north = np.ceil(np.float64(hi[1]) / cell) * cell
        cols = np.floor((hi[0] - west) / cell) + 1
        rows = np.floor((north - lo[1]) / cell) + 1
        cells = cols * rows
    if not (math.isfinite(cells) and cells <= MAX_CELLS):
        raise ParameterError("map_cell", f"{cell:g} m over the inputs' {hi[0] - lo[0]:.6g} x "
                                         f"{hi[1] - lo[1]:.6g} m gives a map of about "
                                         f"{cols:.3g} x {rows:.3g} cells (over {MAX_CELLS}); "
                                         "use a larger cell")
    return float(west), float(north), int(rows), int(cols)


class Mosaic:
    """Cells of ``cell`` metres over the box ``lo``..``hi`` ((3,) metres); ``add`` the scored
    points of each input, then ``topdown``. Memory: 44 bytes a cell."""

    def __init__(self, lo: np.ndarray, hi: np.ndarray, cell: float, crs: str | None):
        self.west, self.north, self.rows, self.cols = mosaic_grid(lo, hi, cell)
        self.cell, self.crs = float(cell), crs
        n = self.rows * self.cols
        self.high_score = np.full(n, -np.inf)
        self.total = np.zeros(n)
        self.scored = np.zeros(n, np.int64)
        self.obstacles = np.zeros(n, np.int64)
        self.count = np.zeros(n, np.int64)
        self.low = np.full(n, np.inf)
        self.high = np.full(n, -np.inf)

    def add(self, xyz: np.ndarray, score: np.ndarray, threshold: float) -> None:
        """(K, 3) valid points and their (K,) scores (NaN unscored)."""
        c = np.minimum(((xyz[:, 0] - self.west) / self.cell).astype(np.int64), self.cols - 1)
        r = np.minimum(((self.north - xyz[:, 1]) / self.cell).astype(np.int64), self.rows - 1)
        flat = r * self.cols + c  # each update is O(points), not O(cells): one input at
        np.add.at(self.count, flat, 1)  # a time into a mosaic of millions of cells
        np.minimum.at(self.low, flat, xyz[:, 2])
        np.maximum.at(self.high, flat, xyz[:, 2])
        ok = np.isfinite(score)
        cells, s = flat[ok], score[ok]
        np.maximum.at(self.high_score, cells, s)
        np.add.at(self.total, cells, s)
        np.add.at(self.scored, cells, 1)
        np.add.at(self.obstacles, cells, (s > threshold).astype(np.int64))

    def topdown(self, threshold: float) -> TopDownMap:
        shape = (self.rows, self.cols)
        with np.errstate(invalid="ignore", divide="ignore"):
            mean = self.total / self.scored
            fraction = self.obstacles / self.scored

        def known(a):
            return np.where(np.isfinite(a), a, np.nan).reshape(shape)

        score = known(self.high_score)
        label = np.full(shape, -1, np.int8)
        seen = np.isfinite(score)
        label[seen] = (score[seen] > threshold).astype(np.int8)
        low = known(self.low)
        bottom = np.nanmin(low) if np.isfinite(low).any() else 0.0
        corner = np.array([self.west, self.north, bottom])
        x, y, z = np.eye(3)
        layers = {"mean_score": mean.reshape(shape), "obstacle_fraction": fraction.reshape(
            shape), "min_height": low, "max_height": known(self.high),
            "known_by": seen.astype(np.int8)}  # survey tiles: no free space by ray
        return TopDownMap(score, label, self.count.reshape(shape), corner, self.cell,
                          GroundFrame(z, y, x, WORLD), float(threshold), layers, self.crs)
