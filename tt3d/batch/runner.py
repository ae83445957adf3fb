"""``tt3d batch``: expand the inputs, score every frame not yet done on a pool, commit each
result to the results file as it arrives, then write the summary outputs."""

from __future__ import annotations

import math
import os
import signal
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

from tt3d.batch import frames as frames_mod
from tt3d.batch.fuse import FUSED_MAPS
from tt3d.batch.pools import check_workers
from tt3d.batch.results import ResultsWriter
from tt3d.batch.work import Job, PerFrame
from tt3d.errors import OutputError, ParameterError
from tt3d.io.atomic import check_folder
from tt3d.io.options import ReadOptions
from tt3d.params import MapOptions, ScoreParams

POSE_KEYS = ("auto", "time", "index")


@dataclass(frozen=True, kw_only=True)
class BatchConfig:
    """Every choice of a batch run. Paths left None get defaults beside ``output``:
    ``<stem>.frames.csv``, ``<stem>.frames.png`` and, with ``fuse``, ``<stem>.fused.png``.

    workers : processes (0 = one per core). threads : engine threads per worker (0 = cores
    // workers). scheduler : a Dask scheduler address instead of local processes.
    poses / pose_key / pose_tolerance : the trajectory and how frames find their pose
    (timestamps or frame indices; seconds or frames of slack past the trajectory's ends).
    output : the results file (.h5), or a scored bag (``tt3d.batch.bagout``): a ``.bag``
    path (ROS 1), or a folder with ``bag_storage`` (ROS 2); the results file is then
    ``<bag>.tt3d.h5`` beside it.
    """

    inputs: tuple
    output: Path
    params: ScoreParams = ScoreParams()
    read: ReadOptions = ReadOptions()
    fmt: str | None = None
    map_options: MapOptions | None = MapOptions()  # None: no per-frame maps
    tau: bool = False
    per_frame: Path | None = None
    per_frame_format: str = "ply"
    map_format: str = "png"  # the per-frame maps' product (tt3d.io.mapfiles.MAP_FORMATS)
    bag_storage: str | None = None  # output a ROS 2 bag folder: "mcap" or "sqlite3"
    copy_topics: bool = False  # a scored bag also gets the input's other topics
    workers: int = 0
    threads: int = 0
    scheduler: str | None = None
    resume: bool = False
    force: bool = False
    fuse: bool = False
    poses: Path | None = None
    pose_key: str = "auto"
    pose_tolerance: float = 0.1
    fuse_cell: float = 0.1
    fuse_map: Path | None = None
    fuse_rule: str = "majority"
    csv: Path | None = None
    plot: Path | None = None
    max_memory: int | None = None
    frame_timeout: float = 900.0

    def outputs(self) -> dict:
        out = Path(self.output)
        stem = out.with_suffix("")
        paths = {"csv": self.csv or Path(f"{stem}.frames.csv"),
                 "plot": self.plot or Path(f"{stem}.frames.png")}
        if self.fuse:
            paths["fused"] = self.fuse_map or Path(f"{stem}.fused.png")
        return paths


def _validate(cfg: BatchConfig) -> tuple[BatchConfig, ScoreParams]:
    params = cfg.params.validate()
    if cfg.map_options is not None:
        cfg.map_options.validate()
    if cfg.tau and params.method != "paper":
        raise ParameterError("tau", "stores eq. 3's tau, which only method paper computes",
                             params=("method",))
    if cfg.workers < 0 or cfg.threads < 0:
        raise ParameterError("workers and threads must be >= 0 (0 = automatic)",
                             params=("workers", "threads"))
    check_workers(cfg.workers, local=not cfg.scheduler)
    if not (math.isfinite(cfg.frame_timeout) and cfg.frame_timeout >= 0):
        raise ParameterError("frame_timeout", f"must be >= 0 s (0 = none), got "
                             f"{cfg.frame_timeout}")
    if cfg.fuse:
        if cfg.poses is None:
            raise ParameterError("fuse",
                                 "needs poses, a trajectory file (TUM: key tx ty tz qx qy qz qw)",
                                 params=("poses",))
        if not (math.isfinite(cfg.fuse_cell) and cfg.fuse_cell > 0):
            raise ParameterError("fuse_cell", f"must be positive metres, got {cfg.fuse_cell}")
        from tt3d.batch.fuse import RULES

        if cfg.fuse_rule not in RULES:
            raise ParameterError("fuse_rule", f"must be one of {list(RULES)}, got "
                                 f"{cfg.fuse_rule!r}")
        if cfg.pose_key not in POSE_KEYS:
            raise ParameterError("pose_key", f"must be one of {list(POSE_KEYS)}, got "
                                 f"{cfg.pose_key!r}")
        if not (math.isfinite(cfg.pose_tolerance) and cfg.pose_tolerance >= 0):
            raise ParameterError("pose_tolerance", f"must be >= 0, got {cfg.pose_tolerance}")
    elif cfg.poses is not None:
        raise ParameterError("poses", "is used by fuse; add fuse", params=("fuse",))
    for name, path, kinds in (("plot", cfg.plot, (".png",)),
                              ("fuse_map", cfg.fuse_map, FUSED_MAPS)):
        if path is not None and Path(path).suffix.lower() not in kinds:
            raise ParameterError(name, f"must be a {' or '.join(kinds)} path, got "
                                       f"{str(path)!r}")
    if cfg.per_frame is not None:
        from tt3d import io

        if cfg.per_frame_format not in io.WRITERS:
            raise ParameterError("per_frame_format", f"must be one of {sorted(io.WRITERS)}, "
                                 f"got {cfg.per_frame_format!r}")
        check_folder(cfg.per_frame)
    from tt3d.io.mapfiles import MAP_FORMATS

    if cfg.map_format not in MAP_FORMATS:
        raise ParameterError("map_format", f"must be one of {list(MAP_FORMATS)}, got "
                                           f"{cfg.map_format!r}")
    return cfg, params


def _summary_paths(outputs: dict) -> list[Path]:
    """The run's summary files: the CSV, the plot and the world map with its grid and
    sidecar (folder inputs leave them out; the plan checks them)."""
    from tt3d.io.mapfiles import map_paths

    paths = [Path(outputs["csv"]), Path(outputs["plot"])]
    return paths + (list(map_paths(outputs["fused"])) if "fused" in outputs else [])


def _plan(cfg: BatchConfig, refs, summary: list, per_frame, resuming: bool) -> None:
    """Every path the run writes, checked before any work: the results file, the summary
    files, the per-frame files. No two may be one file, none may be an input (a frame's
    file, the poses), none may exist without ``force``; a resumed run may replace its own
    (the results file is resumed, not replaced)."""
    from tt3d.io.plan import check_plan

    own = list(summary)
    if per_frame is not None:
        for r in refs:
            own += per_frame.paths(r.name, cfg.map_options is not None).all()
    inputs = sorted({Path(r.path) for r in refs}) + ([cfg.poses] if cfg.poses else [])
    out = Path(cfg.output)
    if not (cfg.force or resuming) and out.is_file() and not out.is_symlink():
        raise OutputError(out, "exists: resume continues its run (the frames it finished are "
                               "kept), force starts over (they are thrown away)",
                          params=("resume", "force"))
    check_plan([cfg.output, *own], inputs, cfg.force,
               replaceable=[cfg.output, *own] if resuming else ())


def _changed_inputs(refs, cfg: BatchConfig, done: set) -> set:
    """Frames done before whose input changed since (resume scores them again): a file
    whose size or time differs is hashed and compared with the stored sha256; a sequence or
    bag that changed has each of its done frames compared by the sha256 of its data (bag
    frames: all scored again)."""
    from tt3d.batch.results import frame_name, open_results
    from tt3d.batch.work import file_digest, input_stat

    if not done:
        return set()
    stats, digests, changed = {}, {}, set()
    with open_results(cfg.output) as f:
        g = f["results"]
        for i in sorted(done):
            a = g[frame_name(i, len(refs))].attrs
            ref = refs[i]
            if ref.path not in stats:
                stats[ref.path] = input_stat(ref.path)
            stored = (int(a["input_size"]), int(a["input_mtime_ns"])) \
                if "input_size" in a else None
            if stored is not None and stored == stats[ref.path]:
                continue
            if ref.kind == "rosbag":
                changed.add(i)
                continue
            try:
                if ref.kind == "file":
                    if ref.path not in digests:
                        digests[ref.path] = file_digest(ref.path)
                    now = digests[ref.path]
                else:  # a frame of an HDF5 sequence: the digest of the slices it reads
                    from dataclasses import replace

                    from tt3d import io

                    now = io.load(ref.path, "hdf5",
                                  replace(cfg.read, index=ref.item)).meta["sha256"]
            except Exception:  # gone or unreadable now: score it again (and fail there)
                changed.add(i)
                continue
            if now != str(a["sha256"]):
                changed.add(i)
    return changed


def _done_before(cfg: BatchConfig, resuming: bool) -> dict:
    """index -> status of the frames a resumed run finds done (none for a new run)."""
    if not resuming:
        return {}
    from tt3d.batch import report

    try:
        return {i: s for i, s in report.statuses(cfg.output).items() if s == "ok"}
    except Exception:  # the writer reports a damaged file with its own message
        return {}


def _check_read_options(refs, cfg: BatchConfig) -> None:
    """Refuse, before any frame is scored, a read option that some input's format cannot
    use (the same rule as ``io.load``'s, once for the run instead of once a frame)."""
    from tt3d import io
    from tt3d.io.options import check_usable

    seen = set()
    for r in refs:
        fmt = r.kind if r.kind in ("hdf5", "rosbag") else io.input_format(r.path, cfg.fmt)
        if fmt not in seen:
            seen.add(fmt)
            check_usable(fmt, cfg.read, f" ({r.address})")


def _config_record(cfg: BatchConfig, params: ScoreParams, poses_digest: str | None) -> dict:
    """What a resumed run must share with the first (so that it gives the same results)."""
    score = params.to_dict()
    score.pop("threads")
    m = cfg.map_options
    return {
        "score": score, "read": asdict(cfg.read), "format": cfg.fmt, "tau": cfg.tau,
        "map": None if m is None else m.to_dict(),
        "fuse": None if not cfg.fuse else {"cell": cfg.fuse_cell, "poses_sha256": poses_digest,
                                           "pose_key": cfg.pose_key,
                                           "pose_tolerance": cfg.pose_tolerance},
        "per_frame_format": cfg.per_frame_format if cfg.per_frame is not None else None,
        "per_frame_map_format": cfg.map_format if cfg.per_frame is not None else None,
    }


def _pose_key(cfg: BatchConfig, refs) -> str:
    if cfg.pose_key != "auto":
        return cfg.pose_key
    timed = all(math.isfinite(r.timestamp) or r.kind == "rosbag" for r in refs)
    return "time" if timed else "index"


def _jobs(refs, done, base: Job, poses, key: str, tolerance: float):
    """Jobs for the frames not done, in order; bag messages are read here, once each."""
    from tt3d import io
    from tt3d.batch.work import one_line
    from tt3d.errors import InputError
    from tt3d.io import rosbag

    i = 0
    while i < len(refs):
        ref = refs[i]
        if ref.kind != "rosbag":
            i += 1
            if ref.index not in done:
                job = replace(base, ref=ref, read_error=ref.error or None)
                yield _with_pose(job, poses, key, tolerance)
            continue
        run = [r for r in refs[i:] if r.kind == "rosbag" and r.path == ref.path
               and r.topic == ref.topic]
        run = run[: next((k for k, r in enumerate(run) if r.index != ref.index + k), len(run))]
        i += len(run)
        skip = frozenset(r.item for r in run if r.index in done)
        opts = replace(base.read, topic=ref.topic)
        for item, stamp, digest, cloud in rosbag.iter_frames(ref.path, opts, skip):
            if item >= len(run) or item in skip:
                continue
            r = replace(run[item], timestamp=stamp)
            job = replace(base, ref=r, digest=digest)
            if not isinstance(cloud, Exception):
                try:  # the checks io.load makes of every file's cloud
                    cloud = io.finish(r.address, cloud, opts)
                except InputError as e:
                    cloud = e
            if isinstance(cloud, Exception):
                job = replace(job, read_error=one_line(cloud))
            else:
                job = replace(job, cloud=cloud)
            yield _with_pose(job, poses, key, tolerance)


def _with_pose(job: Job, poses, key: str, tolerance: float) -> Job:
    if poses is None:
        return job
    k = job.ref.timestamp if key == "time" else float(job.ref.index)
    return replace(job, pose=poses.at(k, tolerance))


class _StopFlag:
    """Ctrl-C, SIGTERM or SIGHUP (the terminal closed): finish the commit under way, then
    stop (the workers are stopped with the run)."""

    def __init__(self):
        self.signal = None
        self._old = {}

    def __enter__(self):
        for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
            try:
                self._old[s] = signal.signal(s, self._set)
            except ValueError:  # not the main thread: no handlers
                pass
        return self

    def _set(self, signum, frame):
        if self.signal is not None:  # the second Ctrl-C: stop at once
            raise KeyboardInterrupt
        self.signal = signum

    def __exit__(self, *exc):
        for s, old in self._old.items():
            signal.signal(s, old)

    def __bool__(self):
        return self.signal is not None


def run_batch(cfg: BatchConfig, progress=None) -> dict:
    """Run a batch; return its record (JSON-ready). ``progress.start(total, done_before)``
    is called once, ``progress(n_done, n_failed)`` after each commit and ``progress.close()``
    at the end (the CLI's progress bar)."""
    from tt3d.batch import report
    from tt3d.batch.bagout import bag_output, plan_bag, write_scored_bag

    bag = bag_output(cfg.output, cfg.bag_storage, cfg.copy_topics)
    if bag is not None:
        cfg = replace(cfg, output=bag.results)
    cfg, params = _validate(cfg)
    outputs = cfg.outputs()
    summary = _summary_paths(outputs)
    refs = frames_mod.expand(cfg.inputs, cfg.fmt, cfg.read, [cfg.output, *summary])
    _check_read_options(refs, cfg)
    resuming = cfg.resume and Path(cfg.output).exists()
    per_frame = None
    if cfg.per_frame is not None:
        frames_mod.check_unique_names(refs)
        from tt3d.io.mapfiles import MAP_FORMATS

        per_frame = PerFrame(Path(cfg.per_frame), cfg.per_frame_format,
                             force=cfg.force or resuming,
                             map_suffix=MAP_FORMATS[cfg.map_format])
    _plan(cfg, refs, summary, per_frame, resuming)
    if bag is not None:
        plan_bag(bag, refs, cfg.force)
    poses = digest = None
    key = None
    if cfg.fuse:
        from tt3d.batch.poses import read_poses
        from tt3d.batch.work import file_digest

        poses = read_poses(cfg.poses)
        digest = file_digest(cfg.poses)
        key = _pose_key(cfg, refs)
    cores = os.cpu_count() or 1
    todo = max(1, len(refs) - len(_done_before(cfg, resuming)))
    workers = min(cfg.workers or cores, todo)  # no process without a frame to score
    threads = cfg.threads or (1 if cfg.scheduler else max(1, cores // workers))
    base = Job(ref=refs[0], params=replace(params, threads=threads), read=cfg.read,
               fmt=cfg.fmt, map_options=cfg.map_options, tau=cfg.tau, per_frame=per_frame,
               fuse_cell=cfg.fuse_cell, max_memory=cfg.max_memory, parts=bag is not None)
    from tt3d.batch.pools import DaskPool, LocalPool

    pool = DaskPool(cfg.scheduler) if cfg.scheduler else \
        LocalPool(workers, frame_timeout=cfg.frame_timeout)
    try:
        writer = ResultsWriter(cfg.output, _config_record(cfg, params, digest),
                               [r.address for r in refs], [r.timestamp for r in refs],
                               cfg.resume, cfg.force)
    except BaseException:
        pool.close()
        raise
    try:
        changed = _changed_inputs(refs, cfg, writer.done)
        writer.done -= changed
        skipped = len(writer.done)
        if progress is not None:
            progress.start(len(refs), skipped)
        counts = {"ok": 0, "failed": 0}
        t0 = time.perf_counter()
        stop = _StopFlag()
        try:
            with stop:
                jobs = _jobs(refs, writer.done, base, poses, key, cfg.pose_tolerance)
                exhausted = False
                while True:
                    while not exhausted and not stop and pool.can_submit():
                        job = next(jobs, None)
                        if job is None:
                            exhausted = True
                        else:
                            pool.submit(job)
                    if stop or (exhausted and not pool.busy()):
                        break
                    got = pool.results(0.25)
                    if got:
                        writer.commit(got)
                        for r in got:
                            counts[r.status] += 1
                        if progress is not None:
                            progress(len(got), sum(r.status == "failed" for r in got))
        except BaseException:
            pool.stop()
            writer.close()
            raise
        if stop:
            pool.stop()
        else:
            pool.close()
        writer.flush()
        writer.close(release=False)
        wall = time.perf_counter() - t0
        if progress is not None:
            progress.close()
        record = {
            "results": str(cfg.output), "frames": len(refs), "scored": counts["ok"],
            "failed_now": counts["failed"], "skipped": skipped, "seconds": wall,
            "frames_per_second": (counts["ok"] + counts["failed"]) / wall if wall > 0 else None,
            "workers": 0 if cfg.scheduler else workers, "threads_per_worker": threads,
            "scheduler": cfg.scheduler, "interrupted": bool(stop), "outputs": [str(cfg.output)],
            "max_memory_bytes": cfg.max_memory, "frame_timeout_s": cfg.frame_timeout,
            "rescored_changed": len(changed),
        }
        status = report.statuses(cfg.output)
        record["failed"] = sum(s == "failed" for s in status.values())
        record["missing"] = len(refs) - len(status)
        if stop:
            return record
        record["outputs"].append(str(report.write_csv(cfg.output, outputs["csv"], True)))
        record["outputs"].append(str(report.write_plot(cfg.output, outputs["plot"], True)))
        if bag is not None:
            record["bag"] = write_scored_bag(cfg.output, refs, bag, cfg.read, cfg.force)
            record["outputs"].append(str(bag.path))
        if cfg.fuse:
            fused = report.write_fused(cfg.output, outputs["fused"], True, cfg.fuse_rule)
            record["fused"] = fused
            if fused is not None:
                ok = sum(s == "ok" for s in status.values())
                fused["frames_without_pose"] = ok - fused["frames"]  # outside the trajectory
                record["outputs"] += fused["outputs"]
        return record
    finally:
        writer.release()
