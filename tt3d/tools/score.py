"""``tt3d score``: files in, scored clouds and maps out, through the one frame pipeline
(``tt3d.frame``)."""

from __future__ import annotations

import time
from pathlib import Path

from tt3d import io
from tt3d.frame import FramePaths, plan_outputs, process_frame, write_products
from tt3d.io.options import ReadOptions
from tt3d.params import MapOptions, ScoreParams


def default_paths(src: Path, output: Path | None, map_png: Path | None, want_map: bool,
                  compress: bool = False) -> FramePaths:
    """Output paths: given ones, else ``<stem>.tt3d.ply`` beside the input (``<stem>``: the
    input's name without its suffix), and the map named after the scored cloud, beside it:
    ``-o w/x.ply`` maps to ``w/x.map.png``, the default ``<stem>.tt3d.ply`` to
    ``<stem>.tt3d.map.png`` (a scored cloud on stdout: ``<stem>.tt3d.map.png`` here)."""
    from tt3d.io.rosbag import split_address

    src, topic = split_address(str(src))
    stem = src.name[: -len(src.suffix)] if src.suffix else src.name
    if topic:  # BAG:TOPIC -> BAG-stem_topic
        stem = f"{stem}_{topic.strip('/').replace('/', '_')}"
    out = Path(output) if output is not None else src.with_name(f"{stem}.tt3d.ply")
    png = None
    if want_map and map_png is not None:
        png = Path(map_png)
    elif want_map and str(out) == "-":
        png = Path(f"{stem}.tt3d.map.png")
    elif want_map:
        png = out.with_name(f"{out.name[: -len(out.suffix)] if out.suffix else out.name}"
                            ".map.png")
    return FramePaths(out, png, compress=compress)


def score_file(src: Path, paths: FramePaths, params: ScoreParams = ScoreParams(),
               map_options: MapOptions | None = MapOptions(), fmt: str | None = None,
               force: bool = False, read: ReadOptions | None = None,
               max_memory: int | None = None) -> dict:
    """Score ``src`` and write ``paths`` (the map only if ``paths.map`` and
    ``map_options``); return the run record (JSON-ready). Every parameter and output path
    is checked before the file is read; nothing is written unless the frame's products
    are all made."""
    params = params.validate()
    if map_options is not None:
        map_options.validate()
    plan_outputs(paths, force, inputs=[io.rosbag.split_address(str(src))[0]])
    t0 = time.perf_counter()
    cloud = io.load(src, fmt, read)
    load_s = time.perf_counter() - t0
    products = process_frame(cloud, params, map_options if paths.map else None,
                             max_memory=max_memory, name=str(src))
    t0 = time.perf_counter()
    outputs = write_products(products, paths, force)
    seconds = {"load": load_s, **products.seconds, "write": time.perf_counter() - t0}
    return {
        "input": str(src), "format": io.input_format(src, fmt), **products.record(),
        "seconds": seconds,
        "compute_s": products.compute_s,  # wall: the score's stages may overlap
        "outputs": outputs, **dict(cloud.meta),
    }
