"""One input of a tiled run written with its results (``write_input``: the client or a
local worker runs it, as soon as every tile holding the input's points is scored).

The job names files, not arrays: the input, its output and the result files of its tiles
(``tt3d.tiles.work``), so that it costs nothing to send; what comes back is the counts and,
for the mosaic, the input's valid points and scores (the client adds them in input order,
so the mosaic does not depend on which write finished first).
"""

from __future__ import annotations

import logging
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tt3d.engine.whole import WholeCloud
from tt3d.errors import InputError
from tt3d.params import ScoreParams

PARTS = ("slope_deg", "step_m", "support_m", "overhead")


@dataclass(frozen=True)
class WriteJob:
    """Input ``k`` (``source``, whose header said ``count`` points) written to ``out`` with
    the results gathered from the tiles' result files ``tiles``; labels at ``threshold``.
    ``whole`` without its bare earth (not needed here). ``for_mosaic``: send back the
    valid points and scores. ``stamp``: the source's ``file_stamp`` when the run opened it;
    a source changed since is refused, not written with another file's scores."""

    k: int
    source: Path
    count: int
    out: Path
    tiles: tuple
    whole: WholeCloud
    params: ScoreParams
    threshold: float
    for_mosaic: bool
    stamp: tuple = ()

    @property
    def key(self) -> tuple:
        """What the pools' timer and failures name it by."""
        return ("writing", str(self.source))

    def run(self) -> Written:
        return write_input(self)


@dataclass(frozen=True)
class Written:
    """What writing input ``k`` gave: the file, how many of its points were scored and how
    many are obstacles, the writer's notes, and (``for_mosaic``) its (V, 3) valid points
    and (V,) scores, else None."""

    k: int
    path: str
    scored: int
    obstacles: int
    notes: tuple
    xyz: np.ndarray | None
    score: np.ndarray | None


def write_input(job: WriteJob) -> Written:
    """Load the input, gather its points' results from its tiles, write it atomically
    (``tt3d.io.save``, replacing: the run planned every output first)."""
    from tt3d import io
    from tt3d.tiles.sources import file_stamp

    if job.stamp and file_stamp(job.source) != tuple(job.stamp):
        raise InputError(job.source, "changed during the run (its size or modification time "
                                     "differs from when the run began): not written with "
                                     "the old points' scores; run again")
    cloud = io.load(job.source)
    if cloud.size != job.count:
        raise InputError(job.source, f"changed during the run ({job.count} points, now "
                                     f"{cloud.size})")
    rows = [np.load(p) for p in job.tiles]
    result = gathered(cloud, job.k, rows, job.whole, job.params, job.threshold)
    with _notes() as notes:
        io.save(job.out, cloud, result, None, True)
    xyz = score = None
    if job.for_mosaic:  # the points a map decides its cells from, as an untiled map's
        from tt3d.frame import below_clearance

        valid = below_clearance(result).reshape(-1)
        xyz = cloud.xyz.reshape(-1, 3)[valid]
        score = result.score.reshape(-1)[valid]
    return Written(job.k, str(job.out), int((result.label >= 0).sum()),
                   int((result.label == 1).sum()), tuple(notes), xyz, score)


def gathered(cloud, k: int, tile_rows, whole: WholeCloud, params: ScoreParams,
             threshold: float):
    """Input k's ScoreResult (arrays of the cloud's shape) from the result rows
    (``tt3d.tiles.work.result_dtype``) of the tiles that hold it."""
    from tt3d.engine.score import assemble

    m = int(cloud.valid.sum())
    flat = np.full(cloud.size, -1)  # a flat index's row among the valid points
    flat[cloud.valid.reshape(-1)] = np.arange(m)
    score, normals = np.full(m, np.nan), np.full((m, 3), np.nan)
    tau = np.full((2 if params.method == "paper" else 0, m, 3), np.nan)
    parts = {p: np.full(m, np.nan) for p in PARTS} if params.method == "terrain" else {}
    for rows in tile_rows:
        rows = rows[rows["src"] == k]
        at = flat[rows["idx"]]
        score[at], normals[at] = rows["score"], rows["normal"]
        if len(tau):
            tau[:, at] = np.moveaxis(rows["tau"], 1, 0)
        for p in parts:
            parts[p][at] = rows[p]
    return assemble(cloud.valid, params, whole, threshold, score, normals, tau, parts)


@contextmanager
def _notes():
    """Collects what a writer tells the logger ``tt3d`` (``tt3d.io.save``'s notes) instead
    of showing it (its own handlers are set aside meanwhile), so that a worker's notes reach
    the client, which tells them where the user sees them."""
    logger = logging.getLogger("tt3d")
    got: list = []
    kept = logger.handlers, logger.propagate
    logger.handlers, logger.propagate = [_Into(got)], False
    try:
        yield got
    finally:
        logger.handlers, logger.propagate = kept


class _Into(logging.Handler):
    def __init__(self, into: list):
        super().__init__(logging.WARNING)
        self.into = into

    def emit(self, record) -> None:
        self.into.append(record.getMessage())
