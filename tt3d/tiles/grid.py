"""How far the score looks, and the lattice of tiles on the ground plane."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from tt3d.engine import support, terrain
from tt3d.errors import ParameterError
from tt3d.params import ScoreParams

#: relative and absolute slack on a halo (float rounding of coordinates never drops a point)
_SLACK = (1e-9, 1e-6)


def check_positive(name: str, value) -> None:
    """ParameterError naming ``name`` unless ``value`` is a positive finite number of
    metres (a real number: not a string, not a bool)."""
    if not (isinstance(value, (int, float)) and not isinstance(value, bool)
            and math.isfinite(value) and value > 0):
        raise ParameterError(name, f"must be positive metres, got {value!r}")


def check_tile_fits(side: float, halo: float) -> None:
    """ParameterError naming tile_m when a tile of ``side`` metres is narrower than its
    ``halo``: a halo reaches the 8 neighbour tiles, no farther."""
    if side < halo:
        raise ParameterError("tile_m", f"{side:g} m is less than the halo ({halo:.3g} m): "
                                       "use larger tiles")


def reach(params: ScoreParams, size: int, support_top: float | None = None,
          up: np.ndarray | None = None) -> float:
    """Metres: every point that can change a point's score lies within this distance of it
    along both tile axes (``tile_axes(up)``), for a cloud of ``size`` points.

    terrain: the widest support's reach, or twice the step envelope's reach plus two
    cells' diagonals. A support's points lie within 2 cube edges (2 x ``support.EDGE`` x
    the ladder's top ``support_top``, the whole cloud's; default ``max_support_radius``) of
    the point along each world axis, so within that times the axis's L1 norm along a tile
    axis (1 for the x and y of an up along z, at most sqrt 3). A point's
    cell looks ``REACH`` for its envelope and for the rims of a hollow, each rim cell one
    cell around it, each cell's lowest height ``REACH`` farther for a lone low, and a
    cell's points lie within half a diagonal of its centre.
    The bare earth is the whole cloud's, looked up by a tile, not computed from its halo.
    paper: a point's ball of the coarse radius, whose points each take their normal from a
    ball of that radius (twice the radius); slope and don: the point's own balls. Base
    normals from k nearest neighbours have no bounded reach: a tiled run needs
    ``normal_radius`` with them.
    """
    p = params.validate()
    if p.method == "terrain":
        top = p.max_support_radius if support_top is None else support_top
        l1 = max(float(np.abs(axis).sum()) for axis in tile_axes(up))
        far = max(2.0 * support.EDGE * top * l1,
                  2.0 * terrain.REACH + 2.0 * terrain.CELL * math.sqrt(2.0))
    else:
        fine, coarse = p.radii_for(size)
        if p.method in ("slope", "don"):
            far = coarse
        elif p.normals == "scale" and p.method == "paper":
            far = 2.0 * coarse
        elif p.normal_radius is None:
            raise ParameterError("normal_radius", "a tiled run needs a bounded neighbourhood: "
                                 "with base normals (--normals base, method unevenness) give "
                                 "--normal-radius (k nearest neighbours can be any distance "
                                 "away)")
        else:
            far = (coarse if p.method == "paper" else fine) + p.normal_radius
    return far * (1 + _SLACK[0]) + _SLACK[1]


def tile_axes(up: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """The two ground axes (3,) tiles are cut along: those of the step envelope (method
    terrain, ``up`` known), else x and y (balls are 3D: any two axes serve)."""
    if up is None:
        return np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])
    return terrain.ground_axes(up)


@dataclass(frozen=True)
class TileGrid:
    """Square tiles of ``side`` metres on the ground axes ``axes`` ((3,), (3,)) from
    ``corner`` (2,) (ground coordinates of the cloud's centred points), with ``halo`` metres
    of neighbours' points around each."""

    axes: tuple
    corner: np.ndarray
    side: float
    halo: float

    def __post_init__(self):
        check_positive("tile_m", self.side)
        check_positive("halo_m", self.halo)
        check_tile_fits(self.side, self.halo)

    def ground(self, centred: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(K,), (K,) ground coordinates of (K, 3) centred points."""
        return (terrain.along(centred, self.axes[0]), terrain.along(centred, self.axes[1]))

    def keys(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """(K, 2) int64 tile index of ground coordinates ``a``, ``b`` (K,)."""
        return np.c_[np.floor((a - self.corner[0]) / self.side),
                     np.floor((b - self.corner[1]) / self.side)].astype(np.int64)

    def assign(self, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray,
                                                              np.ndarray]:
        """Every (tile, point) pair of ground coordinates ``a``, ``b`` (K,): each point is
        core in its own tile and halo in each neighbour tile whose grown box holds it.
        Returns keys (P, 2) int64, rows (P,) into the K points, core (P,) bool: the core
        pairs first (rows 0..K-1), then the halo pairs neighbour by neighbour."""
        own = self.keys(a, b)
        keys, rows, core = [own], [np.arange(len(a))], [np.ones(len(a), bool)]
        for offset, mask in self._halo_masks(a, b, own):
            keys.append(own[mask] + np.asarray(offset))
            rows.append(np.flatnonzero(mask))
            core.append(np.zeros(len(rows[-1]), bool))
        return np.concatenate(keys), np.concatenate(rows), np.concatenate(core)

    def _halo_masks(self, a: np.ndarray, b: np.ndarray, own: np.ndarray) -> list:
        """For each of the 8 neighbour offsets, (offset, mask): points of tiles ``own``
        ((K, 2)) that lie in the halo of the tile at ``own + offset``."""
        fa = (a - self.corner[0]) / self.side - own[:, 0]  # 0..1 inside the own tile
        fb = (b - self.corner[1]) / self.side - own[:, 1]
        h = self.halo / self.side
        lo_a, hi_a, lo_b, hi_b = fa <= h, fa >= 1 - h, fb <= h, fb >= 1 - h
        side = {-1: (lo_a, lo_b), 1: (hi_a, hi_b)}
        out = []
        for da in (-1, 0, 1):
            for db in (-1, 0, 1):
                if da == db == 0:
                    continue
                m = np.ones(len(a), bool)
                if da:
                    m &= side[da][0]
                if db:
                    m &= side[db][1]
                if m.any():
                    out.append(((da, db), m))
        return out


def grouped(keys: np.ndarray) -> list[tuple[tuple, np.ndarray]]:
    """(key, positions) for each distinct row of ``keys`` (P, 2), in key order; positions
    keep their order within a key (a stable sort)."""
    if not len(keys):
        return []
    order = np.lexsort((keys[:, 1], keys[:, 0]))
    sorted_keys = keys[order]
    starts = np.flatnonzero(np.r_[True, np.any(sorted_keys[1:] != sorted_keys[:-1], axis=1)])
    ends = np.r_[starts[1:], len(order)]
    return [((int(sorted_keys[s, 0]), int(sorted_keys[s, 1])), order[s:e])
            for s, e in zip(starts, ends)]


def lattice(whole, params: ScoreParams, centred: np.ndarray, side: float,
            halo: float | None = None) -> TileGrid:
    """The tile lattice of the cloud ``whole`` (its ``WholeCloud``) from the smallest ground
    coordinates of (K, 3) centred points (the cloud's, or its box's corners), ``halo``
    (default ``reach``) around each tile."""
    axes = tile_axes(whole.up)
    a, b = (terrain.along(centred, axes[0]), terrain.along(centred, axes[1]))
    corner = np.array([a.min(), b.min()]) if len(a) else np.zeros(2)
    return TileGrid(axes, corner, float(side),
                    reach(params, whole.size, whole.support_top, whole.up) if halo is None
                    else float(halo))
