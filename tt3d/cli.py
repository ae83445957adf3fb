"""The ``tt3d`` command line: thin commands over library tools. The only module that prints
or exits. Exit codes: 0 done, 1 data or file error, 2 bad usage."""

from __future__ import annotations

import json
import sys
from contextlib import contextmanager
from pathlib import Path

import typer

from tt3d import __version__
from tt3d.errors import ParameterError, TT3DError

app = typer.Typer(add_completion=False, no_args_is_help=True,
                  help="Terrain traversability of 3D point clouds, point by point.",
                  context_settings={"help_option_names": ["-h", "--help"]})


def _versions() -> str:
    from importlib.metadata import PackageNotFoundError, version

    parts = [f"tt3d {__version__}", f"python {sys.version.split()[0]}"]
    for dep in ("numpy", "scipy", "numba", "open3d", "typer", "h5py", "pillow"):
        try:
            parts.append(f"{dep} {version(dep)}")
        except PackageNotFoundError:
            parts.append(f"{dep} missing")
    return "\n".join(parts)


def _version_callback(value: bool):
    if value:
        typer.echo(_versions())
        raise typer.Exit()


@app.callback()
def _root(version: bool = typer.Option(False, "--version", callback=_version_callback,
                                       is_eager=True, help="Versions of tt3d and its "
                                       "dependencies.")):
    """tt3d scores every point of a 3D cloud: high score = obstacle."""


def _fail(err: Exception, code: int, traceback: bool):
    if traceback:
        raise err
    typer.echo(f"tt3d: error: {err}", err=True)
    raise typer.Exit(code)


def _run(fn, traceback: bool):
    try:
        return fn()
    except TT3DError as e:
        _fail(e, e.exit_code, traceback)
    except MemoryError:
        _fail(RuntimeError("out of memory"), 1, traceback)
    except KeyboardInterrupt:
        typer.echo("tt3d: interrupted", err=True)
        raise typer.Exit(130) from None


# Options every command that reads a file takes (one definition, reused).
CAMERA = typer.Option(None, "--camera", help="Depth images / ToF frames: camera file "
                      "(YAML/JSON, ROS camera_info, Azure Kinect calibration) or camcube2, "
                      "camcube3.")
SHAPE = typer.Option(None, "--shape", help="Raw frames: HxW, e.g. 204x204.")
DEPTH = typer.Option(None, "--depth", help="Depth images: 'radial' or 'z' (default: the "
                     "camera's).")
COLUMNS = typer.Option(None, "--columns", help="Text and .bin files: column names, e.g. "
                       "x,y,z,intensity.")
MIN_AMPLITUDE = typer.Option(None, "--min-amplitude", help="ToF: drop pixels of lower "
                             "amplitude (default off).")
MAX_RANGE = typer.Option(None, "--max-range", help="ToF: drop pixels beyond this range, m "
                         "(default: the camera's, 7.5 for CamCube).")
FLYING = typer.Option(0.05, "--flying", help="ToF: flying-pixel jump threshold, fraction of "
                      "the range; 0 = off.")
NO_FLAGS = typer.Option(False, "--no-flags", help="ToF: keep pixels the camera flagged.")
TOPIC = typer.Option(None, "--topic", help="ROS bags: the topic (or address IN as "
                     "BAG:TOPIC).")
INDEX = typer.Option(0, "--index", help="ROS bags: which message of the topic (0 = first).")
FORMAT = typer.Option(None, "--format", help="Input format, if the suffix does not say it "
                      "(tt3d formats).")
TRACEBACK = typer.Option(False, "--traceback", help="Show tracebacks.")

# The score's options (``score`` and ``batch``).
METHOD = typer.Option("terrain", help="terrain (slope against the ground's up and step above "
                      "the local ground, support grown from the data), paper (eqs. 1-5), "
                      "slope (degrees between fine and coarse normals), don or unevenness; "
                      "docs/accuracy.md compares them.")
SLOPE_LIMIT = typer.Option(30.0, "--slope-limit", help="terrain: a surface steeper than this "
                           "(degrees, against up) is an obstacle.")
STEP_LIMIT = typer.Option(0.2, "--step-limit", help="terrain: a point this far (metres) "
                          "above the local ground is an obstacle.")
SCALES = typer.Option(None, help="Fine,coarse scales c of r_c = 2^c/sqrt(m*n) (methods other "
                      "than terrain); default 5,12 (paper: 6,12).")
RADII = typer.Option(None, help="Fine,coarse radii in metres (replaces --scales), e.g. "
                     "0.3,20.")
NORMALS = typer.Option("scale", help="'scale': PCA normals in each scale's ball; 'base': one "
                       "set of small-neighbourhood normals.")
NORMAL_K = typer.Option(16, help="Neighbours of the base normals (--normals base).")
NORMAL_RADIUS = typer.Option(None, help="Base normals from a ball of this radius (m) instead "
                             "of --normal-k.")
MIN_POINTS = typer.Option(3, help="Fewest points for a normal or a deviation.")
THRESHOLD = typer.Option("default", help="'default' (terrain: 1, either limit crossed; slope: "
                         "20 degrees; paper: auto), 'auto' (median + 2 MAD) or a score.")
UP = typer.Option(None, help="The ground's up axis (score and map): x, y, z, -x, -y, -z or "
                  "a,b,c. Default: estimated (terrain: a ground plane near the sensor's up "
                  "axis; map: that, else the dominant plane).")
CELL = typer.Option(None, help="Map cell size, metres. Default: fitted to the data (the "
                    "smallest of 0.05, 0.1, 0.2, 0.25, 0.5, 1, 2 ... m whose median cell holds "
                    "4 points).")
MAX_MEMORY = typer.Option(None, "--max-memory", help="GB a cloud may need (estimated from "
                          "its points); larger ones are refused. Default: what is free.")
FUSE_RULE = typer.Option("majority", "--fuse-rule", help="World map label: 'majority' "
                         "(obstacle where most frames that saw a cell called it one) or "
                         "'max' (where any frame did).")


def _read_options(camera, shape, depth, columns, min_amplitude, max_range, flying, no_flags,
                  topic=None, index=0):
    from tt3d.io.options import ReadOptions
    from tt3d.tof import ToFCleaning

    hw = None
    if shape is not None:
        try:
            hw = tuple(int(v) for v in shape.lower().split("x"))
        except ValueError:
            hw = ()
        if len(hw) != 2 or min(hw) < 1:
            raise ParameterError(f"--shape must be HxW (e.g. 204x204), got {shape!r}")
    if depth is not None and depth not in ("radial", "z"):
        raise ParameterError(f"--depth must be one of ['radial', 'z'], got {depth!r}")
    cols = None
    if columns is not None:
        cols = tuple(c.strip().lower() for c in columns.split(",") if c.strip())
        if not {"x", "y", "z"} <= set(cols) or len(set(cols)) != len(cols):
            raise ParameterError(f"--columns must name x, y and z once each, got {columns!r}")
    cleaning = ToFCleaning(min_amplitude, not no_flags, max_range, flying).validate()
    if index < 0:
        raise ParameterError(f"--index must be >= 0, got {index}")
    return ReadOptions(camera, hw, depth, cols, cleaning, topic, index)


@contextmanager
def _streams(src: Path, out: Path | None, fmt: str | None, out_fmt: str | None):
    """Let ``-`` stand for stdin (IN) and stdout (OUT): stdin is saved to a temporary file
    first, and OUT is written to a temporary file that is copied to stdout on success.
    Yields (input path, output path or None, whether stdout carries data)."""
    import shutil
    import tempfile

    with tempfile.TemporaryDirectory(prefix="tt3d-") as tmp:
        if str(src) == "-":
            if fmt is None:
                raise ParameterError("reading stdin ('-') needs --format (e.g. --format npy)")
            src = Path(tmp) / f"stdin.{fmt}"
            with open(src, "wb") as f:
                shutil.copyfileobj(sys.stdin.buffer, f)
        to_stdout = out is not None and str(out) == "-"
        if to_stdout:
            kind = out_fmt or fmt
            if kind is None:
                raise ParameterError("writing stdout ('-o -') needs --to (e.g. --to npy)")
            out = Path(tmp) / f"stdout.{kind}"
        yield src, out, to_stdout
        if to_stdout and out.exists():
            with open(out, "rb") as f:
                shutil.copyfileobj(f, sys.stdout.buffer)
            sys.stdout.buffer.flush()


def _pair(text: str, kind, name: str):
    try:
        vals = tuple(kind(p) for p in text.split(","))
    except ValueError:
        vals = ()
    if len(vals) != 2:
        raise ParameterError(f"--{name} takes two comma-separated {kind.__name__}s "
                             f"'fine,coarse', got {text!r}")
    return vals


def _up(text: str | None):
    from tt3d.maps import parse_up

    return None if text is None else parse_up(text)


def _score_params(method, scales, radii, normals, normal_k, normal_radius, min_points,
                  threshold, workers=0, up=None, slope_limit=30.0, step_limit=0.2):
    """ScoreParams from the options; ``up`` is a parsed (3,) vector or None."""
    from tt3d.params import ScoreParams

    return ScoreParams(
        method=method, scales=None if scales is None else _pair(scales, int, "scales"),
        radii=None if radii is None else _pair(radii, float, "radii"),
        normals=normals, normal_k=normal_k, normal_radius=normal_radius,
        min_points=min_points, threshold=_threshold(threshold), workers=workers,
        up=None if up is None else tuple(float(v) for v in up),
        slope_limit=slope_limit, step_limit=step_limit,
    ).validate()


def _memory_limit(gb: float | None) -> int | None:
    if gb is None:
        return None
    if not gb > 0:
        raise ParameterError(f"--max-memory must be positive GB, got {gb}")
    return int(gb * 2 ** 30)


def _threshold(text: str):
    if text in ("auto", "default"):
        return text
    try:
        return float(text)
    except ValueError:
        raise ParameterError(f"--threshold must be 'default', 'auto' or a number, got "
                             f"{text!r}") from None


@app.command()
def score(
    src: Path = typer.Argument(..., metavar="IN", help="Point cloud: .pcd .ply .npy .npz"),
    output: Path | None = typer.Option(None, "-o", "--output", help="Scored cloud; format "
                                          "from the suffix (.ply .pcd .npz). Default "
                                          "IN-stem.tt3d.ply beside the input."),
    map_png: Path | None = typer.Option(None, "--map", help="Top-down map PNG (an .npy "
                                           "grid and .json sidecar go beside it). Default "
                                           "IN-stem.tt3d.map.png."),
    no_map: bool = typer.Option(False, "--no-map", help="Write no map."),
    method: str = METHOD,
    slope_limit: float = SLOPE_LIMIT,
    step_limit: float = STEP_LIMIT,
    scales: str | None = SCALES,
    radii: str | None = RADII,
    normals: str = NORMALS,
    normal_k: int = NORMAL_K,
    normal_radius: float | None = NORMAL_RADIUS,
    min_points: int = MIN_POINTS,
    threshold: str = THRESHOLD,
    up: str | None = UP,
    cell: float | None = CELL,
    workers: int = typer.Option(0, help="Engine threads; 0 = every core."),
    max_memory: float | None = MAX_MEMORY,
    fmt: str | None = FORMAT,
    out_fmt: str | None = typer.Option(None, "--to", help="Output format when OUT is '-' "
                                       "(stdout): npy or pcd; default --format."),
    camera: str | None = CAMERA,
    shape: str | None = SHAPE,
    depth: str | None = DEPTH,
    columns: str | None = COLUMNS,
    min_amplitude: float | None = MIN_AMPLITUDE,
    max_range: float | None = MAX_RANGE,
    flying: float = FLYING,
    no_flags: bool = NO_FLAGS,
    topic: str | None = TOPIC,
    index: int = INDEX,
    force: bool = typer.Option(False, "--force", help="Overwrite existing outputs."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON record (to stderr "
                                 "when stdout carries data)."),
    quiet: bool = typer.Option(False, "-q", "--quiet", help="Print nothing but errors."),
    traceback: bool = TRACEBACK,
):
    """Score every point of IN; write the scored cloud and a top-down map.

    IN or OUT '-' read stdin or write stdout (give --format, and --to for the output)."""

    def tool():
        from tt3d.pipeline import MapOptions, default_outputs, score_file

        up_vec = _up(up)
        params = _score_params(method, scales, radii, normals, normal_k, normal_radius,
                               min_points, threshold, workers, up_vec, slope_limit, step_limit)
        map_opts = MapOptions(cell=cell, up=up_vec)
        read = _read_options(camera, shape, depth, columns, min_amplitude, max_range, flying,
                             no_flags, topic, index)
        piped_in = str(src) == "-"
        out_arg = Path("-") if piped_in and output is None else output
        with _streams(src, out_arg, fmt, out_fmt) as (path, out, to_stdout):
            want_map = not no_map and (map_png is not None or not (piped_in or to_stdout))
            out, png = default_outputs(path, out, map_png, want_map)
            rec = score_file(path, out, png, params, map_opts, fmt, force, read,
                             _memory_limit(max_memory))
            rec["input"] = str(src)
            if to_stdout:
                rec["outputs"] = ["-" if p == str(out) else p for p in rec["outputs"]]
            rec["stdout_data"] = to_stdout
            return rec

    record = _run(tool, traceback)
    err = record.pop("stdout_data")
    if as_json:
        typer.echo(json.dumps(record), err=err)
    elif not quiet:
        radii_txt = ", ".join(f"{r:.4g}" for r in record["radii"])
        typer.echo(f"{record['input']}: {record['valid_points']} of {record['points']} points "
                   f"valid; radii {radii_txt} m; obstacle fraction "
                   f"{_pct(record['obstacle_fraction'])} (threshold {record['threshold']:.4g}); "
                   f"compute {record['compute_s']:.3f} s", err=err)
        for p in record["outputs"]:
            typer.echo(f"  wrote {'stdout' if p == '-' else p}", err=err)
        if record["map"] and "skipped" in record["map"]:
            typer.echo(f"  no map: {record['map']['skipped']}", err=err)


def _pct(x):
    return "n/a" if x is None else f"{100 * x:.1f} %"


@app.command()
def info(
    src: Path = typer.Argument(..., metavar="IN"),
    fmt: str | None = FORMAT,
    camera: str | None = CAMERA,
    shape: str | None = SHAPE,
    depth: str | None = DEPTH,
    columns: str | None = COLUMNS,
    min_amplitude: float | None = MIN_AMPLITUDE,
    max_range: float | None = MAX_RANGE,
    flying: float = FLYING,
    no_flags: bool = NO_FLAGS,
    topic: str | None = TOPIC,
    index: int = INDEX,
    as_json: bool = typer.Option(False, "--json", help="Print one JSON record to stdout."),
    traceback: bool = TRACEBACK,
):
    """Points, organized shape, fields, invalid count and bounds of IN."""
    from tt3d.pipeline import describe

    def tool():
        read = _read_options(camera, shape, depth, columns, min_amplitude, max_range, flying,
                             no_flags, topic, index)
        with _streams(src, None, fmt, None) as (path, _, _):
            return describe(path, fmt, read) | {"input": str(src)}

    rec = _run(tool, traceback)
    if as_json:
        typer.echo(json.dumps(rec))
        return
    if "topics" in rec:
        typer.echo(f"{rec['input']} (ROS bag): {len(rec['topics'])} topics")
        for t in rec["topics"]:
            typer.echo(f"  {t['topic']}  {t['type']}  {t['messages']} messages")
        return
    shape = " x ".join(map(str, rec["shape"]))
    typer.echo(f"{rec['input']} ({rec['format']}): {rec['points']} points, shape {shape}"
               f"{' (organized)' if rec['organized'] else ''}, {rec['invalid']} invalid")
    typer.echo(f"  fields: {' '.join(rec['fields'])}")
    if rec["bounds"]:
        lo, hi = rec["bounds"]
        typer.echo("  bounds: " + ", ".join(f"{a} {a_lo:.4g}..{a_hi:.4g}" for a, a_lo, a_hi in
                                            zip("xyz", lo, hi)) + " m")
    typer.echo("  origin: " + " ".join(f"{v:.4g}" for v in rec["origin"]))
    if "camera" in rec:
        cam = rec["camera"]
        typer.echo(f"  camera: {cam['name']} ({cam['source']}), {cam['depth']} depth")
    if "cleaning" in rec:
        typer.echo("  cleaning: " + (", ".join(f"{k} {v}" for k, v in rec["cleaning"].items())
                                     or "nothing removed"))


@app.command()
def convert(
    src: Path = typer.Argument(..., metavar="IN"),
    dst: Path = typer.Argument(..., metavar="OUT", help="Output; format from the suffix "
                               "(.pcd .ply .npz)."),
    fmt: str | None = FORMAT,
    out_fmt: str | None = typer.Option(None, "--to", help="Output format, if OUT's suffix "
                                          "does not say it."),
    camera: str | None = CAMERA,
    shape: str | None = SHAPE,
    depth: str | None = DEPTH,
    columns: str | None = COLUMNS,
    min_amplitude: float | None = MIN_AMPLITUDE,
    max_range: float | None = MAX_RANGE,
    flying: float = FLYING,
    no_flags: bool = NO_FLAGS,
    topic: str | None = TOPIC,
    index: int = INDEX,
    force: bool = typer.Option(False, "--force", help="Overwrite OUT."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON record to stdout."),
    traceback: bool = TRACEBACK,
):
    """Convert IN to OUT (any readable format to PCD, PLY or NPZ), organization kept."""
    from tt3d.pipeline import convert_file

    def tool():
        read = _read_options(camera, shape, depth, columns, min_amplitude, max_range, flying,
                             no_flags, topic, index)
        with _streams(src, dst, fmt, out_fmt) as (path, out, to_stdout):
            rec = convert_file(path, out, fmt, out_fmt or (fmt if to_stdout else None), force,
                               read)
            return rec | {"input": str(src), "output": str(dst), "stdout_data": to_stdout}

    rec = _run(tool, traceback)
    err = rec.pop("stdout_data")
    if as_json:
        typer.echo(json.dumps(rec), err=err)
    else:
        typer.echo(f"{rec['input']} -> {rec['output']}: {rec['points']} points, shape "
                   f"{' x '.join(map(str, rec['shape']))}, {rec['valid']} valid", err=err)


@app.command()
def simulate(
    spec: Path = typer.Argument(..., metavar="SCENE", help="Scene file (YAML), e.g. "
                                "data/scenes/container_rocks.yaml."),
    outdir: Path = typer.Option(Path("."), "-o", "--out", help="Folder for the outputs."),
    seed: int | None = typer.Option(None, "--seed", help="Overrides the scene's seed."),
    frames: int = typer.Option(1, "--frames", help="More than 1: a sequence (NAME.h5 + "
                               "NAME.poses.txt), the camera driving forward."),
    step: float = typer.Option(0.05, "--step", help="Sequences: metres driven per frame."),
    force: bool = typer.Option(False, "--force", help="Overwrite existing outputs."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON record to stdout."),
    traceback: bool = TRACEBACK,
):
    """Simulate a ToF frame with ground truth: NAME.npz (distance, amplitude, label),
    NAME.camera.yaml, NAME.pcd (cloud + label), NAME.scene.yaml. With --frames N: an HDF5
    sequence NAME.h5 and its trajectory NAME.poses.txt (TUM) for tt3d batch."""
    from tt3d.pipeline import simulate_sequence_to, simulate_to

    def tool():
        if frames > 1:
            return simulate_sequence_to(spec, outdir, frames, step, seed, force)
        return simulate_to(spec, outdir, seed, force)

    rec = _run(tool, traceback)
    if as_json:
        typer.echo(json.dumps(rec))
        return
    if "frames" in rec:
        typer.echo(f"{rec['name']} (seed {rec['seed']}): {rec['frames']} frames of "
                   f"{rec['shape'][0]} x {rec['shape'][1]}, {rec['step_m']:g} m apart")
    else:
        typer.echo(f"{rec['name']} (seed {rec['seed']}): {rec['shape'][0]} x "
                   f"{rec['shape'][1]}, "
                   + ", ".join(f"{k} {v}" for k, v in rec["labels"].items()))
    for p in rec["outputs"]:
        typer.echo(f"  wrote {p}")


@app.command("eval")
def evaluate_cmd(
    scored: Path = typer.Argument(..., metavar="SCORED", help="A scored cloud (tt3d score "
                                  "output)."),
    labels: Path = typer.Argument(..., metavar="LABELS", help="Truth: tt3d simulate's NPZ "
                                  "or any cloud with a label field."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON record to stdout."),
    traceback: bool = TRACEBACK,
):
    """Precision, recall, F1, IoU, ROC AUC of the obstacle class, by range, and the
    false-obstacle rates at shadow edges and beyond 6 m."""
    from tt3d.pipeline import evaluate_files

    rec = _run(lambda: evaluate_files(scored, labels), traceback)
    if as_json:
        typer.echo(json.dumps(rec))
        return

    def f(x):
        return "n/a" if x is None else f"{x:.3f}"

    typer.echo(f"{rec['scored']} against {rec['labels']}: {rec['points']} points, "
               f"{rec['obstacles']} obstacles")
    typer.echo(f"  precision {f(rec['precision'])}  recall {f(rec['recall'])}  F1 "
               f"{f(rec['f1'])}  IoU {f(rec['iou'])}  ROC AUC {f(rec['roc_auc'])}")
    for name, m in rec["by_range"].items():
        typer.echo(f"  {name:>9}: {m['points']:6d} points  F1 {f(m['f1'])}  precision "
                   f"{f(m['precision'])}  recall {f(m['recall'])}")
    for key in ("false_obstacles_shadow_edges", "false_obstacles_beyond_6m"):
        if key in rec:
            r = rec[key]
            typer.echo(f"  {key.replace('_', ' ')}: {f(r['rate'])} of {r['points']} ground "
                       "points")


@app.command()
def sweep(
    src: Path = typer.Argument(..., metavar="IN"),
    output: Path = typer.Option(..., "-o", "--output", help="The picture (.png)."),
    scales: str = typer.Option("1..12", help="Scales c: 'a..b' or 'a,b,c'."),
    normals: str = typer.Option("scale", help="'scale' or 'base' normals (as --method paper)."),
    cell: float = typer.Option(0.05, help="Cell size, metres."),
    up: str | None = typer.Option(None, help="Up axis (as tt3d score)."),
    fmt: str | None = FORMAT,
    camera: str | None = CAMERA,
    shape: str | None = SHAPE,
    force: bool = typer.Option(False, "--force", help="Overwrite OUT."),
    traceback: bool = TRACEBACK,
):
    """The per-scale deviation of the normals, tau^c, as top-down panels (the paper's Fig. 2)."""
    from tt3d.pipeline import parse_scales, sweep_file

    def tool():
        read = _read_options(camera, shape, None, None, None, None, 0.05, False)
        return sweep_file(src, output, parse_scales(scales), normals, cell,
                          _up(up), fmt, read, force)

    rec = _run(tool, traceback)
    typer.echo(f"wrote {rec['output']}: scales {rec['scales'][0]}..{rec['scales'][-1]}")


@app.command("view")
def view_cmd(
    src: Path = typer.Argument(..., metavar="IN", help="A scored cloud, or any cloud (scored "
                               "with the defaults)."),
    output: Path = typer.Option(..., "-o", "--output", help="The picture (.png)."),
    kind: str = typer.Option("oblique", "--view", help="'oblique' (behind and above the "
                             "sensor) or 'sensor'."),
    up: str | None = typer.Option(None, help="Up axis (as tt3d score)."),
    fmt: str | None = FORMAT,
    camera: str | None = CAMERA,
    shape: str | None = SHAPE,
    force: bool = typer.Option(False, "--force", help="Overwrite OUT."),
    traceback: bool = TRACEBACK,
):
    """The scored cloud in 3D, blue traversable to red obstacle (the paper's Fig. 4)."""
    from tt3d.pipeline import view_file

    def tool():
        read = _read_options(camera, shape, None, None, None, None, 0.05, False)
        return view_file(src, output, kind, None, _up(up), fmt,
                         read, force)

    rec = _run(tool, traceback)
    typer.echo(f"wrote {rec['output']} ({rec['view']} view, scores from {rec['scores']})")


class _Progress:
    """tqdm on stderr: frames done, frames per second, ETA, failures so far."""

    def __init__(self, quiet: bool):
        self.quiet = quiet
        self.bar = None
        self.failed = 0

    def start(self, total: int, done: int) -> None:
        from tqdm import tqdm

        self.bar = tqdm(total=total, initial=done, unit="frame", file=sys.stderr,
                        disable=self.quiet, dynamic_ncols=True, smoothing=0.05,
                        desc="tt3d batch")

    def __call__(self, n: int, failed: int) -> None:
        self.failed += failed
        if failed:
            self.bar.set_postfix(failed=self.failed, refresh=False)
        self.bar.update(n)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


@app.command()
def batch(
    inputs: list[str] = typer.Argument(..., metavar="IN...", help="Frames: files, folders, "
                                       "globs ('run/*.pcd'), HDF5 sequences, ROS bags "
                                       "(BAG or BAG:TOPIC)."),
    output: Path = typer.Option(..., "-o", "--output", help="The HDF5 results file (.h5)."),
    per_frame: Path | None = typer.Option(None, "--per-frame", help="Also write each "
                                          "frame's scored cloud and map into this folder."),
    per_frame_format: str = typer.Option("ply", "--per-frame-format", help="Format of the "
                                         "per-frame clouds: ply, pcd, npz, npy, las."),
    workers: int = typer.Option(0, help="Worker processes; 0 = one per core."),
    threads: int = typer.Option(0, help="Engine threads per worker; 0 = cores / workers."),
    scheduler: str | None = typer.Option(None, help="Dask scheduler address "
                                         "(tcp://HOST:PORT): score on that cluster."),
    resume: bool = typer.Option(False, "--resume", help="Continue an interrupted run: "
                                "frames already scored are skipped."),
    no_map: bool = typer.Option(False, "--no-map", help="Store no per-frame maps."),
    tau: bool = typer.Option(False, "--tau", help="Also store tau (--method paper)."),
    fuse: bool = typer.Option(False, "--fuse", help="Build one world-frame map of the "
                              "sequence (needs --poses)."),
    poses: Path | None = typer.Option(None, "--poses", help="Trajectory: TUM (key tx ty tz "
                                      "qx qy qz qw) or key + 3x4 matrix rows."),
    pose_key: str = typer.Option("auto", "--pose-key", help="Match poses by 'time' "
                                 "(frame timestamps) or 'index'; auto: time when every "
                                 "frame has a timestamp."),
    pose_tolerance: float = typer.Option(0.1, "--pose-tolerance", help="Seconds (or "
                                         "frames) a frame may lie past the trajectory's "
                                         "ends."),
    fuse_cell: float = typer.Option(0.1, "--fuse-cell", help="World map cell, metres."),
    fuse_map: Path | None = typer.Option(None, "--fuse-map", help="World map PNG; default "
                                         "OUT-stem.fused.png."),
    fuse_rule: str = FUSE_RULE,
    max_memory: float | None = MAX_MEMORY,
    frame_timeout: float = typer.Option(900.0, "--frame-timeout", help="Seconds a frame may "
                                        "take (from its submission); a frame that hangs "
                                        "fails and its worker is replaced. 0 = no limit."),
    csv_path: Path | None = typer.Option(None, "--csv", help="Per-frame CSV; default "
                                         "OUT-stem.frames.csv."),
    plot: Path | None = typer.Option(None, "--plot", help="Per-frame plot PNG; default "
                                     "OUT-stem.frames.png."),
    method: str = METHOD,
    slope_limit: float = SLOPE_LIMIT,
    step_limit: float = STEP_LIMIT,
    scales: str | None = SCALES,
    radii: str | None = RADII,
    normals: str = NORMALS,
    normal_k: int = NORMAL_K,
    normal_radius: float | None = NORMAL_RADIUS,
    min_points: int = MIN_POINTS,
    threshold: str = THRESHOLD,
    up: str | None = UP,
    cell: float | None = CELL,
    fmt: str | None = FORMAT,
    camera: str | None = CAMERA,
    shape: str | None = SHAPE,
    depth: str | None = DEPTH,
    columns: str | None = COLUMNS,
    min_amplitude: float | None = MIN_AMPLITUDE,
    max_range: float | None = MAX_RANGE,
    flying: float = FLYING,
    no_flags: bool = NO_FLAGS,
    topic: str | None = TOPIC,
    force: bool = typer.Option(False, "--force", help="Start anew over existing outputs."),
    as_json: bool = typer.Option(False, "--json", help="Print the run's record as JSON."),
    quiet: bool = typer.Option(False, "-q", "--quiet", help="No progress bar; errors and "
                               "the failure count only."),
    traceback: bool = TRACEBACK,
):
    """Score every frame of a sequence into one HDF5 results file; resumable and parallel.

    Exit 0 when every frame scored, 1 when any frame failed (each is recorded with its
    error), 130 when interrupted (finished frames are kept; continue with --resume)."""
    from tt3d.batch.runner import BatchConfig, run_batch
    from tt3d.pipeline import MapOptions

    progress = _Progress(quiet)

    def tool():
        up_vec = _up(up)
        cfg = BatchConfig(
            tuple(inputs), output,
            _score_params(method, scales, radii, normals, normal_k, normal_radius, min_points,
                          threshold, 0, up_vec, slope_limit, step_limit),
            _read_options(camera, shape, depth, columns, min_amplitude, max_range, flying,
                          no_flags, topic, 0),
            fmt, None if no_map else MapOptions(cell, up_vec),
            tau, per_frame, per_frame_format, workers, threads, scheduler, resume, force,
            fuse, poses, pose_key, pose_tolerance, fuse_cell, fuse_map, fuse_rule, csv_path,
            plot, _memory_limit(max_memory), frame_timeout)
        try:
            return run_batch(cfg, progress)
        finally:
            progress.close()

    rec = _run(tool, traceback)
    if as_json:
        typer.echo(json.dumps(rec))
    else:
        rate = rec["frames_per_second"]
        typer.echo(f"tt3d batch: {rec['frames']} frames: {rec['scored']} scored, "
                   f"{rec['failed_now']} failed, {rec['skipped']} done before; "
                   f"{rec['seconds']:.1f} s"
                   + (f" ({rate:.2f} frames/s)" if rate else "") + f"; {rec['results']}",
                   err=True)
        if rec["failed"]:
            typer.echo(f"  {rec['failed']} failed frames in the file (tt3d report "
                       f"{rec['results']} lists them)", err=True)
    if rec["interrupted"]:
        typer.echo(f"tt3d: interrupted; {rec['frames'] - rec['missing']} frames saved in "
                   f"{rec['results']}; continue with --resume", err=True)
        raise typer.Exit(130)
    if rec["failed"]:
        raise typer.Exit(1)


@app.command()
def report(
    results: Path = typer.Argument(..., metavar="RESULTS", help="A tt3d batch results file."),
    maps: Path | None = typer.Option(None, "--maps", help="Render every frame's map into "
                                     "this folder."),
    frames: str | None = typer.Option(None, "--frames", help="With --maps: only these "
                                      "frames, e.g. 0,10,20 or 100..200."),
    csv_path: Path | None = typer.Option(None, "--csv", help="Write the per-frame CSV."),
    plot: Path | None = typer.Option(None, "--plot", help="Write the per-frame plot PNG."),
    fuse_map: Path | None = typer.Option(None, "--fuse-map", help="Write the fused world map "
                                         "(runs made with --fuse)."),
    fuse_rule: str = FUSE_RULE,
    force: bool = typer.Option(False, "--force", help="Overwrite existing outputs."),
    as_json: bool = typer.Option(False, "--json", help="Print the summary as JSON."),
    traceback: bool = TRACEBACK,
):
    """The summary of a results file: counts, failures, timings; renders maps from it."""
    from tt3d.batch import report as rep

    def tool():
        rec = rep.summary(results)
        written = []
        if csv_path is not None:
            written.append(str(rep.write_csv(results, csv_path, force)))
        if plot is not None:
            written.append(str(rep.write_plot(results, plot, force)))
        if maps is not None:
            pick = None if frames is None else set(_frame_list(frames))
            written += [str(p) for p in rep.write_maps(results, maps, force, pick)]
        if fuse_map is not None:
            from tt3d.batch.fuse import RULES

            if fuse_rule not in RULES:
                raise ParameterError(f"--fuse-rule must be one of {list(RULES)}, got "
                                     f"{fuse_rule!r}")
            fused = rep.write_fused(results, fuse_map, force, fuse_rule)
            if fused is None:
                raise ParameterError(f"{results}: no frame has fuse data (run batch --fuse)")
            written += fused["outputs"]
        return rec | {"outputs": written}

    rec = _run(tool, traceback)
    if as_json:
        typer.echo(json.dumps(rec))
        return
    s = rec["seconds_per_frame"]
    o = rec["obstacle_fraction"]
    typer.echo(f"{rec['results']} (tt3d {rec['tt3d_version']}, {rec['created']}): "
               f"{rec['frames']} frames, {rec['ok']} scored, {rec['failed']} failed, "
               f"{rec['missing']} not done")
    if s:
        typer.echo(f"  compute per frame: median {1e3 * s['median']:.1f} ms, mean "
                   f"{1e3 * s['mean']:.1f} ms, max {1e3 * s['max']:.1f} ms")
    if o:
        typer.echo(f"  obstacle fraction: median {_pct(o['median'])}, min {_pct(o['min'])}, "
                   f"max {_pct(o['max'])}")
    if rec["fused_frames"]:
        typer.echo(f"  fused frames: {rec['fused_frames']}")
    for f in rec["failures"][:20]:
        typer.echo(f"  failed frame {f['frame']}: {f['error']}")
    if len(rec["failures"]) > 20:
        typer.echo(f"  ... and {len(rec['failures']) - 20} more (--json lists all)")
    for p in rec["outputs"]:
        typer.echo(f"  wrote {p}")


def _frame_list(text: str) -> list[int]:
    """'0,10,20' or '100..200' (inclusive) -> frame indices."""
    try:
        if ".." in text:
            a, b = (int(v) for v in text.split(".."))
            return list(range(a, b + 1))
        return [int(v) for v in text.split(",")]
    except ValueError:
        raise ParameterError(f"--frames must be 'a,b,c' or 'a..b', got {text!r}") from None


@app.command()
def formats(as_json: bool = typer.Option(False, "--json", help="JSON to stdout.")):
    """The formats tt3d reads and writes."""
    from tt3d import io

    rec = {"read": sorted(io.READERS), "write": sorted(io.WRITERS),
           "convert": sorted(io.CLOUD_WRITERS), "map": ["png"],
           "formats": {n: {"suffixes": list(f.suffixes), "description": f.description,
                           "read": f.read is not None, "write": f.write is not None}
                       for n, f in io.FORMATS.items()}}
    if as_json:
        typer.echo(json.dumps(rec))
        return
    typer.echo(f"{'format':7} {'read':5} {'write':6} {'suffixes':22} description")
    for n, f in rec["formats"].items():
        typer.echo(f"{n:7} {'yes' if f['read'] else '':5} {'yes' if f['write'] else '':6} "
                   f"{' '.join(f['suffixes']):22} {f['description']}")
    typer.echo("maps: png (+ npy grid, json sidecar)")


def main():
    app()
