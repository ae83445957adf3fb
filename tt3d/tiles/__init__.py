"""Survey-size clouds: cut into tiles, each scored with a halo of its neighbours' points.

A tile's core points are scored together with every point within ``reach`` (the farthest
the score looks from a point, ``tt3d.tiles.grid.reach``) around the tile; the parameters
that depend on the whole cloud (``tt3d.engine.whole.WholeCloud``) are computed once. Every
core point then has the neighbourhood, and the parameters, of the untiled run: its score is
the untiled run's (docs/cluster.md: measured equal). Modules:

- ``grid``: the reach of each method and the tile lattice;
- ``score``: one tile's job (``score_tile``, run by any worker) and ``score_tiled``, a cloud
  in memory scored tile by tile;
- ``sources``: LAS/LAZ and NPY files read in chunks;
- ``work``: the run's work folder (tile buckets, per-input results, the journal);
- ``run``: the out-of-core run (``tt3d tiles``): index, score (local or Dask), write.
"""
