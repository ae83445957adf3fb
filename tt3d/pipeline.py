"""One frame, end to end: load -> score -> write cloud and map. The CLI's ``score`` tool."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tt3d import io
from tt3d.camera import camera_yaml
from tt3d.errors import InputError, OutputError, ParameterError
from tt3d.io import mapfiles
from tt3d.io.atomic import atomic_path, check_writable
from tt3d.io.options import ReadOptions
from tt3d.params import ScoreParams


@dataclass(frozen=True)
class MapOptions:
    """cell : metres, or None to fit the data (``tt3d.maps.auto_cell``). up : (3,) unit
    vector or None (the score's up, else the dominant plane)."""

    cell: float | None = None
    up: np.ndarray | None = None

    def validate(self) -> MapOptions:
        if self.cell is not None and not (np.isfinite(self.cell) and self.cell > 0):
            raise ParameterError(f"--cell must be positive metres, got {self.cell}")
        return self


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
               force: bool = False, read: ReadOptions | None = None,
               max_memory: int | None = None) -> dict:
    """Score ``src`` and write ``out`` (and the map); return the run record (JSON-ready).
    A cloud that would need more than ``max_memory`` bytes (default: what is available) is
    refused before scoring."""
    from tt3d.engine import memory
    from tt3d.engine.score import score_cloud
    from tt3d.maps import map_up, top_down_map

    params = params.validate()
    map_options.validate()
    check_outputs(out, png, force)
    seconds: dict[str, float] = {}
    t0 = time.perf_counter()
    cloud = io.load(src, fmt, read)
    seconds["load"] = time.perf_counter() - t0
    memory.check(src, cloud.size, params.method, max_memory)
    result = score_cloud(cloud, params)
    seconds.update(result.timings)
    outputs = []
    t0 = time.perf_counter()
    io.save(out, cloud, result, force=force)
    seconds["write"] = time.perf_counter() - t0
    outputs.append(str(out))
    map_info = None
    topdown = None
    if png is not None and int(result.valid.sum()) >= 3:
        t0 = time.perf_counter()
        try:
            up, up_from = map_up(map_options.up, result)
            topdown = top_down_map(cloud.xyz, result.score, result.valid, cloud.origin,
                                   result.threshold, map_options.cell, up, up_from)
        except ValueError as e:  # no ground plane in the points (collinear, identical)
            map_info = {"skipped": str(e)}
        seconds["map"] = time.perf_counter() - t0
    if topdown is not None:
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
        "scales": list(result.scales) if params.radii is None and params.scales else None,
        "radii": list(result.radii), "method": params.method, "normals": params.normals,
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


def _sim_spec(spec_path: Path, seed: int | None, outdir: Path):
    """The scene file (with ``seed`` if given) and the output folder, which must exist."""
    import dataclasses

    from tt3d import sim

    spec = sim.load_spec(spec_path)
    if seed is not None:
        spec = dataclasses.replace(spec, seed=seed)
    outdir = Path(outdir)
    if not outdir.is_dir():
        raise OutputError(outdir, "folder does not exist")
    return spec, outdir


def simulate_to(spec_path: Path, outdir: Path, seed: int | None = None,
                force: bool = False) -> dict:
    """``tt3d simulate``: a scene file -> a ToF frame (NPZ + camera file), the organized
    cloud with labels (PCD) and the scene as used (YAML), in ``outdir``."""

    import yaml

    from tt3d import sim
    from tt3d.io import npy, pcd

    spec, outdir = _sim_spec(spec_path, seed, outdir)
    base = outdir / spec.name
    paths = {k: base.with_name(f"{spec.name}{ext}") for k, ext in (
        ("frame", ".npz"), ("camera", ".camera.yaml"), ("cloud", ".pcd"),
        ("scene", ".scene.yaml"))}
    for p in paths.values():
        check_writable(p, force)
    f = sim.simulate(spec.scene, spec.camera, spec.seed, spec.noise, spec.artefacts)
    cam = spec.camera.model()
    with atomic_path(paths["frame"], force) as tmp:
        arrays = {"distance": np.nan_to_num(f.distance), "label": f.label}
        if f.amplitude is not None:
            arrays |= {"amplitude": f.amplitude, "true_distance": f.true_distance,
                       "mixed": f.mixed}
        npy.savez(tmp, **arrays)
    with atomic_path(paths["camera"], force) as tmp:
        tmp.write_text(camera_yaml(cam))
    n = f.label.size
    xyz = f.xyz.reshape(n, 3).astype(np.float32)
    with atomic_path(paths["cloud"], force) as tmp:
        pcd.write(tmp, {"x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2],
                        "label": f.label.reshape(n)}, f.label.shape, (0.0, 0.0, 0.0))
    with atomic_path(paths["scene"], force) as tmp:
        used = yaml.safe_load(Path(spec_path).read_text()) | {"seed": spec.seed}
        tmp.write_text(yaml.safe_dump(used, sort_keys=False))
    counts = {sim.LABEL_NAMES.get(int(k), "invalid"): int((f.label == k).sum())
              for k in np.unique(f.label)}
    return {"scene": str(spec_path), "name": spec.name, "seed": spec.seed,
            "artefacts": spec.artefacts, "shape": list(f.label.shape), "labels": counts,
            "outputs": [str(p) for p in paths.values()]}


def simulate_sequence_to(spec_path: Path, outdir: Path, frames: int, step: float,
                         seed: int | None = None, force: bool = False) -> dict:
    """``tt3d simulate --frames N``: the camera drives ``step`` m forward per frame. Writes
    NAME.h5 (an HDF5 sequence: distance, amplitude, label, timestamp at 10 Hz; camera as an
    attribute), NAME.poses.txt (TUM, world from camera) and NAME.scene.yaml."""

    import yaml

    from tt3d import sim
    from tt3d.batch.poses import tum_text
    from tt3d.io import h5seq

    if frames < 1 or not (np.isfinite(step) and step >= 0):
        raise ParameterError(f"--frames must be >= 1 and --step >= 0 m, got {frames}, {step}")
    spec, outdir = _sim_spec(spec_path, seed, outdir)
    paths = {k: outdir / f"{spec.name}{ext}" for k, ext in (
        ("sequence", ".h5"), ("poses", ".poses.txt"), ("scene", ".scene.yaml"))}
    for p in paths.values():
        check_writable(p, force)
    h, w = spec.camera.height, spec.camera.width
    distance = np.zeros((frames, h, w), np.float32)
    amplitude = np.zeros((frames, h, w), np.float32) if spec.artefacts else None
    label = np.zeros((frames, h, w), np.int8)
    poses = np.zeros((frames, 4, 4))
    for k, (f, pose) in enumerate(sim.simulate_sequence(spec, frames, step)):
        distance[k] = np.nan_to_num(f.distance)
        label[k] = f.label
        if amplitude is not None:
            amplitude[k] = f.amplitude
        poses[k] = pose
    stamps = 0.1 * np.arange(frames)
    h5seq.write_sequence(paths["sequence"], distance=distance, amplitude=amplitude,
                         camera_text=camera_yaml(spec.camera.model()), timestamp=stamps,
                         extra={"label": label}, force=force)
    with atomic_path(paths["poses"], force) as tmp:
        tmp.write_text(tum_text(stamps, poses))
    with atomic_path(paths["scene"], force) as tmp:
        used = yaml.safe_load(Path(spec_path).read_text()) | {"seed": spec.seed,
                                                             "frames": frames, "step": step}
        tmp.write_text(yaml.safe_dump(used, sort_keys=False))
    return {"scene": str(spec_path), "name": spec.name, "seed": spec.seed, "frames": frames,
            "step_m": step, "shape": [h, w], "outputs": [str(p) for p in paths.values()]}


def evaluate_files(scored: Path, labels: Path) -> dict:
    """``tt3d eval``: a scored cloud against a truth file (tt3d simulate's NPZ or any cloud
    with a ``label`` field)."""
    from tt3d.evaluate import evaluate

    s = io.load(scored)
    if "score" not in s.fields or "label" not in s.fields:
        raise InputError(scored, "not a scored cloud: no score and label fields")
    truth, distance = _truth(labels)
    score = np.asarray(s.fields["score"], np.float64)
    if truth.shape != score.shape:
        raise InputError(labels, f"truth has shape {truth.shape}, the scored cloud "
                                 f"{score.shape}")
    if distance is None:
        distance = np.linalg.norm(s.xyz - s.origin, axis=-1)
    rec = evaluate(score, np.asarray(s.fields["label"]), truth, distance)
    return {"scored": str(scored), "labels": str(labels)} | rec


def _truth(path: Path):
    if Path(path).suffix == ".npz":
        with np.load(path, allow_pickle=False) as z:
            if "label" in z.files and "xyz" not in z.files:
                key = "true_distance" if "true_distance" in z.files else "distance"
                dist = z[key] if key in z.files else None
                dist = None if dist is None else np.where(dist > 0, dist, np.nan)
                return z["label"].astype(np.int64), dist
    c = io.load(path)
    if "label" not in c.fields:
        raise InputError(path, "no label field to evaluate against")
    return np.asarray(c.fields["label"]).astype(np.int64), np.linalg.norm(
        c.xyz - c.origin, axis=-1)


def parse_scales(text: str) -> list[int]:
    """'1..12' or '5,6,8' -> scale indices.

    >>> parse_scales("3..6"), parse_scales("5,7")
    ([3, 4, 5, 6], [5, 7])
    """
    try:
        if ".." in text:
            lo, hi = (int(v) for v in text.split(".."))
            scales = list(range(lo, hi + 1))
        else:
            scales = [int(v) for v in text.split(",")]
    except ValueError:
        scales = []
    if not scales or len(scales) > 24 or not all(-30 <= c <= 60 for c in scales):
        raise ParameterError(f"--scales must be 'a..b' or 'a,b,c' (at most 24, in -30..60), "
                             f"got {text!r}")
    return scales


def sweep_file(src: Path, out: Path, scales: list[int], normals: str = "scale",
               cell: float = 0.05, up=None, fmt=None, read=None, force=False) -> dict:
    """``tt3d sweep``: the paper's Fig. 2 for a frame."""
    from tt3d.render import sweep

    if normals not in ("scale", "base"):
        raise ParameterError(f"normals must be one of ['scale', 'base'], got {normals!r}")
    check_writable(out, force)
    cloud = io.load(src, fmt, read)
    image = sweep(cloud, scales, normals, cell, up)
    mapfiles.write_png(out, image, force)
    return {"input": str(src), "output": str(out), "scales": scales,
            "radii": [2.0 ** c / np.sqrt(cloud.size) for c in scales]}


def view_file(src: Path, out: Path, kind: str = "oblique", params: ScoreParams | None = None,
              up=None, fmt=None, read=None, force=False) -> dict:
    """``tt3d view``: the scored cloud in 3D (Fig. 4); IN scored already or scored now."""
    from tt3d.render import VIEWS, view

    if kind not in VIEWS:
        raise ParameterError(f"--view must be one of {list(VIEWS)}, got {kind!r}")
    check_writable(out, force)
    cloud = io.load(src, fmt, read)
    if "score" in cloud.fields and "label" in cloud.fields:
        score = np.asarray(cloud.fields["score"], np.float64)
        label = np.asarray(cloud.fields["label"])
        obstacle = score[(label == 1) & np.isfinite(score)]
        threshold = float(obstacle.min()) if obstacle.size else float(np.nanmax(score))
        scored_by = "file"
    else:
        from tt3d.engine.score import score_cloud

        result = score_cloud(cloud, params or ScoreParams())
        score, threshold, scored_by = result.score, result.threshold, "tt3d score defaults"
    image = view(cloud, score, threshold, kind, up=up)
    mapfiles.write_png(out, image, force)
    return {"input": str(src), "output": str(out), "view": kind, "scores": scored_by}
