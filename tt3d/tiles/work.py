"""A tiled run's work folder (``OUT/.tt3d-tiles``): what survives a killed run.

- ``run.json``: the run's fingerprint (inputs, parameters, the whole cloud's parameters,
  the tile grid); a resumed run must match it;
- ``buckets/``: each tile's core and halo points as raw records (``RECORD``), written by the
  index pass; ``indexed`` marks that pass complete; ``bare_earth.npz``: the whole cloud's
  bare earth (method terrain, ``tt3d.engine.bare``), written by that pass;
- ``results/<i>_<j>.npy``: a tile's results, one row per core point (its input, its index
  there, its results; ``result_dtype``), written to a temporary file, synced, then renamed:
  a tile whose file exists is complete, any other is scored again (a killed run leaves at
  most a temporary file, which is ignored);
- ``lock``: held (flock) while a run uses the folder.

Results are kept by tile, not by input: the writer gathers an input's points from the tiles
that hold them (``tiles_of`` from the index pass), so no file or map grows with the cloud.

Everything but the final outputs lives here; the folder is removed when the run ends.
"""

from __future__ import annotations

import fcntl
import functools
import json
import os
import shutil
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from tt3d.errors import OutputError

if TYPE_CHECKING:
    from tt3d.engine.bare import BareEarth

RECORD = np.dtype([("xyz", "<f8", (3,)), ("src", "<i4"), ("idx", "<i8")])
NAME = ".tt3d-tiles"


def result_dtype(tau: int, parts: tuple) -> np.dtype:
    """One core point's row: its input and index there, score (float64: labels come from
    it), normal, tau (``tau`` scales, method paper) and the terrain parts (float32, as every
    writer stores them)."""
    fields = [("src", "<i4"), ("idx", "<i8"), ("score", "<f8"), ("normal", "<f4", (3,))]
    if tau:
        fields.append(("tau", "<f4", (tau, 3)))
    return np.dtype(fields + [(p, "<f4") for p in parts])


def _writes(method):
    """A WorkFolder method whose OSError (a full disk, a read-only folder) becomes one
    OutputError naming the work folder."""
    @functools.wraps(method)
    def wrapped(self, *args, **kw):
        try:
            return method(self, *args, **kw)
        except OSError as e:
            raise OutputError(self.root, f"cannot write the work folder: "
                                         f"{e.strerror or e}") from None
    return wrapped


class WorkFolder:
    """The work folder at ``root``; ``open`` takes its lock."""

    def __init__(self, root: Path):
        self.root = Path(root)
        self.buckets = self.root / "buckets"
        self.results = self.root / "results"
        self._lock = None

    @_writes
    def open(self, fingerprint: dict, resume: bool) -> bool:
        """Lock the folder and bind it to this run; True if it holds an earlier run's
        work (``resume``), which must have the same fingerprint. Without ``resume`` an
        existing folder is an error (it would be lost)."""
        made = not self.root.exists()
        self.root.mkdir(parents=True, exist_ok=True)
        self._lock = open(self.root / "lock", "a")
        try:  # the lock first: a run under way is told so, whatever else the folder holds
            fcntl.flock(self._lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            self.close(remove=False)
            raise OutputError(self.root, "another tiled run is using this folder; wait "
                                         "for it to end") from None
        existed = (self.root / "run.json").exists()
        try:
            if existed and not resume:
                raise OutputError(self.root, "holds the work of an unfinished tiled run: "
                                             "--resume to finish it, or remove the folder")
            self._bind(fingerprint, existed)
        except BaseException:
            self.close(remove=made)  # a folder this run made and could not use goes
            raise
        return existed

    def _bind(self, fingerprint: dict, existed: bool) -> None:
        if existed:
            before = json.loads((self.root / "run.json").read_text())
            if before != json.loads(json.dumps(fingerprint)):
                changed = sorted(k for k in set(before) | set(fingerprint)
                                 if before.get(k) != json.loads(json.dumps(fingerprint.get(k))))
                raise OutputError(self.root, f"--resume: this run differs from the one "
                                             f"that made the folder ({', '.join(changed)})")
        else:
            tmp = self.root / "run.json.tmp"
            tmp.write_text(json.dumps(fingerprint, indent=1))
            os.replace(tmp, self.root / "run.json")

    # --- the index pass -------------------------------------------------------------
    @property
    def indexed(self) -> bool:
        return (self.root / "indexed").exists()

    @_writes
    def start_index(self) -> None:
        shutil.rmtree(self.buckets, ignore_errors=True)
        self.buckets.mkdir(parents=True)

    def bucket(self, key, part: str) -> Path:
        return self.buckets / f"{key[0]}_{key[1]}.{part}"

    @_writes
    def append(self, key, part: str, records: np.ndarray) -> None:
        with open(self.bucket(key, part), "ab") as f:  # (tofile loses the errno)
            f.write(np.ascontiguousarray(records).view(np.uint8))

    @_writes
    def finish_index(self, info: dict) -> None:
        """Mark the index pass complete (the buckets are synced first)."""
        for p in self.buckets.iterdir():
            with open(p, "rb") as f:
                os.fsync(f.fileno())
        tmp = self.root / "indexed.tmp"
        tmp.write_text(json.dumps(info))
        os.replace(tmp, self.root / "indexed")

    def index_info(self) -> dict:
        return json.loads((self.root / "indexed").read_text())

    @_writes
    def save_bare(self, bare: BareEarth) -> None:
        """The whole cloud's bare earth (method terrain), synced, before ``finish_index``."""
        _write_synced(self.root / "bare_earth.npz", self.root / "bare_earth.tmp.npz",
                      lambda f: np.savez(f, **bare.arrays()))

    def load_bare(self) -> BareEarth | None:
        """The bare earth ``save_bare`` wrote, or None (not method terrain, or a folder an
        older tt3d indexed)."""
        from tt3d.engine.bare import BareEarth

        path = self.root / "bare_earth.npz"
        if not path.exists():
            return None
        with np.load(path) as a:
            return BareEarth.from_arrays(a)

    def tile_keys(self) -> list[tuple]:
        keys = {tuple(int(v) for v in p.stem.split("_")) for p in self.buckets.glob("*.core")}
        return sorted(keys)

    def tile_points(self, key) -> tuple[np.ndarray, int]:
        """(records of the core then the halo, core count)."""
        core = np.fromfile(self.bucket(key, "core"), RECORD)
        halo_path = self.bucket(key, "halo")
        halo = np.fromfile(halo_path, RECORD) if halo_path.exists() else core[:0]
        return np.concatenate([core, halo]), len(core)

    # --- results --------------------------------------------------------------------
    def result_path(self, key) -> Path:
        return self.results / f"{key[0]}_{key[1]}.npy"

    @_writes
    def save_result(self, key, rows: np.ndarray) -> None:
        """A tile's result rows, atomically (temporary file, sync, rename)."""
        path = self.result_path(key)
        path.parent.mkdir(exist_ok=True)
        _write_synced(path, path.with_suffix(".tmp"), lambda f: np.save(f, rows))

    def load_result(self, key) -> np.ndarray:
        return np.load(self.result_path(key))

    def done(self) -> set:
        """The tiles whose results are on disk."""
        if not self.results.exists():
            return set()
        return {tuple(int(v) for v in p.stem.split("_")) for p in self.results.glob("*.npy")}

    def close(self, remove: bool) -> None:
        if remove:
            shutil.rmtree(self.root, ignore_errors=True)
        if self._lock is not None:
            self._lock.close()
            self._lock = None


def _write_synced(path: Path, tmp: Path, write) -> None:
    """``write(f)`` into ``tmp`` opened for binary writing, synced, then renamed to
    ``path``: the file is whole or not there."""
    with open(tmp, "wb") as f:
        write(f)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
