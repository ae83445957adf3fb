"""One frame, end to end: load -> score -> write cloud and map. The CLI's ``score`` tool."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tt3d import io
from tt3d.errors import OutputError
from tt3d.io import mapfiles
from tt3d.io.atomic import check_writable
from tt3d.io.options import ReadOptions
from tt3d.params import ScoreParams


@dataclass(frozen=True)
class MapOptions:
    """cell : metres. up : (3,) unit vector or None to fit the dominant plane."""

    cell: float = 0.05
    up: np.ndarray | None = None


def default_outputs(src: Path, output: Path | None, map_png: Path | None, want_map: bool):
    """Output paths: given ones, else ``<stem>.tt3d.ply`` and ``<stem>.tt3d.map.png``
    beside the input."""
    from tt3d.io.rosbag import split_address

    src, topic = split_address(str(src))
    stem = src.name[: -len(src.suffix)] if src.suffix else src.name
    if topic:  # BAG:TOPIC -> BAG-stem_topic
        stem = f"{stem}_{topic.strip('/').replace('/', '_')}"
    out = Path(output) if output is not None else src.with_name(f"{stem}.tt3d.ply")
    png = None
    if want_map:
        png = Path(map_png) if map_png is not None else src.with_name(f"{stem}.tt3d.map.png")
    return out, png


def check_outputs(out: Path, png: Path | None, force: bool) -> None:
    """Fail before any work if an output exists (without ``force``) or cannot be written."""
    io.format_of(out, io.WRITERS)
    check_writable(out, force)
    if png is not None:
        if png.suffix.lower() != ".png":
            raise OutputError(png, "the map must be a .png path")
        mapfiles.check_map_writable(png, force)


def score_file(src: Path, out: Path, png: Path | None, params: ScoreParams,
               map_options: MapOptions = MapOptions(), fmt: str | None = None,
               force: bool = False, read: ReadOptions | None = None) -> dict:
    """Score ``src`` and write ``out`` (and the map); return the run record (JSON-ready)."""
    from tt3d.engine.score import score_cloud
    from tt3d.maps import top_down_map

    params.validate()
    check_outputs(out, png, force)
    seconds: dict[str, float] = {}
    t0 = time.perf_counter()
    cloud = io.load(src, fmt, read)
    seconds["load"] = time.perf_counter() - t0
    result = score_cloud(cloud, params)
    seconds.update(result.timings)
    outputs = []
    t0 = time.perf_counter()
    io.save(out, cloud, result, force=force)
    seconds["write"] = time.perf_counter() - t0
    outputs.append(str(out))
    map_info = None
    if png is not None and int(result.valid.sum()) >= 3:
        t0 = time.perf_counter()
        topdown = top_down_map(cloud.xyz, result.score, result.valid, cloud.origin,
                               result.threshold, map_options.cell, map_options.up)
        seconds["map"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        outputs += [str(p) for p in mapfiles.write_map(png, topdown, force)]
        seconds["write"] += time.perf_counter() - t0
        map_info = {"shape": list(topdown.score.shape), "cell_m": topdown.cell,
                    "up": topdown.frame.up.tolist(), "up_from": topdown.frame.method}
    io_stages = ("load", "write")
    return {
        "input": str(src), "format": io.input_format(src, fmt),
        "points": cloud.size, "shape": list(cloud.shape),
        "valid_points": int(result.valid.sum()),
        "scored_points": int((result.label >= 0).sum()),
        "scales": list(result.scales) if params.radii is None else None,
        "radii": list(result.radii), "normals": params.normals,
        "threshold": _num(result.threshold), "obstacle_fraction": _num(result.obstacle_fraction),
        "seconds": seconds,
        "compute_s": sum(v for k, v in seconds.items() if k not in io_stages),
        "outputs": outputs, "map": map_info, "params": result.params_record(),
        **dict(cloud.meta),
    }


def describe(src: Path, fmt: str | None = None, read: ReadOptions | None = None) -> dict:
    """``tt3d info``: what a file holds (for a ROS bag without a topic: its topics)."""
    from tt3d.io import rosbag

    bag, topic = rosbag.split_address(str(src))
    if topic is None and (read is None or read.topic is None) and \
            io.format_of(bag, io.READERS, fmt) == "rosbag":
        return {"input": str(src), "format": "rosbag", "topics": rosbag.topics(bag)}
    cloud = io.load(src, fmt, read)
    valid = cloud.valid
    pts = cloud.xyz[valid]
    bounds = [pts.min(axis=0).tolist(), pts.max(axis=0).tolist()] if len(pts) else None
    return {
        "input": str(src), "format": io.input_format(src, fmt),
        "points": cloud.size, "shape": list(cloud.shape), "organized": cloud.organized,
        "valid": int(valid.sum()), "invalid": int(cloud.size - valid.sum()),
        "fields": ["x", "y", "z"] + list(cloud.fields),
        "bounds": bounds, "origin": cloud.origin.tolist(), **dict(cloud.meta),
    }


def convert_file(src: Path, dst: Path, fmt: str | None = None, out_fmt: str | None = None,
                 force: bool = False, read: ReadOptions | None = None) -> dict:
    """``tt3d convert``: any readable cloud to any cloud writer, organization kept."""
    io.format_of(dst, io.CLOUD_WRITERS, out_fmt)
    check_writable(dst, force)
    cloud = io.load(src, fmt, read)
    io.save_cloud(dst, cloud, out_fmt, force)
    return {"input": str(src), "output": str(dst), "points": cloud.size,
            "shape": list(cloud.shape), "valid": int(cloud.valid.sum()),
            "fields": ["x", "y", "z"] + list(cloud.fields), **dict(cloud.meta)}


def _num(x: float):
    return None if x is None or not np.isfinite(x) else float(x)
