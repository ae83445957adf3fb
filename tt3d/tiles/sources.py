"""The inputs of a tiled run, read in chunks: LAS/LAZ through laspy's chunk reader, NPY
memory-mapped, any other format whole (one chunk). A chunk is (first flat index, (K, 3)
float64 points, NaN rows invalid), in the order ``tt3d.read`` gives the points, so a
point's flat index in its file is the same in every pass and in the written output."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tt3d.errors import InputError

CHUNK = 1_000_000  # points per chunk read
_LAS = {".las", ".laz"}


@dataclass(frozen=True)
class Source:
    """One input file: its path, kind ("las", "npy" or "whole"), point count (flat, invalid
    points included), coordinate system and sensor origin (3,); ``stamp`` its size and
    modification time when the run opened it (``file_stamp``)."""

    path: Path
    kind: str
    count: int
    crs: str | None
    origin: tuple
    stamp: tuple = ()

    def chunks(self, size: int = CHUNK) -> Iterator[tuple[int, np.ndarray]]:
        """(start, (K, 3) float64) for consecutive chunks of at most ``size`` points."""
        if self.kind == "las":
            yield from _las_chunks(self.path, size)
        elif self.kind == "npy":
            arr = np.load(self.path, mmap_mode="r")
            flat = arr.reshape(-1, 3)
            for s in range(0, len(flat), size):
                yield s, np.asarray(flat[s:s + size], np.float64)
        else:
            from tt3d import io

            yield 0, io.load(self.path).xyz.reshape(-1, 3)

    def fingerprint(self) -> dict:
        """What identifies the file for a resumed run: its path, size, point count and the
        sha256 of its bytes (a file rewritten with the same size and time is another)."""
        from tt3d.batch.work import file_digest

        try:
            digest = file_digest(self.path)
        except OSError as e:
            raise InputError(self.path, f"cannot read: {e.strerror or e}") from None
        return {"path": str(self.path.resolve()), "bytes": self.path.stat().st_size,
                "sha256": digest, "points": self.count}


def file_stamp(path: Path) -> tuple[int, int]:
    """(bytes, modification time in ns) of ``path``: a file rewritten since differs."""
    st = Path(path).stat()
    return st.st_size, st.st_mtime_ns


def open_source(path: Path) -> Source:
    """The Source of ``path``, stamped (``file_stamp``); InputError naming the file if it
    cannot be tiled."""
    from dataclasses import replace

    path = Path(path)
    if not path.is_file():
        raise InputError(path, "no such file")
    return replace(_opened(path), stamp=file_stamp(path))


def _opened(path: Path) -> Source:
    suffix = path.suffix.lower()
    if suffix in _LAS:
        return _las_source(path)
    if suffix == ".npy":
        try:
            arr = np.load(path, mmap_mode="r")
        except (ValueError, OSError) as e:
            raise InputError(path, f"not a readable NPY file: {e}") from None
        if arr.ndim not in (2, 3) or arr.shape[-1] != 3 or arr.dtype.kind != "f":
            raise InputError(path, f"a tiled NPY input holds (N, 3) or (H, W, 3) floats, "
                                   f"not {arr.shape} {arr.dtype}")
        return Source(path, "npy", int(np.prod(arr.shape[:-1])), None, (0.0, 0.0, 0.0))
    from tt3d import io

    cloud = io.load(path)
    return Source(path, "whole", cloud.size, cloud.crs, tuple(float(v) for v in cloud.origin))


def _las_source(path: Path) -> Source:
    import laspy

    from tt3d.io import las as las_io

    try:
        las_io.check_header(path, laspy)  # io.load's checks of counts, scales, offsets
        with laspy.open(path) as r:
            h = r.header
            count = int(h.point_count)
            extra = set(h.point_format.extra_dimension_names)
    except (laspy.errors.LaspyException, ValueError, OSError) as e:
        raise InputError(path, f"not a readable LAS/LAZ file: {str(e).splitlines()[0]}") \
            from None
    if "tt3d_index" in extra:
        raise InputError(path, "holds an organized or partly invalid cloud written by tt3d "
                               "(tt3d_index): a tiled run takes flat point sets")
    origin = tuple(float(v) for v in las_io.own_record(h.vlrs).get("origin", (0, 0, 0)))
    return Source(path, "las", count, las_io.crs_of(h.vlrs), origin)


def _las_chunks(path: Path, size: int):
    import laspy

    from tt3d.io.las import codec_errors, lazrs_errors

    start = 0
    # LAZ 1.4 (point formats 6-10) decompresses only the layers asked for: coordinates
    only = laspy.DecompressionSelection.XY_RETURNS_CHANNEL | laspy.DecompressionSelection.Z
    try:
        with laspy.open(path, decompression_selection=only) as r:
            chunks = iter(r.chunk_iterator(size))
            while True:
                with codec_errors(path):
                    ch = next(chunks, None)
                if ch is None:
                    return
                xyz = np.c_[np.asarray(ch.x), np.asarray(ch.y), np.asarray(ch.z)]
                yield start, xyz.astype(np.float64)
                start += len(xyz)
    except (laspy.errors.LaspyException, ValueError, *lazrs_errors()) as e:
        raise InputError(path, f"not a readable LAS/LAZ file: {str(e).splitlines()[0]}") \
            from None
