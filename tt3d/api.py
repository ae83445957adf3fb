"""The public Python API: read a cloud, score it, draw its map, write the results.

Everything here is also reachable as ``tt3d.<name>`` (imported on first use). The CLI is
a thin layer over the same functions; docs/api.md shows them at work.
"""

from __future__ import annotations

from dataclasses import fields, replace
from pathlib import Path

import numpy as np

from tt3d.cloud import Cloud
from tt3d.errors import OutputError, ParameterError
from tt3d.io.options import ReadOptions
from tt3d.params import MapOptions, ScoreParams
from tt3d.tof import ToFCleaning

_CLEANING = {f.name for f in fields(ToFCleaning)}
_READ = {f.name for f in fields(ReadOptions)} - {"cleaning"}


def as_cloud(points, origin=None) -> Cloud:
    """A ``Cloud`` from a Cloud (returned as it is) or an array of points.

    Parameters
    ----------
    points : Cloud or array_like, (N, 3) or (H, W, 3), metres
        Rows of x, y, z; NaN rows are invalid points. (H, W, 3) is an organized frame.
    origin : array_like (3,), optional
        The sensor's position in the points' frame (default 0, 0, 0). Only for arrays.

    Raises
    ------
    ParameterError
        Not real numbers of one of those shapes, a coordinate beyond 1e9 m, an origin that
        is not three finite numbers.
    """
    from tt3d.arrays import cloud_of

    return cloud_of(points, origin)


def _score_params(params: ScoreParams | None, kw: dict) -> ScoreParams:
    """``params`` (default ``ScoreParams()``) with the fields ``kw`` replaced, validated;
    ParameterError for anything else (a dict, an unknown field, a value of the wrong
    type)."""
    if params is not None and not isinstance(params, ScoreParams):
        raise ParameterError("params", f"must be a tt3d.ScoreParams (or give its fields as "
                                       f"keywords), got {type(params).__name__}")
    params = params or ScoreParams()
    unknown = set(kw) - {f.name for f in fields(ScoreParams)}
    if unknown:
        raise ParameterError(f"unknown score parameters {sorted(unknown)}; known: "
                             f"{sorted(f.name for f in fields(ScoreParams))}")
    return replace(params, **kw).validate()


def read(path, fmt: str | None = None, options: ReadOptions | None = None, **kw) -> Cloud:
    """Read a point cloud (any format of ``tt3d formats``).

    Parameters
    ----------
    path : str or Path
        The file (a ROS bag topic as ``"run.bag:/points"``).
    fmt : str, optional
        The format, when the suffix does not say it ("pcd", "npz", ...).
    options : ReadOptions, optional
        All read options at once; or give them as keywords: ``camera``, ``shape``,
        ``depth``, ``columns``, ``topic``, ``index`` and the ToF cleaning's
        ``min_amplitude``, ``use_flags``, ``max_range``, ``flying``.

    Returns
    -------
    Cloud
        ``xyz`` (N, 3) or (H, W, 3) float64 metres, ``fields``, ``origin``, ``meta``.

    Raises
    ------
    InputError
        The file cannot be read; the message names it and the problem.
    ParameterError
        An option is out of range or of no use for this format.
    """
    from tt3d import io

    return io.load(path, fmt, _read_options(options, kw))


def _read_options(options: ReadOptions | None, kw: dict) -> ReadOptions:
    if options is not None and not isinstance(options, ReadOptions):
        raise ParameterError("options", f"must be a tt3d.ReadOptions (or give its fields as "
                                        f"keywords), got {type(options).__name__}")
    unknown = set(kw) - _READ - _CLEANING
    if unknown:
        raise ParameterError(f"unknown read options {sorted(unknown)}; known: "
                             f"{sorted(_READ | _CLEANING)}")
    opts = options or ReadOptions()
    cleaning = {k: v for k, v in kw.items() if k in _CLEANING}
    if cleaning:
        opts = replace(opts, cleaning=replace(opts.cleaning, **cleaning).validate())
    if "shape" in kw and kw["shape"] is not None:
        kw = kw | {"shape": tuple(int(v) for v in kw["shape"])}
    return replace(opts, **{k: v for k, v in kw.items() if k in _READ})


def score(points, params: ScoreParams | None = None, *, origin=None, **kw):
    """Score every point: high score = obstacle.

    Parameters
    ----------
    points : Cloud or array_like, (N, 3) or (H, W, 3), metres
        The cloud; NaN rows are invalid (scored NaN, label -1).
    params : ScoreParams, optional
        The score's parameters (default: method "terrain"); or give fields of
        ``ScoreParams`` as keywords (``method="paper"``, ``slope_limit=25``, ``threads=1``).
    origin : array_like (3,), optional
        The sensor position, for arrays (a Cloud carries its own).

    Returns
    -------
    ScoreResult
        ``score`` and ``label`` (1 obstacle, 0 traversable, -1 invalid or unknown) of the
        cloud's shape, ``threshold``, ``normals``, ``parts`` (terrain: slope_deg, step_m,
        support_m), ``up``; ``tau`` for method "paper".

    Raises
    ------
    ParameterError
        A parameter out of its range or of the wrong type, points that are not (N, 3) or
        (H, W, 3) real numbers within 1e9 m; the message names it.
    InputError
        The points' score would need more memory than is free (checked on the full shape
        before anything of that size is allocated).
    """
    from tt3d.arrays import cloud_of
    from tt3d.engine.score import score_cloud

    params = _score_params(params, kw)
    return score_cloud(cloud_of(points, origin, method=params.method), params)


def top_down_map(points, result, *, cell: float | None = None, up=None,
                 free_space: str = "rays"):
    """The scored cloud as a top-down grid: each cell the highest score of its points.

    Parameters
    ----------
    points : Cloud or array_like
        The cloud that was scored (the same shape as ``result.score``).
    result : ScoreResult
        ``tt3d.score``'s result.
    cell : float, optional
        Cell side in metres; default: fitted to the data (``tt3d.maps.auto_cell``).
    up : array_like (3,), optional
        The map's up; default: the score's (method terrain), else the dominant plane.
    free_space : {"rays", "points"}
        "rays": a cell a beam crossed low on its way to a traversable return is free, for a
        cloud seen from its sensor (``points``' origin; not a georeferenced frame);
        "points": only the cells holding points are known (``tt3d.freespace``).

    Returns
    -------
    TopDownMap
        ``score`` (rows, cols) max score (NaN: no point), ``label`` (1, 0, -1 unknown),
        ``count``, ``cell``, ``corner``, ``frame`` (up, forward, right), ``layers``
        (``known_by``: 1 by the cell's points, 2 free by ray, 3 a hole by ray, 0 unknown),
        ``sidecar()``.

    Raises
    ------
    ParameterError
        A cell that is not positive, or so fine the grid would exceed 25 million cells.
    GeometryError
        The points hold no ground to draw (fewer than 3 valid, all on one line).
    """
    from tt3d.frame import draw_map

    cloud = as_cloud(points)
    _check_result(result, cloud)
    try:
        up = None if up is None else tuple(map(float, up))
    except (TypeError, ValueError):
        raise ParameterError("up", f"must be three numbers, got {up!r}") from None
    options = MapOptions(cell=cell, up=up, free_space=free_space)
    return draw_map(cloud, result, options.validate())


def write(path, cloud, result=None, *, fmt: str | None = None, force: bool = False) -> Path:
    """Write a cloud, scored (``result`` given) or plain, atomically (temporary file, then
    rename). The format comes from the suffix (.ply .pcd .npz .npy .las) or ``fmt``.

    Parameters
    ----------
    path : str or Path
        Where to write; an existing file is refused unless ``force``.
    cloud : Cloud or array_like
        The points.
    result : ScoreResult, optional
        ``tt3d.score``'s result for ``cloud``: score, label, normals and parts are written
        as per-point fields (docs/formats.md).

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    OutputError
        The file exists (without ``force``), is the file ``cloud`` was read from, is a
        folder, block device or socket, its folder is missing, or the format is unknown
        (a character device or FIFO is written into, never replaced).
    ParameterError
        ``result`` is not a ScoreResult of this cloud.
    """
    from tt3d import io
    from tt3d.io.plan import check_plan

    cloud = as_cloud(cloud)
    path = Path(path)
    if result is not None:
        _check_result(result, cloud)
    if not path.parent.is_dir():
        raise OutputError(path, f"its folder {str(path.parent)!r} does not exist")
    source = Path(cloud.source)  # the file the cloud was read from is never replaced
    check_plan([path], [source] if source.is_file() else [], force)
    if result is None:  # io.save and io.save_cloud check the format first
        io.save_cloud(path, cloud, fmt, force)
    else:
        io.save(path, cloud, result, fmt, force)
    return path


def _check_result(result, cloud: Cloud) -> None:
    """ParameterError unless ``result`` is a ScoreResult of a cloud of ``cloud``'s shape."""
    from tt3d.engine.score import ScoreResult

    if not isinstance(result, ScoreResult):
        raise ParameterError("result", f"must be tt3d.score's ScoreResult, got "
                                       f"{type(result).__name__}")
    if np.shape(result.score) != cloud.shape:
        raise ParameterError("result", f"is of a cloud of shape {np.shape(result.score)}, "
                                       f"the points are {cloud.shape}")
