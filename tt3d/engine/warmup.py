"""The second half of a first run's compiling, in a helper process.

numba compiles a kernel on its first call, one kernel at a time (a global compiler lock),
and caches the machine code on disk. A first run after an install compiles about 12 s of
kernels of the default score; the score needs them in the order of its stages: the ground
plane, the bare earth, the support, then the normals and slopes and the step envelope.
While the scoring process compiles the first stages, ``python -m tt3d.engine.warmup``
compiles the later ones on the second core, by running those stages on a tiny cloud of the
same types, and then the top-down map's beam kernels (``tt3d.freespace``), which a command
that draws a map needs next; the scoring process then loads them from numba's cache when
it gets there (``tt3d.engine.compiled.start_warmup``). It never waits for the helper: a
kernel the helper has not cached yet when the score reaches it is compiled by the score
itself, as before, so the results cannot depend on the helper. tests/test_warmup.py checks
that the helper compiles the very signatures the default score and its map use.
"""

from __future__ import annotations

import numpy as np


def compile_later_stages() -> None:
    """Run the default score's bare earth, normals and slopes and step envelope on a
    64-point cloud, compiling (and caching) their kernels for the types the score passes."""
    from tt3d.engine import terrain
    from tt3d.engine.bare import BareEarth, BareGrid, lowest
    from tt3d.engine.support import Support
    from tt3d.engine.whole import ground_rise

    pts = np.ascontiguousarray(np.random.default_rng(0).uniform(-1.0, 1.0, (64, 3)))
    up = np.array([0.0, 0.0, 1.0])
    grid = BareGrid.of(pts.min(axis=0), pts.max(axis=0), up, len(pts))
    BareEarth.of(grid, lowest(grid, pts), ground_rise())
    m = len(pts)
    flat = Support(np.tile([1.0, 0.0, 0.0, 1.0, 0.0, 0.01], (m, 1)), np.full(m, 20.0),
                   np.full(m, 0.15))
    terrain.normals_and_slope(pts, flat, flat, up)
    env = terrain.ground_envelope(pts, up, terrain.CELL, terrain.REACH, ground_rise(),
                                  np.array([-1.0, -1.0]), np.array([0.0, 0.0, 1.5]))
    terrain.near_tall(env, env.step, 0.2, terrain.CELL)


def compile_map_kernels() -> None:
    """Draw free space by ray on a 4 x 4 grid (``tt3d.freespace.free_cells`` and
    ``cells_crossed``, as the top-down map calls them), compiling and caching the beam
    kernels for the types the map passes."""
    from tt3d.freespace import Rays, cells_crossed, free_cells

    returns = np.array([[1.0, 1.0, -0.5], [2.0, 2.5, -0.5], [3.0, 1.5, 0.4]])
    rays = Rays(origin=np.array([0.5, 0.5, 1.0]), clearance=0.3)

    def uv(p):
        return p[:, 0].copy(), p[:, 1].copy()

    free_cells(returns, np.array([True, True, False]), rays, np.array([0.0, 0.0, 1.0]), uv,
               4, 4, 1.0)
    cells_crossed(np.array([0.5]), np.array([0.5]), np.array([2.5]), np.array([1.5]), 4, 4)


if __name__ == "__main__":
    compile_later_stages()
    compile_map_kernels()
