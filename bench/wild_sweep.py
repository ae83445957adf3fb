"""Other projects' test files through tt3d, beside each format's reference reader.

    .venv/bin/python bench/wild_sweep.py FOLDER [--json out.json]

FOLDER holds the files (fetched from laspy's ``tests/data`` and PDAL's ``test/data``; not
shipped: tens of MB, their own licences). For each LAS/LAZ, PCD and PLY file: the reference
reader (laspy, pypcd4, plyfile) and ``tt3d.read``; then, where both read it, ``tt3d
convert`` to the same format and back. Classes: read right (points and coordinates equal,
every LAS dimension equal after convert), refused where the reference refuses too, refused
where the reference reads (a miss), read differently (a miss), not one line (a crash).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import traceback
from pathlib import Path

import numpy as np


class Refused(Exception):
    """The reference reader refused the file (its error, a hang, a giant allocation)."""


_POOL = None


def reference(path: Path, seconds: float = 30.0):
    """((N, 3) float64, a dict of LAS dimensions) of the reference reader, or Refused. It
    runs in a spawned child capped at 4 GB and ``seconds`` (some files make laspy allocate
    without end: PDAL's ``garbage_nVariableLength.las``); a child past it is replaced."""
    global _POOL
    import concurrent.futures as cf
    import multiprocessing

    if _POOL is None:
        _POOL = cf.ProcessPoolExecutor(1, multiprocessing.get_context("spawn"),
                                       initializer=_cap)
    try:
        kind, value = _POOL.submit(_reference_child, path).result(timeout=seconds)
    except (cf.TimeoutError, cf.process.BrokenProcessPool) as e:
        for p in list((_POOL._processes or {}).values()):
            p.kill()
        _POOL.shutdown(wait=False, cancel_futures=True)
        _POOL = None
        kind = "error"
        value = (f"no answer in {seconds:g} s (a hang or a giant allocation)"
                 if isinstance(e, cf.TimeoutError) else "the reader's process died")
    return Refused(value) if kind == "error" else value


def _cap() -> None:
    import resource

    resource.setrlimit(resource.RLIMIT_AS, (4 << 30, 4 << 30))


def _reference_child(path: Path):
    got = _reference(path)
    if isinstance(got, BaseException):
        return "error", f"{type(got).__name__}: {got}".splitlines()[0][:160]
    return "ok", got


def _reference(path: Path):
    """(N, 3) float64 of the reference reader, a dict of LAS dimensions, or an exception."""
    suffix = path.suffix.lower()
    try:
        if suffix in (".las", ".laz"):
            import laspy

            las = laspy.read(path)
            dims = {d: np.asarray(las[d]) for d in las.point_format.dimension_names
                    if d not in ("X", "Y", "Z")}
            return np.c_[las.x, las.y, las.z], dims
        if suffix == ".pcd":
            import pypcd4

            pc = pypcd4.PointCloud.from_path(path)
            names = {n.lower(): n for n in pc.fields}
            return np.c_[[pc.pc_data[names[a]] for a in "xyz"]].T.astype(np.float64), {}
        from plyfile import PlyData

        v = PlyData.read(str(path))["vertex"]
        return np.c_[v["x"], v["y"], v["z"]].astype(np.float64), {}
    except BaseException as e:  # noqa: BLE001 - the reference's refusal, whatever it is
        if isinstance(e, KeyboardInterrupt):
            raise
        return e


def ours(path: Path):
    import tt3d

    try:
        return tt3d.read(path)
    except tt3d.TT3DError as e:
        return e


def classify(path: Path) -> tuple[str, str]:
    import tt3d

    ref = reference(path)
    try:
        got = ours(path)
    except BaseException as e:  # noqa: BLE001
        return "crash", f"{type(e).__name__}: {e}".splitlines()[0][:160]
    if isinstance(got, Exception):
        if isinstance(ref, Refused):
            return "refused, reference too", str(got)[:160]
        return "refused, reference reads", str(got)[:160]
    if isinstance(ref, Refused):
        return "read, reference refuses", str(ref)[:160]
    xyz, dims = ref
    mine = got.xyz.reshape(-1, 3)
    if len(mine) != len(xyz):
        return "read differently", f"{len(mine)} points, reference {len(xyz)}"
    ok = np.isfinite(xyz).all(axis=1)
    tol = 0 if path.suffix.lower() in (".las", ".laz") else 1e-6
    if not np.allclose(mine[ok], xyz[ok], rtol=tol, atol=tol):
        return "read differently", "coordinates differ"
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / f"c{path.suffix.lower()}"
        try:
            tt3d.write(out, got)
        except tt3d.TT3DError as e:
            return "convert refused", str(e)[:160]
        except BaseException as e:  # noqa: BLE001
            return "crash", f"convert: {type(e).__name__}: {e}".splitlines()[0][:160]
        back = reference(out)
        if isinstance(back, Refused):
            return "convert unreadable", str(back)[:160]
        bxyz, bdims = back
        if len(bxyz) != len(xyz):
            return "convert dropped points", f"{len(bxyz)} of {len(xyz)}"
        lost = [d for d, v in dims.items() if d not in bdims or not np.array_equal(
            bdims[d], v, equal_nan=v.dtype.kind == "f")]
        if lost:
            return "convert changed dimensions", ", ".join(lost)[:160]
    return "read right", ""


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("folder", type=Path)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args(argv)
    import logging

    logging.getLogger("tt3d").setLevel(logging.ERROR)
    rows = []
    for path in sorted(p for p in args.folder.iterdir()
                       if p.suffix.lower() in (".las", ".laz", ".pcd", ".ply")):
        try:
            cls, why = classify(path)
        except BaseException:  # noqa: BLE001
            cls, why = "crash", traceback.format_exc().splitlines()[-1][:160]
        why = why.replace(f"{path.parent}/", "")
        rows.append({"file": path.name, "class": cls, "detail": why})
        print(f"{cls:28s} {path.name}  {why}", flush=True)
    counts: dict = {}
    for r in rows:
        counts[r["class"]] = counts.get(r["class"], 0) + 1
    print(json.dumps(counts, indent=1))
    if args.json:
        args.json.write_text(json.dumps({"counts": counts, "files": rows}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
