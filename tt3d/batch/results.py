"""The HDF5 results file of ``tt3d batch``: its layout, and a writer that survives SIGKILL.

Layout (plain h5py reads it; docs/formats.md has the full table)::

    /                    attrs: format "tt3d-results", layout 1, tt3d_version, created,
                         frames (T), config (JSON: score, read, map, tau, fuse parameters)
    /sequence/address    (T,) str, every frame's address, in sequence order
    /sequence/timestamp  (T,) float64 seconds, NaN unknown
    /results/000042      one group per finished frame (ok or failed), named by index
        attrs: index, address, name, timestamp, status ("ok" | "failed"), error, sha256, points,
               valid_points, scored_points, obstacle_fraction, threshold, seconds (JSON),
               seconds_total, record (JSON), outputs (JSON)
        score (S) float32 · label (S) int8 · tau (2, S, 3) float32 (with --tau)
        part_slope_deg, part_step_m, part_support_m (S) float32 (a scored bag's run)
        map/score (rows, cols) float32, attr sidecar (JSON, as the map's .json)
        map/count (rows, cols) uint32 · map/known_by int8 (1 scored points, 2 free by ray, 3 hole,
            0 unknown) · map/mean_score, obstacle_fraction, min_height, max_height float32
        fuse/cells (K, 2) int32 · fuse/score (K,) float32 (with --fuse)

Crash safety: the results file is only ever replaced whole, by a rename, and is never open
for writing. New frames go into a shadow copy (``.NAME.shadow`` beside it), which is then
renamed over the results file; the file it replaces (kept through a hard link) becomes the
next shadow and catches up on the next commit. A SIGKILL at any moment leaves a results file
that opens and holds every frame committed before the kill; ``--resume`` rebuilds the shadow.

A file that was the results file is written again only when no reader holds it (HDF5 readers
take a shared lock). Where readers may hold it without a lock (``HDF5_USE_FILE_LOCKING=FALSE``,
NFS, Lustre: ``tt3d.io.mounts``) every commit copies the results file to a new shadow instead,
and commits are gathered so the copies take at most ``COPY_SHARE`` of the run's time; a kill
then loses the frames gathered since the last commit (``--resume`` scores them again).
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import shutil
import time
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tt3d import __version__
from tt3d.errors import InputError, OutputError, ParameterError, reading
from tt3d.io.atomic import atomic_path, check_writable

FORMAT = "tt3d-results"
LAYOUT = 1
COPY_SHARE = 0.1  # the most of a run's time that copying the results file may take
#: gzip's level 1 after the byte shuffle: a frame's arrays (score, label, map layers) in
#: 5.9 ms instead of 8.0 at level 4, 2.5 % larger
_COMPRESS = {"compression": "gzip", "compression_opts": 1, "shuffle": True,
             "track_times": False}


def frame_name(index: int, total: int) -> str:
    """Group name of frame ``index``: zero-padded to at least 6 digits."""
    return f"{index:0{max(6, len(str(max(total - 1, 0))))}d}"


def open_results(path):
    """Open a results file for reading; an InputError if it is not one."""
    import h5py

    try:
        f = h5py.File(path, "r")
    except (OSError, FileNotFoundError) as e:
        raise InputError(path, f"cannot open as HDF5: {str(e).splitlines()[0]}") from None
    if f.attrs.get("format") != FORMAT:
        f.close()
        raise InputError(path, "not a tt3d results file (no format attribute "
                               f"{FORMAT!r}; made by tt3d batch?)")
    return f


def config_of(f) -> dict:
    """The run's options (the ``config`` attribute); InputError if it is missing or not
    JSON (a hand-edited or damaged file)."""
    try:
        cfg = json.loads(f.attrs["config"])
    except (KeyError, ValueError, TypeError) as e:
        raise InputError(f.filename, f"damaged results file: its config attribute cannot be "
                                     f"read ({type(e).__name__})") from None
    if not isinstance(cfg, dict):
        raise InputError(f.filename, "damaged results file: its config is not a mapping")
    return cfg


#: attributes every finished frame's group holds
RECORD_ATTRS = ("index", "address", "status", "error", "sha256", "points", "valid_points",
                "scored_points", "obstacle_fraction", "threshold", "seconds_total", "record")


def damaged_file(path):
    """Whatever a hand-edited or damaged results file makes h5py or json raise (a group or
    attribute missing, a value of the wrong type) becomes one InputError naming it."""
    return reading(path, "damaged results file")


def finished(f, verify: bool = False) -> dict[int, str]:
    """index -> status ("ok", "failed" or "damaged") of every frame in the file. A frame
    whose attributes cannot be read is "damaged"; with ``verify``, so is an "ok" frame any
    of whose datasets cannot be read back (a damaged block: resume scores it again)."""
    g = f.get("results")
    if g is None:
        return {}
    out = {}
    for k in g:
        try:
            attrs = g[k].attrs
            status = str(attrs["status"])
            if verify and status == "ok" and not (all(a in attrs for a in RECORD_ATTRS)
                                                  and _readable(g[k])):
                status = "damaged"
        except Exception:  # h5py raises OSError, KeyError, RuntimeError for damaged data
            status = "damaged"
        out[int(k)] = status
    return out


def _readable(group) -> bool:
    """Whether every dataset below ``group`` reads back whole."""
    import h5py

    bad = []

    def visit(name, obj):
        if isinstance(obj, h5py.Dataset):
            try:
                obj[()]
            except Exception:
                bad.append(name)
                return True  # stop visiting
        return None

    try:
        group.visititems(visit)
    except Exception:
        return False
    return not bad


@dataclass(frozen=True)
class Packed:
    """An array compressed where it was computed (a worker), as HDF5 stores it: one chunk,
    shuffle then deflate. The client writes the bytes as they are (``write_direct_chunk``),
    so a cluster's many workers, not the one client, pay for compression."""

    shape: tuple
    dtype: str
    chunk: bytes


def pack(arr: np.ndarray) -> Packed | np.ndarray:
    """Compress ``arr`` as the results file stores it; tiny arrays stay as they are."""
    arr = np.ascontiguousarray(arr)
    if arr.size <= 16:
        return arr
    size = arr.dtype.itemsize
    shuffled = arr.reshape(-1).view(np.uint8).reshape(-1, size).T.tobytes()
    return Packed(arr.shape, arr.dtype.str, zlib.compress(shuffled, _COMPRESS["compression_opts"]))


def _dataset(g, name, arr):
    if isinstance(arr, Packed):
        ds = g.create_dataset(name, shape=arr.shape, dtype=np.dtype(arr.dtype),
                              chunks=arr.shape, **_COMPRESS)
        ds.id.write_direct_chunk((0,) * len(arr.shape), arr.chunk)
        return ds
    arr = np.asarray(arr)
    if arr.size > 16:
        return _dataset(g, name, pack(arr))
    return g.create_dataset(name, data=arr, track_times=False)


def write_frame(f, r, total: int) -> None:
    """Store one FrameResult (replacing an earlier attempt at the same frame)."""
    root = f.require_group("results")
    name = frame_name(r.index, total)
    if name in root:
        del root[name]
    g = root.create_group(name)
    rec = r.record
    a = g.attrs
    a["index"] = r.index
    a["address"] = r.address
    a["name"] = r.name
    a["timestamp"] = float(r.timestamp)
    a["status"] = r.status
    a["error"] = r.error
    a["sha256"] = r.sha256
    if getattr(r, "input_stat", ()):
        a["input_size"], a["input_mtime_ns"] = (int(v) for v in r.input_stat)
    for key in ("points", "valid_points", "scored_points"):
        a[key] = int(rec.get(key, 0))
    for key in ("obstacle_fraction", "threshold"):
        v = rec.get(key)
        a[key] = np.nan if v is None else float(v)
    a["record"] = json.dumps(rec)
    a["seconds"] = json.dumps(r.seconds)
    a["seconds_total"] = float(r.seconds_total)
    a["outputs"] = json.dumps(r.outputs)
    for key, arr in r.arrays.items():
        _dataset(g, key, arr)
    if r.map_score is not None:
        m = g.create_group("map")
        _dataset(m, "score", r.map_score).attrs["sidecar"] = json.dumps(r.map_sidecar)
        for key, arr in r.map_layers.items():
            _dataset(m, key, arr)
    if r.fuse_cells is not None:
        u = g.create_group("fuse")
        _dataset(u, "cells", r.fuse_cells)
        _dataset(u, "score", r.fuse_score)


class RunLock:
    """An exclusive lock on a results file for one run: ``.NAME.lock`` beside it, held with
    flock (released by the kernel when the process dies, so a killed run never blocks the
    next) and naming its holder. A second run on the same file is refused. The results
    file's missing folders are made first, as every writer makes them, and removed again
    (when still empty) if the run leaves no results file."""

    def __init__(self, results: Path):
        self.results = Path(results)
        self.path = self.results.with_name(f".{self.results.name}.lock")
        self.fd: int | None = None
        self.made: list[Path] = []

    def acquire(self) -> RunLock:
        import socket

        from tt3d.io.atomic import make_folders

        self.made = make_folders(self.path.parent)
        for _ in range(100):  # the holder may unlink the file between our open and lock
            try:
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            except OSError as e:
                raise OutputError(self.path, f"cannot write: {e.strerror or e}") from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                holder = os.pread(fd, 300, 0).decode(errors="replace").strip() or "unknown"
                os.close(fd)
                raise OutputError(self.results, f"in use by another tt3d batch ({holder}); "
                                                "wait for it to end, or stop it") from None
            try:
                same = os.fstat(fd).st_ino == os.stat(self.path).st_ino
            except FileNotFoundError:
                same = False
            if same:
                os.ftruncate(fd, 0)
                os.pwrite(fd, f"pid {os.getpid()} on {socket.gethostname()} since "
                              f"{time.strftime('%Y-%m-%d %H:%M:%S')}\n".encode(), 0)
                self.fd = fd
                return self
            os.close(fd)
        raise OutputError(self.path, "cannot take the run's lock")

    def release(self) -> None:
        if self.fd is None:
            return
        with contextlib.suppress(FileNotFoundError):
            self.path.unlink()
        os.close(self.fd)
        self.fd = None
        if not self.results.exists():
            from tt3d.io.atomic import remove_folders

            remove_folders(self.made)


class ResultsWriter:
    """Creates (or resumes) a results file and commits finished frames to it atomically.

    Only the client process writes; workers send their results back. ``done`` holds the
    indices already finished ok (skipped on resume).
    """

    def __init__(self, path: Path, config: dict, addresses: list[str],
                 timestamps: list[float], resume: bool = False, force: bool = False,
                 copy_each_commit: bool | None = None):
        from tt3d.io.mounts import readers_may_not_lock

        self.path = Path(path)
        self.copy_each_commit = (readers_may_not_lock(self.path.parent)
                                 if copy_each_commit is None else copy_each_commit)
        self.pending: list = []
        self.copy_seconds = 0.0
        self.shadow = self.path.with_name(f".{self.path.name}.shadow")
        self.prev = self.path.with_name(f".{self.path.name}.prev")
        self.total = len(addresses)
        self.lag: list = []
        self.done: set[int] = set()
        if self.path.suffix.lower() not in (".h5", ".hdf5"):
            raise OutputError(self.path, "the results file must end in .h5 or .hdf5")
        self.lock = RunLock(self.path).acquire()
        try:
            if resume and self.path.exists():
                self.done = self._resume(config, addresses)
            else:
                check_writable(self.path, force, streams=False)
                self._create(config, addresses, timestamps, force)
            self._fresh_shadow()
        except BaseException:
            self.lock.release()
            raise

    def _create(self, config, addresses, timestamps, force) -> None:
        import h5py

        with atomic_path(self.path, force) as tmp, h5py.File(tmp, "w", track_order=True) as f:
            f.attrs["format"] = FORMAT
            f.attrs["layout"] = LAYOUT
            f.attrs["tt3d_version"] = __version__
            f.attrs["created"] = time.strftime("%Y-%m-%dT%H:%M:%S%z")
            f.attrs["frames"] = self.total
            f.attrs["config"] = json.dumps(config, sort_keys=True)
            s = f.create_group("sequence")
            s.create_dataset("address", data=np.array(addresses, dtype=h5py.string_dtype()),
                             **_COMPRESS)
            s.create_dataset("timestamp", data=np.asarray(timestamps, np.float64), **_COMPRESS)
            f.create_group("results")

    def _resume(self, config, addresses) -> set[int]:
        with open_results(self.path) as f, damaged_file(self.path):
            old = config_of(f)
            if old != json.loads(json.dumps(config, sort_keys=True)):
                diff = sorted(k for k in set(old) | set(config) if old.get(k) != config.get(k))
                raise ParameterError(
                    f"{self.path}: made with other options ({', '.join(diff)} differ); "
                    "resume with the options of the first run, or start anew with --force")
            before = [a.decode() if isinstance(a, bytes) else str(a)
                      for a in f["sequence/address"][()]]
            if before != addresses:
                k = next((i for i, (a, b) in enumerate(zip(before, addresses)) if a != b),
                         min(len(before), len(addresses)))
                was = before[k] if k < len(before) else "nothing"
                now = addresses[k] if k < len(addresses) else "nothing"
                raise ParameterError(
                    f"{self.path}: the inputs are not the run's sequence ({len(before)} frames "
                    f"then, {len(addresses)} now; frame {k} was {was}, now {now})")
            return {i for i, s in finished(f, verify=True).items() if s == "ok"}

    def _fresh_shadow(self) -> None:
        """The shadow := a copy of the results file (also after a kill left it stale)."""
        for p in (self.prev, self.shadow):
            with contextlib.suppress(FileNotFoundError):
                p.unlink()
        t0 = time.monotonic()
        try:
            shutil.copyfile(self.path, self.shadow)
        except OSError as e:
            raise OutputError(self.shadow, f"cannot write: {e.strerror or e}") from None
        self.lag = []
        self.last_commit = time.monotonic()
        self.copy_seconds = self.last_commit - t0

    def _shadow_in_use(self) -> bool:
        """Does some reader still hold the shadow (a former results file) open? HDF5 readers
        take a shared lock; then the shadow must not be written in place."""
        fd = os.open(self.shadow, os.O_RDONLY)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            fcntl.flock(fd, fcntl.LOCK_UN)
            return False
        except OSError:
            return True
        finally:
            os.close(fd)

    def commit(self, results: list) -> None:
        """Make ``results`` part of the results file, all or none of them (where every commit
        copies the file, possibly later: see ``flush``)."""
        self.pending += list(results)
        if self.copy_each_commit:
            since = time.monotonic() - self.last_commit
            if since * COPY_SHARE < self.copy_seconds * (1 - COPY_SHARE):
                return  # gather more: the copy would take more than COPY_SHARE of the time
        self.flush()

    def flush(self) -> None:
        """Commit every result gathered so far."""
        import h5py

        results, self.pending = self.pending, []
        if not results:
            return
        try:
            if self.copy_each_commit or self._shadow_in_use():
                self._fresh_shadow()
            with h5py.File(self.shadow, "a", locking=False) as f:
                for r in self.lag + results:
                    write_frame(f, r, self.total)
            _fsync(self.shadow)
            if self.copy_each_commit:  # the former file is left to its readers, never reused
                os.replace(self.shadow, self.path)
            else:
                with contextlib.suppress(FileNotFoundError):
                    self.prev.unlink()
                try:
                    os.link(self.path, self.prev)
                except OSError:  # a filesystem without hard links: copy instead (slower)
                    shutil.copyfile(self.path, self.prev)
                os.replace(self.shadow, self.path)
                os.replace(self.prev, self.shadow)
            _fsync(self.path.parent)
        except (OSError, RuntimeError) as e:  # h5py raises RuntimeError on a full disk too
            raise OutputError(self.path, f"cannot write: {getattr(e, 'strerror', None) or e}"
                              ) from None
        self.lag = [] if self.copy_each_commit else results
        self.last_commit = time.monotonic()
        self.done.update(r.index for r in results if r.status == "ok")

    def close(self, release: bool = True) -> None:
        """The run is over (finished or stopped): only the results file remains (results not
        yet flushed are dropped); the lock is released too unless ``release`` is False (then
        call ``release()``)."""
        self.pending = []
        for p in (self.prev, self.shadow):
            with contextlib.suppress(FileNotFoundError):
                p.unlink()
        if release:
            self.release()

    def release(self) -> None:
        """Let other runs open the results file (after the run's summary files are out)."""
        self.lock.release()


def _fsync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
