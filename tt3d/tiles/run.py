"""``tt3d tiles``: a survey-size cloud (one file or many) scored tile by tile, out of core.

Passes, each bounded in memory by a chunk or a tile, never by the cloud:

1. **stats**: every input read in chunks for the box, count and mean (and a sample for the
   up direction when it must be estimated): the whole cloud's parameters (``WholeCloud``);
2. **index**: every input read again, each point appended to its tile's bucket and to the
   halo bucket of each neighbour tile within reach (the work folder, ``tiles.work``);
   in both passes each input is read by a local worker and merged here in input order
   (``tiles.reading``), so the parameters and buckets do not depend on the workers;
3. **score and write**: each tile (core + halo) scored in this process, a local process
   pool, or on a Dask cluster (``scheduler``); the client alone stores the tiles' results,
   and journals each tile once its results are on disk (a killed run resumes where it
   stopped). Each input is written once with its points' results (its own format and
   layout, the LAS header kept) as soon as every tile holding its points is scored (with
   ``--threshold auto``, once all are: the threshold is the whole cloud's), by the same
   pool's workers, or by the client on a Dask cluster (``tt3d.tiles.outputs``); tiles are
   scored in the order the inputs need them, and the inputs added to the map mosaic in
   their order, so the outputs do not depend on which job finished first.

Memory: a write holds one input at a time (an input tile, as survey tiles are), the other
passes a chunk or a tile, each job in flight its own; the mosaic 44 bytes a cell.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from tt3d.engine.bare import BareEarth, BareGrid, box_corners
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
from tt3d.tiles.grid import TileGrid, check_positive, check_tile_fits, lattice, reach
from tt3d.tiles.outputs import PARTS, WriteJob, write_input
from tt3d.tiles.reading import IndexJob, StatsJob
from tt3d.tiles.score import TileJob
from tt3d.tiles.sources import CHUNK, Source, open_source
from tt3d.tiles.work import NAME, WorkFolder, result_dtype

SAMPLE = 200_000  # points gathered to estimate up, when it must be estimated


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
        raise ParameterError("give at least one input: files, folders or globs (IN)")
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
    pool = None
    try:
        t0 = time.perf_counter()
        pool = _pool(cfg, params)
        indexed_before = work.indexed
        if not indexed_before:
            fit_cell = cfg.map_path is not None and cfg.map_cell is None
            stats, sample, first = gather_stats(sources, params, cfg.chunk, fit_cell, pool)
            if not stats.valid:
                raise InputError(sources[0].path, "the inputs hold no valid point")
            world = any(s.crs is not None or s.kind == "las" for s in sources)
            whole = whole_cloud(stats, sample, sources[0].origin, params, world)
            grid = plan_tiles(stats, whole, params, cfg)
            map_cell = mosaic_cell(cfg, first, stats.lo, stats.hi)
            seconds["stats"] = time.perf_counter() - t0
            t1 = time.perf_counter()
            whole, tiles_of = index_tiles(work, sources, whole, grid, stats, cfg.chunk, pool)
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
        keys = work.tile_keys()
        dtype = result_dtype(2 if params.method == "paper" else 0,
                             PARTS if params.method == "terrain" else ())
        passes = ScoreAndWrite(pool, cfg, params, sources, outputs, work, info, whole,
                               dtype, keys, progress)
        scored, written, counts, threshold = passes.run()
        # score: until the last tile was scored (with the writes that overlapped it);
        # write: the writes after that, and the mosaic
        seconds["score"] = (passes.scored_at or t2) - t2
        seconds["write"] = time.perf_counter() - (passes.scored_at or t2)
        ok = True
    finally:  # before the index pass completes there is no work a resume could keep
        if pool is not None:
            pool.close()
        work.close(remove=(ok and not cfg.keep_work) or not work.indexed)
    return {"inputs": len(sources), "points": int(sum(s.count for s in sources)),
            "tiles": len(keys), "tiles_scored_now": scored["tiles"],
            "tile_points": scored["points"], "resumed": resumed,
            "halo_m": info["grid"]["halo"], "tile_m": cfg.tile_m,
            "threshold": float(threshold) if np.isfinite(threshold) else None,
            "obstacle_fraction": counts["obstacles"] / counts["scored"] if counts["scored"]
            else None, "whole": whole.record(), "seconds": seconds, "written": written}


# --- pass 1: the whole cloud's parameters ------------------------------------------------
def gather_stats(sources, params: ScoreParams, chunk: int, keep_first: bool = False,
                 pool=None) -> tuple[CloudStats, np.ndarray, np.ndarray | None]:
    """The box, count and mean of all inputs; if up must be estimated, every k-th valid
    point of each input from its first (about SAMPLE of them in all); with ``keep_first``,
    the valid points of the first input's first chunk (what the mosaic's cell is fitted
    to), else None. Each input read by a worker of ``pool`` (default: here), merged in
    input order (``tt3d.tiles.reading``)."""
    stats = CloudStats(cubes=params.method == "terrain")
    stride = max(1, sum(s.count for s in sources) // SAMPLE)
    jobs = [StatsJob(k, src, chunk, params.method == "terrain",
                     params.method == "terrain" and params.up is None, stride,
                     keep_first and k == 0) for k, src in enumerate(sources)]
    sample, first = [], None
    for part in in_order(pool, jobs):
        stats.add_stats(part.stats)
        sample.append(part.sample)
        first = part.first if part.k == 0 else first
    return stats, np.concatenate(sample), first


def in_order(pool, jobs):
    """Each job's result, in the jobs' order, from ``pool`` (a local pool: at most its
    window in flight; None or a Dask cluster, whose workers may not see these files: run
    here, one after the other)."""
    from tt3d.tiles.pools import run_job

    if pool is None or not pool.shares_files:
        yield from map(run_job, jobs)
        return
    queue, flight = list(jobs), []
    while queue or flight:
        while queue and len(flight) < pool.window:
            job = queue.pop(0)
            flight.append((pool.submit(job), job.key))
        fut, key = flight[0]
        pool.finished([fut])
        flight.pop(0)
        yield pool.result(fut, key)


def whole_cloud(stats: CloudStats, sample: np.ndarray, origin, params: ScoreParams,
                world: bool = False) -> WholeCloud:
    """The whole cloud's parameters from its stats (anchor: filled in by the index pass).
    Up: given; +z for a georeferenced cloud (``estimate_up``'s rule on the whole cloud's
    mean); else estimated from the sample (an untiled run fits all points: close, not
    bit-equal). The sensor: ``sensor_position`` (``world``: the inputs are LAS or name a
    coordinate system)."""
    from tt3d.engine.ground import GEO_OFFSET, estimate_up
    from tt3d.engine.whole import sensor_position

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
    sensor = sensor_position(origin, stats.mean, world)
    return WholeCloud(centre, stats.size, up, up_from, None,
                      support_top=support_top(params, typical_spacing(stats.cube_counts)),
                      sensor=None if sensor is None else sensor - centre)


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
                stats: CloudStats, chunk: int, pool=None) -> tuple[WholeCloud, list[set]]:
    """Append every valid point to its tile's core bucket and to the halo bucket of each
    neighbour tile whose grown box holds it; return ``whole`` with the step anchor (the
    smallest ground coordinates of all points, method terrain), the support cells' corner
    (their smallest centred coordinates) and the bare earth (from every cell's lowest
    point, saved in the work folder), and, per input, the tiles that hold its points. Each
    input read and bucketed by a worker of ``pool`` (default: here), appended here in input
    order (``tt3d.tiles.reading``)."""
    work.start_index()
    low = np.full(2, np.inf)
    corner = np.full(3, np.inf)
    bare_grid = None
    if whole.up is not None:
        bare_grid = BareGrid.of(stats.lo - whole.centre, stats.hi - whole.centre, whole.up,
                               stats.valid)
        lowest_height = np.full(bare_grid.shape, np.inf)
    tiles_of = [set() for _ in sources]
    jobs = [IndexJob(k, src, chunk, whole.centre, grid, bare_grid)
            for k, src in enumerate(sources)]
    for part in in_order(pool, jobs):
        for key, side, records in part.appends:
            work.append(key, side, records)
        low, corner = np.minimum(low, part.low), np.minimum(corner, part.corner)
        tiles_of[part.k] = part.tiles
        if part.lowest is not None:
            (u0, v0), window = part.lowest
            cells = lowest_height[u0:u0 + window.shape[0], v0:v0 + window.shape[1]]
            np.minimum(cells, window, out=cells)
    if bare_grid is not None:
        bare = BareEarth.of(bare_grid, lowest_height, ground_rise())
        work.save_bare(bare)
        whole = replace(whole, anchor=low, corner=corner, bare=bare)
    return whole, tiles_of


def _pool(cfg: TilesConfig, params: ScoreParams):
    from tt3d.tiles.pools import DaskTiles, InProcess, LocalTiles

    if cfg.scheduler:
        return DaskTiles(cfg.scheduler)
    cores = params.thread_count()
    workers = cfg.workers or cores  # measured: 2 processes of 1 thread score 10^7 points'
    if workers > 1:  # tiles 28 % faster than 1 process of 2 threads (docs/performance.md)
        return LocalTiles(workers, cores, cfg.tile_timeout)
    return InProcess(params.threads)


# --- pass 3: scores and outputs ----------------------------------------------------------
class ScoreAndWrite:
    """Score every tile not yet done and write every input (module doc, pass 3) on
    ``pool`` (``_pool``; the caller closes it). ``run``
    returns ({tiles, points} scored now, the paths written, the {scored, obstacles}
    counts, the threshold); ``scored_at``: when the last tile was scored
    (``time.perf_counter``; None if none was left to score)."""

    def __init__(self, pool, cfg: TilesConfig, params: ScoreParams, sources, outputs,
                 work: WorkFolder, info: dict, whole: WholeCloud, dtype: np.dtype, keys,
                 progress):
        self.cfg, self.sources, self.outputs, self.work = cfg, sources, outputs, work
        self.info, self.whole, self.dtype, self.keys = info, whole, dtype, keys
        self.progress = progress or (lambda *a: None)
        self.pool = pool
        self.params = replace(params, threads=self.pool.threads)
        self.tiles_of = [{tuple(t) for t in tiles} for tiles in info["tiles_of"]]
        done = work.done()
        self.unscored = {k for k in keys if k not in done}
        self.queue = _in_input_order(self.tiles_of, self.unscored)
        self.threshold = (float(params.threshold) if params.threshold != "auto" else None)
        self.in_flight: dict = {}  # future -> ("tile", key, ids) or ("write", job key)
        self.next_write = 0  # the next input whose write is submitted
        self.arrived: dict = {}  # k -> Written, until the inputs before it are added
        self.next_add = 0
        self.mosaic = None
        self.written: list = []
        self.counts = {"scored": 0, "obstacles": 0}
        self.n_scored = self.points = 0
        self.n_done = len(keys) - len(self.unscored)
        self.scored_at = None

    def run(self):
        from tt3d.io import mapfiles

        while self.next_add < len(self.sources):
            self._submit()
            if self.in_flight:
                for fut in self.pool.finished(list(self.in_flight)):
                    self._finished(fut)
        if self.mosaic is not None:
            self.written += [str(p) for p in mapfiles.write_map(
                Path(self.cfg.map_path), self.mosaic.topdown(self.threshold), True)]
        threshold = self.threshold if self.threshold is not None else np.nan
        return ({"tiles": self.n_scored, "points": self.points}, self.written, self.counts,
                threshold)

    def _submit(self) -> None:
        """Fill the pool's window: the next input's write when its tiles are scored (first:
        it frees what waits on it), else the next tile."""
        window = self.pool.window
        while len(self.in_flight) < window:
            if self.threshold is None and not self.unscored:
                self.threshold = _threshold(self.params, self.work, self.keys)
            k = self.next_write
            if (k < len(self.sources) and self.threshold is not None
                    and not self.tiles_of[k] & self.unscored):
                self.next_write += 1
                self._write(k)
            elif self.queue:
                self._score(self.queue.pop(0))
            else:
                return

    def _score(self, key) -> None:
        rec, core = self.work.tile_points(key)
        whole = self.whole
        job = TileJob(key, rec["xyz"], core, np.asarray(self.sources[0].origin, np.float64),
                      self.params, whole.for_points(rec["xyz"] - whole.centre))
        self.in_flight[self.pool.submit(job)] = ("tile", key,
                                                 (rec["src"][:core], rec["idx"][:core]))

    def _write(self, k: int) -> None:
        src = self.sources[k]
        job = WriteJob(k, src.path, src.count, self.outputs[k],
                       tuple(self.work.result_path(t) for t in sorted(self.tiles_of[k])),
                       replace(self.whole, bare=None), self.params, self.threshold,
                       self.cfg.map_path is not None, src.stamp)
        if self.pool.shares_files:
            self.in_flight[self.pool.submit(job)] = ("write", job.key)
        else:  # a cluster's workers may not see this machine's files: written here
            self._arrive(write_input(job))

    def _finished(self, fut) -> None:
        what = self.in_flight.pop(fut)
        if what[0] == "write":
            self._arrive(self.pool.result(fut, what[1]))
            return
        _, key, ids = what
        r = self.pool.result(fut, key)
        _store(self.work, self.dtype, ids, r)
        self.unscored.discard(tuple(key))
        if not self.unscored:
            self.scored_at = time.perf_counter()
        self.n_scored += 1
        self.n_done += 1
        self.points += r.points
        self.progress("score", self.n_done, len(self.keys))

    def _arrive(self, w) -> None:
        """Take the writes that came back in input order: counts, notes, the mosaic."""
        import logging

        from tt3d.maps import auto_cell
        from tt3d.tiles.mosaic import Mosaic

        self.arrived[w.k] = w
        while self.next_add in self.arrived:
            w = self.arrived.pop(self.next_add)
            for note in w.notes:
                logging.getLogger("tt3d").warning("%s", note)
            self.written.append(w.path)
            self.counts["scored"] += w.scored
            self.counts["obstacles"] += w.obstacles
            if w.xyz is not None:
                if self.mosaic is None:
                    cell = (self.cfg.map_cell or self.info.get("map_cell")
                            or auto_cell(w.xyz[:, 0], w.xyz[:, 1]))
                    self.mosaic = Mosaic(np.array(self.info["lo"]), np.array(self.info["hi"]),
                                         cell, self.sources[w.k].crs)
                self.mosaic.add(w.xyz, w.score, self.threshold)
            self.next_add += 1
            self.progress("write", self.next_add, len(self.sources))


def _in_input_order(tiles_of, todo) -> list:
    """The tiles of ``todo`` in the order the inputs need them: input 0's, then the rest of
    input 1's, ... (sorted within an input), then any that hold no input's core."""
    order, seen = [], set()
    for tiles in tiles_of:
        for key in sorted(tiles):
            if key in todo and key not in seen:
                seen.add(key)
                order.append(key)
    return order + sorted(set(todo) - seen)


def _store(work: WorkFolder, dtype: np.dtype, ids, r) -> None:
    rows = np.empty(len(r.score), dtype)
    rows["src"], rows["idx"] = ids
    rows["score"], rows["normal"] = r.score, r.normals
    if "tau" in dtype.names:
        rows["tau"] = np.moveaxis(r.tau, 0, 1)
    for name in PARTS:
        if name in dtype.names:
            rows[name] = r.parts[name]
    work.save_result(r.key, rows)


def _threshold(params: ScoreParams, work: WorkFolder, keys) -> float:
    """The method's fixed threshold, or the automatic one over every point of every tile
    (what the untiled run computes: one median over the whole cloud; 8 bytes a point)."""
    if params.threshold != "auto":
        return float(params.threshold)
    scores = np.concatenate([work.load_result(k)["score"] for k in keys])
    return auto_threshold(scores, params.auto_mads)
