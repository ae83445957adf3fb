"""tt3d: terrain traversability of 3D point clouds, point by point.

>>> import numpy as np, tt3d
>>> xy = np.random.default_rng(0).uniform(-2, 2, (2000, 2))
>>> result = tt3d.score(np.c_[xy, np.zeros(len(xy))])   # a flat floor, seen from above
>>> int((result.label == 1).sum())                       # no obstacle on it
0

The public names below are imported on first use (``import tt3d`` loads no numerics).
The library never prints or exits; :mod:`tt3d.cli` alone turns errors into messages.
"""

__version__ = "0.1.0"

#: public name -> the module that defines it
_PUBLIC = {
    "read": "tt3d.api", "score": "tt3d.api", "write": "tt3d.api",
    "top_down_map": "tt3d.api", "as_cloud": "tt3d.api",
    "process_frame": "tt3d.frame", "FrameProducts": "tt3d.frame",
    "score_tiled": "tt3d.tiles.score", "run_tiles": "tt3d.tiles.run",
    "TilesConfig": "tt3d.tiles.run",
    "Cloud": "tt3d.cloud", "ScoreResult": "tt3d.engine.score",
    "TopDownMap": "tt3d.maps",
    "ScoreParams": "tt3d.params", "MapOptions": "tt3d.params",
    "ReadOptions": "tt3d.io.options", "ToFCleaning": "tt3d.tof",
    "TT3DError": "tt3d.errors", "InputError": "tt3d.errors", "OutputError": "tt3d.errors",
    "ParameterError": "tt3d.errors", "GeometryError": "tt3d.errors",
}

__all__ = ["__version__", *_PUBLIC]


def __getattr__(name: str):
    if name in _PUBLIC:
        import importlib

        value = getattr(importlib.import_module(_PUBLIC[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'tt3d' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_PUBLIC))
