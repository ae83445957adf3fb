"""Score one frame of a sequence: what a worker process (or a Dask worker) runs.

``score_frame`` never raises for a bad frame: whatever goes wrong comes back as a failed
``FrameResult`` with a one-line error, so one corrupted frame costs only itself.
"""

from __future__ import annotations

import hashlib
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from tt3d import __version__
from tt3d.batch.frames import FrameRef
from tt3d.cloud import Cloud
from tt3d.errors import TT3DError
from tt3d.io.options import ReadOptions
from tt3d.params import MapOptions, ScoreParams

_ENGINE = threading.Lock()


@dataclass(frozen=True)
class PerFrame:
    """Write the usual files of each frame into ``folder``: ``<name>.tt3d.<fmt>`` and,
    when maps are on, ``<name>.tt3d.map<map_suffix>`` (``.png`` with its .npy and .json;
    ``tt3d.io.mapfiles.MAP_PRODUCTS``)."""

    folder: Path
    fmt: str = "ply"
    force: bool = False
    map_suffix: str = ".png"

    def paths(self, name: str, with_map: bool):
        """The frame's ``tt3d.frame.FramePaths``."""
        from tt3d.frame import FramePaths

        out = self.folder / f"{name}.tt3d.{self.fmt}"
        map_path = self.folder / f"{name}.tt3d.map{self.map_suffix}"
        return FramePaths(out, map_path if with_map else None, self.fmt)


@dataclass(frozen=True)
class Job:
    """Everything a worker needs for one frame; picklable. ``cloud`` is set when the client
    read the frame itself (bag messages); otherwise the worker reads ``ref``."""

    ref: FrameRef
    params: ScoreParams
    read: ReadOptions
    fmt: str | None = None
    map_options: MapOptions | None = None  # None = no map
    tau: bool = False
    parts: bool = False  # store the method's per-point parts too (a scored bag needs them)
    per_frame: PerFrame | None = None
    pose: np.ndarray | None = None  # (4, 4) world from sensor, for --fuse
    fuse_cell: float = 0.1
    cloud: Cloud | None = None
    digest: str | None = None
    read_error: str | None = None
    max_memory: int | None = None  # bytes a frame may need; None = what is free


@dataclass
class FrameResult:
    """What comes back: the record (JSON-ready scalars), the arrays to store and timings.

    arrays : name -> array (compressed by ``results.pack``), stored under the frame's group
        (score, label, [tau]).
    map_score, map_sidecar, map_layers : the frame's top-down map (its max score, its
        sidecar, and its other layers by name: ``TopDownMap.layers`` and ``count``), or
        None.
    fuse_cells, fuse_score : (K, 2) int32 world cells (floor(x / cell), floor(y / cell)) and
        (K,) float32 max score per cell, or None.
    seconds : wall seconds per stage; stages may overlap (``FrameProducts.seconds``).
    seconds_total : wall seconds of the whole frame in its worker (0 for a frame that failed
        before it was read).
    """

    index: int
    address: str
    status: str
    error: str = ""
    name: str = ""
    timestamp: float = float("nan")
    sha256: str = ""
    record: dict = field(default_factory=dict)
    seconds: dict = field(default_factory=dict)
    seconds_total: float = 0.0
    arrays: dict = field(default_factory=dict)
    map_score: np.ndarray | None = None
    map_sidecar: dict | None = None
    map_layers: dict = field(default_factory=dict)
    fuse_cells: np.ndarray | None = None
    fuse_score: np.ndarray | None = None
    outputs: list = field(default_factory=list)
    version: str = __version__
    input_stat: tuple = ()  # (size, mtime_ns) of the frame's file when it was read


def file_digest(path) -> str:
    """sha256 of a file's bytes (or of a folder's files, in name order)."""
    h = hashlib.sha256()
    p = Path(path)
    files = sorted(q for q in p.rglob("*") if q.is_file()) if p.is_dir() else [p]
    for q in files:
        with open(q, "rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)
    return h.hexdigest()


def input_stat(path) -> tuple:
    """(size, mtime_ns) of a frame's file (a folder: of its newest file), () if unknown:
    what ``--resume`` compares before it trusts a stored result."""
    import os

    try:
        p = Path(path)
        if p.is_dir():
            files = [q.stat() for q in p.rglob("*") if q.is_file()]
            return (sum(st.st_size for st in files), max((st.st_mtime_ns for st in files),
                                                        default=0))
        st = os.stat(p)
        return (st.st_size, st.st_mtime_ns)
    except OSError:
        return ()


def load_frame(job: Job) -> tuple[Cloud, str]:
    """The frame's cloud and the sha256 of its input data."""
    from tt3d import io

    ref = job.ref
    if job.cloud is not None:
        return job.cloud, job.digest or ""
    if ref.kind == "hdf5":  # the reader hashes the slices it reads
        from dataclasses import replace

        cloud = io.load(ref.path, "hdf5", replace(job.read, index=ref.item))
        return cloud, cloud.meta["sha256"]
    try:
        digest = file_digest(ref.path)
    except OSError as e:
        from tt3d.errors import InputError

        raise InputError(ref.path, e.strerror or str(e)) from None
    return io.load(ref.path, job.fmt, job.read), digest


def score_frame(job: Job) -> FrameResult:
    """Load, score and (optionally) map, fuse and write one frame; never raises for a bad
    frame (the error is returned in the result)."""
    if job.read_error is not None:
        return failed(job, job.read_error)
    try:
        return _score(job)
    except TT3DError as e:
        return failed(job, one_line(e))
    except MemoryError:
        return failed(job, f"{job.ref.address}: out of memory")
    except Exception as e:  # a bug or a library's surprise: recorded, the run goes on
        return failed(job, one_line(f"{job.ref.address}: {type(e).__name__}: {e}"))


def failed(job: Job, error: str) -> FrameResult:
    """The record of a frame that could not be read or scored."""
    ref = job.ref
    return FrameResult(ref.index, ref.address, "failed", error, ref.name, ref.timestamp,
                       job.digest or "")


def one_line(e) -> str:
    """The first line of an error (or a text): what a failed frame records."""
    text = str(e).strip().splitlines()
    return text[0] if text else type(e).__name__


def _score(job: Job) -> FrameResult:
    from tt3d.batch.fuse import frame_cells
    from tt3d.batch.results import pack
    from tt3d.frame import process_frame, sensor_rays, write_products

    ref = job.ref
    t0 = started = time.perf_counter()
    stat = input_stat(ref.path)
    cloud, digest = load_frame(job)
    seconds = {"load": time.perf_counter() - t0}
    with _ENGINE:  # numba's workqueue layer takes one parallel caller per process
        products = process_frame(cloud, job.params, job.map_options,
                                 max_memory=job.max_memory, name=ref.address)
    seconds.update(products.seconds)
    result, topdown = products.result, products.topdown
    res = FrameResult(ref.index, ref.address, "ok", "", ref.name, ref.timestamp, digest)
    res.input_stat = stat
    res.arrays = {"score": result.score.astype(np.float32), "label": result.label}
    if job.tau:
        res.arrays["tau"] = result.tau.astype(np.float32)
    if job.parts:
        res.arrays |= {f"part_{k}": v.astype(np.float32) for k, v in result.parts.items()}
    res.record = products.record()
    if topdown is not None:
        res.map_score = topdown.score.astype(np.float32)
        res.map_sidecar = topdown.sidecar()
        res.map_layers = {"count": topdown.count.astype(np.uint32)} | {
            k: v.astype(np.float32) if v.dtype.kind == "f" else v
            for k, v in topdown.layers.items()}
    if job.pose is not None:
        t0 = time.perf_counter()
        free_space = "rays" if job.map_options is None else job.map_options.free_space
        rays = sensor_rays(cloud, result) if free_space == "rays" else None
        res.fuse_cells, res.fuse_score = frame_cells(cloud.xyz, result.score, job.pose,
                                                     job.fuse_cell, result.threshold, rays)
        seconds["fuse"] = time.perf_counter() - t0
    if job.per_frame is not None:
        t0 = time.perf_counter()
        paths = job.per_frame.paths(ref.name, job.map_options is not None)
        res.outputs = write_products(products, paths, job.per_frame.force)
        seconds["write"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    res.arrays = {k: pack(v) for k, v in res.arrays.items()}
    if res.map_score is not None:
        res.map_score = pack(res.map_score)
        res.map_layers = {k: pack(v) for k, v in res.map_layers.items()}
    if res.fuse_cells is not None:
        res.fuse_cells, res.fuse_score = pack(res.fuse_cells), pack(res.fuse_score)
    seconds["pack"] = time.perf_counter() - t0
    res.seconds = seconds
    res.seconds_total = time.perf_counter() - started
    return res


def _num(x):
    return None if x is None or not np.isfinite(x) else float(x)


def init_worker() -> None:
    """Process-pool initializer: Ctrl-C is the client's to handle (it stops the workers)."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)


def worker_version() -> str:
    """tt3d's version where this runs (Dask workers are checked against the client's)."""
    return __version__
