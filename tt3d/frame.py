"""One frame, the one pipeline: a cloud in, everything tt3d makes of it out.

``process_frame`` is pure (no files): it scores the cloud and draws its map.
``plan_outputs`` checks every path a frame will write before any work, and
``write_products`` is the one writer of a frame's files. ``tt3d score`` and every batch
worker (local or Dask) run these three, so both share one error policy:

- a bad parameter (including a map cell too fine for the cloud's extent) raises
  ParameterError before anything is written;
- a cloud with no ground to draw (fewer than 3 valid points, all collinear) gives no map,
  and ``FrameProducts.map_skipped`` says why;
- a cloud too large for the memory budget raises InputError before scoring.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from tt3d.cloud import Cloud, in_world_frame, where_valid
from tt3d.errors import GeometryError, ParameterError
from tt3d.params import MapOptions, ScoreParams


@dataclass(frozen=True, kw_only=True)
class FrameProducts:
    """What one frame gives.

    cloud : the cloud scored (unchanged).
    result : ``tt3d.engine.score.ScoreResult``, arrays of the cloud's shape.
    topdown : ``tt3d.maps.TopDownMap``, or None (no map asked for, or none could be drawn).
    map_skipped : why a map that was asked for was not drawn; None otherwise.
    seconds : wall seconds per stage (score stages, ``map``). Stages may overlap (on two
        engine threads or more the ground fit runs beside the support), so they need not
        add up to ``compute_s``.
    compute_s : wall seconds of the score and the map together.
    """

    cloud: Cloud
    result: object
    topdown: object | None = None
    map_skipped: str | None = None
    seconds: dict = field(default_factory=dict)
    compute_s: float = 0.0

    def record(self) -> dict:
        """The frame's summary, JSON-ready: counts, threshold, radii, map and parameters."""
        r = self.result
        if self.topdown is not None:
            t = self.topdown
            source = t.label_source()
            map_info = {"shape": list(t.score.shape), "cell_m": t.cell,
                        "up": t.frame.up.tolist(), "up_from": t.frame.method,
                        "free_by_ray": int((source == 2).sum()),
                        "holes_by_ray": int((source == 3).sum()),
                        "left_out": t.left_out}
        else:
            map_info = None if self.map_skipped is None else {"skipped": self.map_skipped}
        p = r.params
        return {
            "points": self.cloud.size, "shape": list(self.cloud.shape),
            "valid_points": int(r.valid.sum()), "scored_points": int((r.label >= 0).sum()),
            "scales": list(r.scales) if p.radii is None and r.scales else None,
            "radii": [float(v) for v in r.radii], "method": p.method, "normals": p.normals,
            "threshold": _num(r.threshold), "obstacle_fraction": _num(r.obstacle_fraction),
            "map": map_info, "params": r.params_record(),
        }


def process_frame(cloud: Cloud, score: ScoreParams = ScoreParams(),
                  map: MapOptions | None = None, *, max_memory: int | None = None,
                  name: str | None = None) -> FrameProducts:
    """Score ``cloud`` and, if ``map`` is given, draw its top-down map; no I/O.

    max_memory : bytes the score may need (estimated from the point count); None = what
        the machine has free. name : how errors name the frame (default ``cloud.source``).
    """
    from tt3d.arrays import cloud_of
    from tt3d.engine.score import score_cloud

    if not isinstance(score, ScoreParams):
        raise ParameterError("score", f"must be a tt3d.ScoreParams, got {type(score).__name__}")
    if map is not None and not isinstance(map, MapOptions):
        raise ParameterError("map", f"must be a tt3d.MapOptions or None, got "
                                    f"{type(map).__name__}")
    score = score.validate()
    if map is not None:
        map.validate()
    cloud = cloud_of(cloud, name=name or getattr(cloud, "source", "cloud"),
                     method=score.method, max_memory=max_memory)
    started = time.perf_counter()
    result = score_cloud(cloud, score)
    seconds = dict(result.timings)
    topdown = skipped = None
    if map is not None:
        t0 = time.perf_counter()
        try:
            topdown = draw_map(cloud, result, map)
        except GeometryError as e:  # no ground in the points (too few, collinear)
            skipped = str(e)
        seconds["map"] = time.perf_counter() - t0
    return FrameProducts(cloud=cloud, result=result, topdown=topdown, map_skipped=skipped,
                         seconds=seconds, compute_s=time.perf_counter() - started)


def draw_map(cloud: Cloud, result, options: MapOptions):
    """The top-down map (``tt3d.maps.TopDownMap``) of a scored cloud, in the score's up
    unless ``options.up`` says otherwise, with free space from rays where the cloud is seen
    from its sensor (``sensor_rays``). GeometryError when the points hold no ground."""
    from tt3d.maps import map_up, top_down_map

    given = None if options.up is None else np.asarray(options.up, np.float64)
    world = in_world_frame(cloud)
    if world and given is None:  # drawn gravity-aligned, in the file's own x, y
        up, up_from = None, ""
    else:
        up, up_from = map_up(given, result)
    from dataclasses import replace

    rays = sensor_rays(cloud, result) if options.free_space == "rays" else None
    topdown = top_down_map(cloud.xyz, result.score, below_clearance(result), cloud.origin,
                           result.threshold, options.cell, up, up_from, world, cloud.crs, rays,
                           options.extent)
    if topdown.left_out:
        logging.getLogger("tt3d").warning(
            "%s: the map leaves out %d points beyond the bulk of the points (%.3g %%, "
            "strays; --map-extent all keeps them, --map-extent M covers M metres around the "
            "sensor)", cloud.source, topdown.left_out,
            100.0 * topdown.left_out / max(1, int(result.valid.sum())))
    return replace(topdown, map_server_frame=options.map_server_frame)


def below_clearance(result) -> np.ndarray:
    """The points (shape S, bool) a map decides its cells from: the scored cloud's valid
    points less those overhead (part ``overhead``: more than the robot's clearance above the
    local ground; the robot passes under them)."""
    overhead = result.parts.get("overhead")
    return result.valid if overhead is None else result.valid & ~(overhead == 1)


def sensor_rays(cloud: Cloud, result):
    """The cloud's beams (``tt3d.freespace.Rays``: its sensor position, the step limit as
    clearance, the step's ground reach, 1 m, and its ground slope), or None where its
    points were not seen from its origin: a world or georeferenced frame, or points whose
    mean lies farther than ``GEO_OFFSET`` (10 km) from the origin (a projected survey
    stored without a coordinate system; the score's up rule says the same)."""
    from tt3d.engine.terrain import REACH
    from tt3d.engine.whole import ground_rise, sensor_position
    from tt3d.freespace import Rays

    if in_world_frame(cloud):
        return None
    pts = where_valid(cloud.xyz, result.valid)
    sensor = sensor_position(cloud.origin, pts.mean(axis=0), False) if len(pts) else None
    if sensor is None:
        return None
    return Rays(sensor, float(result.params.step_limit), REACH, ground_rise())


@dataclass(frozen=True)
class FramePaths:
    """Where a frame's files go: the scored cloud (format from the suffix, or ``fmt``)
    and the map (its suffix picks the product, ``tt3d.io.mapfiles.MAP_PRODUCTS``: ``x.png``
    with its grid ``x.npy`` and sidecar ``x.json``, ``x.yaml`` + ``x.pgm``, ``x.tif``,
    ``x.npz``).
    Either may be None (not written). ``compress``: a PCD cloud as binary_compressed."""

    cloud: Path | None = None
    map: Path | None = None
    fmt: str | None = None
    compress: bool = False

    def all(self) -> list[Path]:
        """Every file these paths stand for, map grid and sidecar included."""
        from tt3d.io.mapfiles import map_paths

        out = [] if self.cloud is None else [Path(self.cloud)]
        return out + ([] if self.map is None else list(map_paths(self.map)))


def plan_outputs(paths: FramePaths, force: bool, inputs=()) -> None:
    """Fail before any work if a frame's outputs cannot all be written: a format no
    writer has, a map suffix no product has, two outputs on one file, an output that is an
    input, an existing file without ``force``, a folder that does not exist."""
    from tt3d import io
    from tt3d.io.plan import check_plan

    if paths.cloud is not None:
        io.check_compress(paths.cloud, io.format_of(paths.cloud, io.WRITERS, paths.fmt),
                          paths.compress)
    check_plan(paths.all(), inputs, force)


def write_products(products: FrameProducts, paths: FramePaths, force: bool = False
                   ) -> list[str]:
    """Write the scored cloud and the map (each atomically: temporary file, then rename);
    return the paths written. A map that was not drawn writes nothing."""
    from tt3d import io
    from tt3d.io import mapfiles

    written = []
    if paths.cloud is not None:
        io.save(paths.cloud, products.cloud, products.result, paths.fmt, force,
                paths.compress)
        written.append(str(paths.cloud))
    if paths.map is not None and products.topdown is not None:
        written += [str(p) for p in mapfiles.write_map(paths.map, products.topdown, force)]
    return written


def _num(x) -> float | None:
    return None if x is None or not np.isfinite(x) else float(x)
