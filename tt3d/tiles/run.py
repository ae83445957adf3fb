"""``tt3d tiles``: a survey-size cloud (one file or many) scored tile by tile, out of core.

Passes, each bounded in memory by a chunk or a tile, never by the cloud:

1. **stats**: every input read in chunks for the box, count and mean (and a sample for the
   up direction when it must be estimated): the whole cloud's parameters (``WholeCloud``);
2. **index**: every input read again, each point appended to its tile's bucket and to the
   halo bucket of each neighbour tile within reach (the work folder, ``tiles.work``);
3. **score**: each tile (core + halo) scored in this process, a local process pool, or on a
   Dask cluster (``scheduler``); the client alone writes the results, and journals each
   tile once its results are on disk (a killed run resumes where it stopped);
4. **write**: each input written once with its points' results (its own format and layout,
   the LAS header kept), and the map mosaic of all of them.

Memory: pass 4 holds one input at a time (an input tile, as survey tiles are), passes 1-3 a
chunk or a tile; the mosaic 44 bytes a cell.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from tt3d.arrays import magnitude_problem
from tt3d.engine.bare import BareEarth, BareGrid, box_corners, lowest
from tt3d.engine.classify import auto_threshold
from tt3d.engine.whole import (
    CloudStats,
    WholeCloud,
    given_up,
    ground_rise,
    support_top,
    typical_spacing,
)
from tt3d.errors import InputError, OutputError, ParameterError
from tt3d.params import ScoreParams
from tt3d.tiles.grid import TileGrid, check_positive, check_tile_fits, grouped, lattice, reach
from tt3d.tiles.score import TileJob
from tt3d.tiles.sources import CHUNK, Source, open_source
from tt3d.tiles.work import NAME, RECORD, WorkFolder, result_dtype

SAMPLE = 200_000  # points gathered to estimate up, when it must be estimated
_PARTS = ("slope_deg", "step_m", "support_m")


@dataclass(frozen=True, kw_only=True)
class TilesConfig:
    """inputs : files (LAS/LAZ, NPY, any tt3d format). out_dir : folder of the outputs
    (``<stem>.tt3d<suffix>`` each) and of the work folder. tile_m : tile side, metres.
    halo_m : metres of neighbours around a tile (default: the score's reach). map_path : the
    mosaic (any map product suffix), or None. map_cell : its cell, metres (None: fitted to
    the first input). to : output suffix (default: a LAS/LAZ input's own, else .ply).
    workers : local processes (0: one per core; 1: this process, every core). scheduler :
    a Dask scheduler address. tile_timeout : seconds a local worker may spend on one tile
    (0: no limit; not in this process, not on Dask)."""

    inputs: tuple
    out_dir: Path
    params: ScoreParams = ScoreParams()
    tile_m: float = 100.0
    halo_m: float | None = None
    map_path: Path | None = None
    map_cell: float | None = None
    to: str | None = None
    workers: int = 0
    scheduler: str | None = None
    resume: bool = False
    force: bool = False
    keep_work: bool = False
    tile_timeout: float = 1800.0
    chunk: int = CHUNK


def output_path(cfg: TilesConfig, src: Source | None) -> Path:
    """``OUT/<stem>.tt3d<suffix>`` of input ``src`` (None: a stand-in name, to check
    ``to`` before any input is opened)."""
    suffix = cfg.to or (src.path.suffix.lower() if src.kind == "las" else ".ply")
    suffix = suffix if suffix.startswith(".") else "." + suffix
    stem = "input" if src is None else src.path.stem
    return Path(cfg.out_dir) / f"{stem}.tt3d{suffix}"


def check_options(cfg: TilesConfig, params: ScoreParams) -> None:
    """ParameterError naming the first option out of range, before any input is read."""
    from tt3d.batch.pools import check_workers

    if not cfg.inputs:
        raise ParameterError("inputs", "give at least one file")
    for name in ("tile_m", "halo_m", "map_cell"):
        if name == "tile_m" or getattr(cfg, name) is not None:
            check_positive(name, getattr(cfg, name))
    if cfg.map_cell is not None and cfg.map_path is None:
        raise ParameterError("map_cell", "is the cell of the mosaic: give map too",
                             params=("map",))
    if not (isinstance(cfg.tile_timeout, (int, float)) and cfg.tile_timeout >= 0
            and math.isfinite(cfg.tile_timeout)):
        raise ParameterError("tile_timeout", f"must be >= 0 s (0 = none), got "
                                             f"{cfg.tile_timeout}")
    if not (isinstance(cfg.workers, int) and cfg.workers >= 0):
        raise ParameterError("workers", f"must be >= 0 (0 = one per core), got {cfg.workers}")
    check_workers(cfg.workers, local=not cfg.scheduler)
    halo = cfg.halo_m
    if halo is None and (params.method == "terrain" or params.radii is not None):
        halo = reach(params, 1)  # these reaches do not depend on the point count
    if halo is not None:
        check_tile_fits(cfg.tile_m, halo)


def plan(cfg: TilesConfig, params: ScoreParams) -> tuple[list[Source], list[Path]]:
    """Check the options, open every input and check every output before any work
    (``check_plan``)."""
    from tt3d import io
    from tt3d.io.mapfiles import map_paths
    from tt3d.io.plan import check_plan

    check_options(cfg, params)
    work_root = (Path(cfg.out_dir) / NAME).resolve()
    for p in map(Path, cfg.inputs):
        if work_root in p.resolve().parents:
            raise InputError(p, f"lies inside the work folder {work_root}, which is removed "
                                "at the end of the run")
    if cfg.to is not None:  # the output format, before any input is opened
        io.format_of(output_path(cfg, None), io.WRITERS)
    maps = [] if cfg.map_path is None else list(map_paths(Path(cfg.map_path)))
    sources = [open_source(Path(p)) for p in cfg.inputs]
    crs = {s.crs for s in sources}
    if len(crs) > 1:
        raise InputError(sources[0].path, "the inputs are in different coordinate systems: "
                                          "one tiled run takes one")
    origins = {s.origin for s in sources}
    if len(origins) > 1:
        raise InputError(sources[0].path, "the inputs state different sensor origins: "
                                          "one tiled run takes one cloud")
    outputs = [output_path(cfg, s) for s in sources]
    for p in outputs:
        io.format_of(p, io.WRITERS)
    # a resumed run may replace what it wrote itself before it stopped; with no work
    # folder to resume there is no such file: every existing output is the user's
    resumable = cfg.resume and (work_root / "run.json").is_file()
    check_plan(outputs + maps, [s.path for s in sources], cfg.force,
               replaceable=outputs + maps if resumable else ())
    return sources, outputs


def fingerprint(cfg: TilesConfig, params: ScoreParams, sources) -> dict:
    rec = params.to_dict()
    rec.pop("threads")
    return {"inputs": [s.fingerprint() for s in sources], "params": rec,
            "tile_m": cfg.tile_m, "halo_m": cfg.halo_m, "chunk": cfg.chunk}


def run_tiles(cfg: TilesConfig, progress=None) -> dict:
    """Run every pass (module doc); return the run's record (counts, seconds, outputs).
    ``progress(stage, done, total)`` is told of each tile and input."""
    params = cfg.params.validate()
    sources, outputs = plan(cfg, params)
    work = WorkFolder(Path(cfg.out_dir) / NAME)
    seconds = {}
    resumed = work.open(fingerprint(cfg, params, sources), cfg.resume)
    ok = False
    try:
        t0 = time.perf_counter()
        indexed_before = work.indexed
        if not indexed_before:
            fit_cell = cfg.map_path is not None and cfg.map_cell is None
            stats, sample, first = gather_stats(sources, params, cfg.chunk, fit_cell)
            if not stats.valid:
                raise InputError(sources[0].path, "the inputs hold no valid point")
            whole = whole_cloud(stats, sample, sources[0].origin, params)
            grid = plan_tiles(stats, whole, params, cfg)
            map_cell = mosaic_cell(cfg, first, stats.lo, stats.hi)
            seconds["stats"] = time.perf_counter() - t0
            t1 = time.perf_counter()
            whole, tiles_of = index_tiles(work, sources, whole, grid, stats, cfg.chunk)
            work.finish_index({"whole": whole.record(), "grid": _grid_record(grid),
                               "lo": stats.lo.tolist(), "hi": stats.hi.tolist(),
                               "map_cell": map_cell,
                               "tiles_of": [sorted(map(list, t)) for t in tiles_of]})
            seconds["index"] = time.perf_counter() - t1
        info = work.index_info()
        if indexed_before:  # a resumed run's --map-cell, against the box its first run found
            mosaic_cell(cfg, None, info["lo"], info["hi"], info.get("map_cell"))
        whole = replace(WholeCloud.from_record(info["whole"]), bare=work.load_bare())
        if whole.up is not None and (whole.corner is None or whole.bare is None):
            raise OutputError(work.root, "--resume: indexed by an older tt3d, whose tiles "
                                         "lack the support grid's corner or the bare earth: "
                                         "remove the folder and run again")
        t2 = time.perf_counter()
        keys, done = work.tile_keys(), work.done()
        dtype = result_dtype(2 if params.method == "paper" else 0,
                             _PARTS if params.method == "terrain" else ())
        todo = [k for k in keys if k not in done]
        scored = score_tiles(work, todo, dtype, whole, params, sources[0].origin, cfg,
                             lambda n: progress and progress("score", len(done) + n,
                                                             len(keys)))
        seconds["score"] = time.perf_counter() - t2
        t3 = time.perf_counter()
        threshold = _threshold(params, work, keys)
        written, counts = write_outputs(cfg, sources, outputs, work, info, whole, params,
                                        threshold, progress)
        seconds["write"] = time.perf_counter() - t3
        ok = True
    finally:  # before the index pass completes there is no work a resume could keep
        work.close(remove=(ok and not cfg.keep_work) or not work.indexed)
    return {"inputs": len(sources), "points": int(sum(s.count for s in sources)),
            "tiles": len(keys), "tiles_scored_now": scored["tiles"],
            "tile_points": scored["points"], "resumed": resumed,
            "halo_m": info["grid"]["halo"], "tile_m": cfg.tile_m,
            "threshold": float(threshold) if np.isfinite(threshold) else None,
            "obstacle_fraction": counts["obstacles"] / counts["scored"] if counts["scored"]
            else None, "whole": whole.record(), "seconds": seconds, "written": written}


# --- pass 1: the whole cloud's parameters ------------------------------------------------
def gather_stats(sources, params: ScoreParams, chunk: int, keep_first: bool = False
                 ) -> tuple[CloudStats, np.ndarray, np.ndarray | None]:
    """The box, count and mean of all inputs; if up must be estimated, every k-th valid
    point (about SAMPLE of them); with ``keep_first``, the valid points of the first input's
    first chunk (what the mosaic's cell is fitted to), else None."""
    stats = CloudStats(cubes=params.method == "terrain")
    need_sample = params.method == "terrain" and params.up is None
    total = sum(s.count for s in sources)
    stride = max(1, total // SAMPLE)
    sample, seen, first_chunk = [], 0, None
    for src in sources:
        read = 0
        for _, xyz in src.chunks(chunk):
            if keep_first and first_chunk is None:
                first_chunk = xyz[np.isfinite(xyz).all(axis=1)]
            problem = magnitude_problem(xyz)
            if problem:  # what io.load refuses, refused before any work
                raise InputError(src.path, problem)
            read += len(xyz)
            stats.add(xyz)
            if need_sample:
                pts = xyz[np.isfinite(xyz).all(axis=1)]
                first = (-seen) % stride
                sample.append(pts[first::stride])
                seen += len(pts)
        if read != src.count:
            raise InputError(src.path, f"header says {src.count} points, data holds {read}")
    return stats, (np.concatenate(sample) if sample else np.zeros((0, 3))), first_chunk


def whole_cloud(stats: CloudStats, sample: np.ndarray, origin, params: ScoreParams
                ) -> WholeCloud:
    """The whole cloud's parameters from its stats (anchor: filled in by the index pass).
    Up: given; +z for a georeferenced cloud (``estimate_up``'s rule on the whole cloud's
    mean); else estimated from the sample (an untiled run fits all points: close, not
    bit-equal)."""
    from tt3d.engine.ground import GEO_OFFSET, estimate_up

    centre = stats.centre
    if params.method != "terrain" or not stats.valid:
        return WholeCloud(centre, stats.size)
    up, up_from = given_up(params)
    origin = np.asarray(origin, np.float64)
    if up is None and np.linalg.norm(stats.mean - origin) > GEO_OFFSET:
        up, up_from = np.array([0.0, 0.0, 1.0]), "+z (georeferenced, sensor position unknown)"
    if up is None:
        up, up_from = estimate_up(sample - centre, origin - centre)
        up_from += f", from {len(sample)} sampled points"
    return WholeCloud(centre, stats.size, up, up_from, None,
                      support_top=support_top(params, typical_spacing(stats.cube_counts)))


def mosaic_cell(cfg: TilesConfig, first: np.ndarray | None, lo, hi,
                fitted: float | None = None) -> float | None:
    """The mosaic's cell (None without ``map_path``): ``map_cell``, else ``fitted``, else
    fitted to ``first`` ((K, 3) valid points: the first input's first chunk;
    ``auto_cell``); ParameterError, before any tile is scored, if the mosaic over the box
    ``lo``..``hi`` would be too large."""
    from tt3d.maps import auto_cell
    from tt3d.tiles.mosaic import mosaic_grid

    if cfg.map_path is None:
        return None
    cell = cfg.map_cell or fitted
    if cell is None and first is not None and len(first):
        cell = auto_cell(first[:, 0], first[:, 1])
    if cell is not None:
        mosaic_grid(lo, hi, cell)
    return cell


def plan_tiles(stats: CloudStats, whole: WholeCloud, params: ScoreParams,
               cfg: TilesConfig) -> TileGrid:
    """The lattice from the box's lowest ground coordinates (its 8 corners projected)."""
    corners = box_corners(stats.lo, stats.hi) - whole.centre
    return lattice(whole, params, corners, cfg.tile_m, cfg.halo_m)


def _grid_record(grid: TileGrid) -> dict:
    return {"axes": [list(map(float, a)) for a in grid.axes], "corner": grid.corner.tolist(),
            "side": grid.side, "halo": grid.halo}


# --- pass 2: buckets -----------------------------------------------------------------------
def index_tiles(work: WorkFolder, sources, whole: WholeCloud, grid: TileGrid,
                stats: CloudStats, chunk: int) -> tuple[WholeCloud, list[set]]:
    """Append every valid point to its tile's core bucket and to the halo bucket of each
    neighbour tile whose grown box holds it; return ``whole`` with the step anchor (the
    smallest ground coordinates of all points, method terrain), the support cells' corner
    (their smallest centred coordinates) and the bare earth (from every cell's lowest
    point, saved in the work folder), and, per input, the tiles that hold its points."""
    work.start_index()
    low = np.full(2, np.inf)
    corner = np.full(3, np.inf)
    terrain = whole.up is not None
    if terrain:
        bare_grid = BareGrid.of(stats.lo - whole.centre, stats.hi - whole.centre, whole.up,
                               stats.valid)
        lowest_height = np.full(bare_grid.shape, np.inf)
    tiles_of = [set() for _ in sources]
    for k, src in enumerate(sources):
        for start, xyz in src.chunks(chunk):
            ok = np.flatnonzero(np.isfinite(xyz).all(axis=1))
            if not len(ok):
                continue
            rec = np.empty(len(ok), RECORD)
            rec["xyz"], rec["src"], rec["idx"] = xyz[ok], k, start + ok
            centred = rec["xyz"] - whole.centre
            a, b = grid.ground(centred)
            low = np.minimum(low, [a.min(), b.min()])
            corner = np.minimum(corner, centred.min(axis=0))
            if terrain:
                lowest(bare_grid, centred, lowest_height, (a, b))  # the tiles' axes are its
            keys, rows, core = grid.assign(a, b)
            for part, sel in (("core", core), ("halo", ~core)):
                for key, pos in grouped(keys[sel]):
                    work.append(key, part, rec[rows[sel][pos]])
                    if part == "core":
                        tiles_of[k].add(key)
    if terrain:
        bare = BareEarth.of(bare_grid, lowest_height, ground_rise())
        work.save_bare(bare)
        whole = replace(whole, anchor=low, corner=corner, bare=bare)
    return whole, tiles_of


# --- pass 3: scores ------------------------------------------------------------------------
def score_tiles(work: WorkFolder, todo, dtype: np.dtype, whole: WholeCloud,
                params: ScoreParams, origin, cfg: TilesConfig, progress) -> dict:
    """Score each tile of ``todo`` (here, in local processes or on Dask); this process
    saves each tile's results (``WorkFolder.save_result``) as they come."""
    pool = _pool(cfg, params)
    params = replace(params, threads=pool.threads)
    pending = {}
    n_done = points = 0
    queue = list(todo)
    try:
        while queue or pending:
            while queue and len(pending) < pool.window:
                key = queue.pop(0)
                rec, core = work.tile_points(key)
                job = TileJob(key, rec["xyz"], core, np.asarray(origin, np.float64), params,
                              whole.for_points(rec["xyz"] - whole.centre))
                pending[pool.submit(job)] = (key, (rec["src"][:core], rec["idx"][:core]))
            for fut in pool.finished(list(pending)):
                key, ids = pending.pop(fut)
                r = pool.result(fut, key)
                _store(work, dtype, ids, r)
                n_done += 1
                points += r.points
                progress(n_done)
    finally:
        pool.close()
    return {"tiles": n_done, "points": points}


def _store(work: WorkFolder, dtype: np.dtype, ids, r) -> None:
    rows = np.empty(len(r.score), dtype)
    rows["src"], rows["idx"] = ids
    rows["score"], rows["normal"] = r.score, r.normals
    if "tau" in dtype.names:
        rows["tau"] = np.moveaxis(r.tau, 0, 1)
    for name in _PARTS:
        if name in dtype.names:
            rows[name] = r.parts[name]
    work.save_result(r.key, rows)


def _pool(cfg: TilesConfig, params: ScoreParams):
    from tt3d.tiles.pools import DaskTiles, InProcess, LocalTiles

    if cfg.scheduler:
        return DaskTiles(cfg.scheduler)
    cores = params.thread_count()
    workers = cfg.workers or cores  # measured: 2 processes of 1 thread score 10^7 points'
    if workers > 1:  # tiles 28 % faster than 1 process of 2 threads (docs/performance.md)
        return LocalTiles(workers, cores, cfg.tile_timeout)
    return InProcess(params.threads)


# --- pass 4: outputs -----------------------------------------------------------------------
def _threshold(params: ScoreParams, work: WorkFolder, keys) -> float:
    """The method's fixed threshold, or the automatic one over every point of every tile
    (what the untiled run computes: one median over the whole cloud; 8 bytes a point)."""
    if params.threshold != "auto":
        return float(params.threshold)
    scores = np.concatenate([work.load_result(k)["score"] for k in keys])
    return auto_threshold(scores, params.auto_mads)


def write_outputs(cfg: TilesConfig, sources, outputs, work: WorkFolder, info: dict,
                  whole: WholeCloud, params: ScoreParams, threshold: float, progress
                  ) -> tuple[list[str], dict]:
    """Each input with its results gathered from its tiles, in its own format and layout;
    then the mosaic. Returns the paths written and the scored and obstacle counts."""
    from functools import lru_cache

    from tt3d import io
    from tt3d.io import mapfiles
    from tt3d.maps import auto_cell
    from tt3d.tiles.mosaic import Mosaic

    tile_rows = lru_cache(maxsize=16)(work.load_result)  # a tile serves up to 4 inputs
    written, mosaic = [], None
    counts = {"scored": 0, "obstacles": 0}
    for k, (src, out) in enumerate(zip(sources, outputs)):
        cloud = io.load(src.path)
        if cloud.size != src.count:
            raise InputError(src.path, f"changed during the run ({src.count} points, now "
                                       f"{cloud.size})")
        result = _gathered(cloud, k, [tuple(t) for t in info["tiles_of"][k]], tile_rows,
                           whole, params, threshold)
        io.save(out, cloud, result, None, True)
        written.append(str(out))
        counts["scored"] += int((result.label >= 0).sum())
        counts["obstacles"] += int((result.label == 1).sum())
        if cfg.map_path is not None:
            valid = cloud.valid.reshape(-1)
            xyz = cloud.xyz.reshape(-1, 3)[valid]
            if mosaic is None:
                cell = cfg.map_cell or info.get("map_cell") or auto_cell(xyz[:, 0], xyz[:, 1])
                mosaic = Mosaic(np.array(info["lo"]), np.array(info["hi"]), cell, src.crs)
            mosaic.add(xyz, result.score.reshape(-1)[valid], threshold)
        if progress:
            progress("write", k + 1, len(sources))
    if mosaic is not None:
        written += [str(p) for p in mapfiles.write_map(Path(cfg.map_path),
                                                       mosaic.topdown(threshold), True)]
    return written, counts


def _gathered(cloud, k: int, keys, tile_rows, whole: WholeCloud, params: ScoreParams,
              threshold: float):
    """Input k's ScoreResult (arrays of the cloud's shape) from the tiles that hold it."""
    from tt3d.engine.score import assemble

    m = int(cloud.valid.sum())
    flat = np.full(cloud.size, -1)  # a flat index's row among the valid points
    flat[cloud.valid.reshape(-1)] = np.arange(m)
    score, normals = np.full(m, np.nan), np.full((m, 3), np.nan)
    tau = np.full((2 if params.method == "paper" else 0, m, 3), np.nan)
    parts = {p: np.full(m, np.nan) for p in _PARTS} if params.method == "terrain" else {}
    for key in keys:
        rows = tile_rows(key)
        rows = rows[rows["src"] == k]
        at = flat[rows["idx"]]
        score[at], normals[at] = rows["score"], rows["normal"]
        if len(tau):
            tau[:, at] = np.moveaxis(rows["tau"], 1, 0)
        for p in parts:
            parts[p][at] = rows[p]
    return assemble(cloud.valid, params, whole, threshold, score, normals, tau, parts)
