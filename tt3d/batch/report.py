"""What a results file holds, for people: the summary, a per-frame CSV, a plot along the
sequence and the maps (``tt3d report``; ``tt3d batch`` writes the CSV and the plot too)."""

from __future__ import annotations

import csv
import io as _io
import json
from pathlib import Path

import numpy as np

from tt3d.batch.fuse import FUSED_MAPS
from tt3d.batch.results import config_of, damaged_file, finished, open_results
from tt3d.io.atomic import atomic_path, check_folder

CSV_COLUMNS = ("frame", "address", "status", "points", "valid_points", "obstacle_fraction",
               "seconds", "error")


def frame_rows(f, verify: bool = False):
    """One dict per finished frame, in sequence order (CSV_COLUMNS). A frame whose record
    or (with ``verify``) data cannot be read is a row of status "damaged"."""
    g = f["results"]
    states = finished(f, verify)
    addresses = f["sequence/address"]
    for name in sorted(g, key=int):
        row = None
        if states[int(name)] != "damaged":
            try:
                a = g[name].attrs
                row = {"frame": int(a["index"]), "address": str(a["address"]),
                       "status": str(a["status"]), "points": int(a["points"]),
                       "valid_points": int(a["valid_points"]),
                       "obstacle_fraction": float(a["obstacle_fraction"]),
                       "seconds": float(a["seconds_total"]), "error": str(a["error"])}
            except Exception:  # a record with a key missing or mangled (hand-edited)
                row = None
        if row is None:
            try:
                address = addresses[int(name)]
                address = address.decode() if isinstance(address, bytes) else str(address)
            except Exception:
                address = ""
            row = {"frame": int(name), "address": address, "status": "damaged",
                   "points": 0, "valid_points": 0, "obstacle_fraction": float("nan"),
                   "seconds": 0.0, "error": "damaged in the results file: its record or "
                                            "data cannot be read back (tt3d batch --resume "
                                            "scores it again)"}
        yield row


def frame_key(f, row) -> str:
    """The group name of a row's frame."""
    from tt3d.batch.results import frame_name

    return frame_name(row["frame"], int(f.attrs["frames"]))


def summary(path) -> dict:
    """Counts, failures, per-frame time and obstacle fraction of a results file."""
    with open_results(path) as f, damaged_file(path):
        total = int(f.attrs["frames"])
        rows = list(frame_rows(f, verify=True))
        ok = [r for r in rows if r["status"] == "ok"]
        fractions = np.array([r["obstacle_fraction"] for r in ok], float)
        seconds = np.array([r["seconds"] for r in ok], float)
        fused = [r["frame"] for r in ok if "fuse" in f["results"][frame_key(f, r)]]
        return {
            "results": str(path), "tt3d_version": str(f.attrs["tt3d_version"]),
            "created": str(f.attrs["created"]), "frames": total, "ok": len(ok),
            "failed": sum(r["status"] == "failed" for r in rows),
            "damaged": sum(r["status"] == "damaged" for r in rows),
            "missing": total - len(rows), "fused_frames": len(fused),
            "points": int(sum(r["points"] for r in rows)),
            "obstacle_fraction": _stats(fractions),
            "seconds_per_frame": _stats(seconds),
            "failures": [{"frame": r["frame"], "address": r["address"], "error": r["error"]}
                         for r in rows if r["status"] in ("failed", "damaged")],
            "config": config_of(f),
        }


def _stats(x: np.ndarray) -> dict | None:
    x = x[np.isfinite(x)]
    if not len(x):
        return None
    return {"median": float(np.median(x)), "mean": float(x.mean()), "min": float(x.min()),
            "max": float(x.max())}


def plan_report(results, csv=None, plot=None, fuse_map=None, maps=None, frames=None,
                force: bool = False, map_suffix: str = ".png") -> None:
    """Check every file ``tt3d report`` would write before writing any: none may be the
    results file or another output, none may exist without ``force``; map names come from
    the results file and must be plain, distinct file names."""
    from tt3d.errors import ParameterError
    from tt3d.io.mapfiles import map_paths
    from tt3d.io.plan import check_plan

    outputs = [p for p in (csv, plot) if p is not None]
    for name, p, kinds in (("plot", plot, (".png",)), ("fuse_map", fuse_map, FUSED_MAPS)):
        if p is not None and Path(p).suffix.lower() not in kinds:
            raise ParameterError(name, f"must be a {' or '.join(kinds)} path, got {str(p)!r}")
    if fuse_map is not None:
        outputs += list(map_paths(fuse_map))
    if maps is not None:
        check_folder(maps)
        for name in map_names(results, frames):
            outputs += list(map_paths(Path(maps) / f"{name}.tt3d.map{map_suffix}"))
    check_plan(outputs, [results], force)


def map_names(results, frames=None) -> list[str]:
    """The file names ``write_maps`` gives the stored maps (frames: only these indices);
    InputError for a name that is not a plain file name (a hand-edited file: ``../x``)."""
    from tt3d.errors import InputError

    names = []
    with open_results(results) as f, damaged_file(results):
        for key in sorted(f["results"], key=int):
            g = f["results"][key]
            if "map" not in g or (frames is not None and int(g.attrs["index"]) not in frames):
                continue
            name = str(g.attrs.get("name", key))
            if not name or name in (".", "..") or "/" in name or "\\" in name or "\0" in name:
                raise InputError(results, f"frame {key} has the name {name!r}, not a plain "
                                          "file name")
            names.append(name)
    return names


def write_csv(path, out: Path, force: bool = False) -> Path:
    """The per-frame CSV: frame, address, status, points, valid points, obstacle fraction,
    seconds, error."""
    buf = _io.StringIO()
    w = csv.DictWriter(buf, CSV_COLUMNS, lineterminator="\n")
    w.writeheader()
    with open_results(path) as f, damaged_file(path):
        for row in frame_rows(f):
            row["obstacle_fraction"] = "" if not np.isfinite(row["obstacle_fraction"]) else \
                f"{row['obstacle_fraction']:.6f}"
            row["seconds"] = f"{row['seconds']:.4f}"
            w.writerow(row)
    with atomic_path(Path(out), force) as tmp:
        tmp.write_text(buf.getvalue())
    return Path(out)


def write_plot(path, out: Path, force: bool = False) -> Path:
    """PNG: obstacle fraction and compute time per frame along the sequence; failed frames
    marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with open_results(path) as f, damaged_file(path):
        rows = list(frame_rows(f))
        total = int(f.attrs["frames"])
    idx = np.array([r["frame"] for r in rows], int)
    ok = np.array([r["status"] == "ok" for r in rows], bool)
    frac = np.array([r["obstacle_fraction"] for r in rows], float)
    sec = np.array([r["seconds"] for r in rows], float)
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(9, 5), sharex=True, layout="constrained")
    style = {"lw": 0.8} if ok.sum() > 200 else {"lw": 0.8, "marker": ".", "ms": 4}
    a1.plot(idx[ok], 100 * frac[ok], color="#b40426", **style)
    a1.set_ylabel("obstacle fraction, %")
    a2.plot(idx[ok], 1e3 * sec[ok], color="#3b4cc0", **style)
    a2.set_ylabel("compute, ms / frame")
    a2.set_xlabel("frame")
    for a in (a1, a2):
        a.grid(alpha=0.3)
        for i in idx[~ok]:
            a.axvline(i, color="k", alpha=0.4, lw=0.8)
    a1.set_title(f"{Path(path).name}: {ok.sum()} of {total} frames scored, {(~ok).sum()} "
                 "failed (grey lines)", fontsize=10)
    a2.set_xlim(-0.5, max(total - 0.5, 0.5))
    with atomic_path(Path(out), force) as tmp:
        fig.savefig(tmp, format="png", dpi=100)
    plt.close(fig)
    return Path(out)


def write_maps(path, folder: Path, force: bool = False, frames=None,
               map_suffix: str = ".png") -> list[Path]:
    """Each ok frame's stored map as ``<name>.tt3d.map<map_suffix>`` in ``folder`` (.png
    with its .npy and .json, .yaml, .tif, .npz); ``frames``: only these indices."""
    from tt3d.errors import OutputError
    from tt3d.io.mapfiles import write_map
    from tt3d.maps import TopDownMap

    folder = Path(folder)
    check_folder(folder)
    names = map_names(path, frames)
    if len(set(names)) != len(names):
        dup = next(n for n in names if names.count(n) > 1)
        raise OutputError(folder / f"{dup}.tt3d.map{map_suffix}", "two frames have this name")
    written = []
    with open_results(path) as f, damaged_file(path):
        g = f["results"]
        for name in sorted(g, key=int):
            frame = g[name]
            if frames is not None and int(frame.attrs["index"]) not in frames:
                continue
            if "map" not in frame:
                continue
            side = json.loads(frame["map/score"].attrs["sidecar"])
            layers = {k: v[()] for k, v in frame["map"].items() if k != "score"}
            topdown = TopDownMap.from_sidecar(frame["map/score"][()], side, layers)
            stem = str(frame.attrs.get("name", name))
            written += write_map(folder / f"{stem}.tt3d.map{map_suffix}", topdown, force)
    return written


def write_fused(path, png: Path, force: bool = False, rule: str = "majority") -> dict | None:
    """The fused world map (PNG + structured NPY + JSON), or None if no frame has fuse data."""
    from tt3d.batch.fuse import fuse_record, fuse_results
    from tt3d.io.mapfiles import write_map

    with open_results(path) as f, damaged_file(path):
        fused = fuse_results(f, rule)
    if fused is None:
        return None
    outputs = write_map(Path(png), fused, force)
    return fuse_record(fused) | {"outputs": [str(p) for p in outputs]}


def statuses(path) -> dict[int, str]:
    with open_results(path) as f, damaged_file(path):
        return finished(f)
