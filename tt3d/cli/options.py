"""The CLI's options, each declared once. Groups of options (read, score, map) become one
library dataclass each (``ReadOptions``, ``ScoreParams``, ``MapOptions``), given to the
command as one argument by ``@uses``:

    @app.command()
    @uses(read=READ, score=SCORE)
    def score(src: Path = ..., *, read: ReadOptions, score: ScoreParams): ...

No numerics are imported here: ``tt3d --help`` stays fast.
"""

import functools
import inspect
from dataclasses import dataclass

import typer

from tt3d.cli.common import fail, pair
from tt3d.errors import ParameterError, TT3DError


@dataclass(frozen=True)
class Group:
    """Options (name -> (type, typer.Option)) and ``build(**values)`` -> the dataclass."""

    options: dict
    build: object
    panel: str = ""

    def __post_init__(self):
        for _, opt in self.options.values():  # --help lists each group under its title
            opt.rich_help_panel = self.panel or None

    def without(self, *names: str) -> "Group":
        """This group less some options (their defaults are used)."""
        return Group({k: v for k, v in self.options.items() if k not in names}, self.build,
                     self.panel)


def uses(**groups: Group):
    """Decorator: each group's options join the command's own, and the command receives
    the built dataclass under the group's keyword. A value the builder refuses is one
    error line (exit 2), as anywhere else."""
    def decorate(fn):
        sig = inspect.signature(fn)
        own = [p for p in sig.parameters.values() if p.name not in groups]
        extra = [inspect.Parameter(name, inspect.Parameter.KEYWORD_ONLY, default=opt,
                                   annotation=kind)
                 for g in groups.values() for name, (kind, opt) in g.options.items()]

        @functools.wraps(fn)
        def command(**values):
            traceback = values.get("traceback", False)
            for key, g in groups.items():
                given = {n: values.pop(n) for n in g.options}
                try:
                    values[key] = g.build(**given)
                except TT3DError as e:
                    fail(e, e.exit_code, traceback)
            return fn(**values)

        params = own + extra
        command.__signature__ = sig.replace(parameters=params)
        command.__annotations__ = {p.name: p.annotation for p in params}
        del command.__wrapped__  # typer must read the new signature, not fn's
        return command
    return decorate


# ---------------------------------------------------------------------------- read options
def _read_options(camera=None, shape=None, depth=None, columns=None, min_amplitude=None,
                  max_range=None, flying=0.05, no_flags=False, topic=None, index=0):
    from tt3d.io.options import ReadOptions
    from tt3d.tof import ToFCleaning

    hw = None if shape is None else parse_shape(shape, "shape")
    if depth is not None and depth not in ("radial", "z"):
        raise ParameterError("depth", f"must be one of ['radial', 'z'], got {depth!r}")
    cols = None
    if columns is not None:
        cols = tuple(c.strip().lower() for c in columns.split(",") if c.strip())
        if not {"x", "y", "z"} <= set(cols) or len(set(cols)) != len(cols):
            raise ParameterError("columns", f"must name x, y and z once each, got {columns!r}")
    cleaning = ToFCleaning(min_amplitude, not no_flags, max_range, flying).validate()
    if index < 0:
        raise ParameterError("index", f"must be >= 0, got {index}")
    return ReadOptions(camera=camera, shape=hw, depth=depth, columns=cols, cleaning=cleaning,
                       topic=topic, index=index)


READ = Group({
    "camera": (str | None, typer.Option(
        None, "--camera", help="Depth images / ToF frames: camera file (YAML/JSON, ROS "
        "camera_info, Azure Kinect calibration) or camcube2, camcube3.")),
    "shape": (str | None, typer.Option(
        None, "--shape", help="HxW, e.g. 204x204: the size of raw frames; organizes an "
        "unorganized cloud stored row by row.")),
    "depth": (str | None, typer.Option(
        None, "--depth", help="Depth images: 'radial' or 'z' (default: the camera's).")),
    "columns": (str | None, typer.Option(
        None, "--columns", help="Text and .bin files: column names, e.g. x,y,z,intensity.")),
    "min_amplitude": (float | None, typer.Option(
        None, "--min-amplitude", help="ToF frames with amplitude (NPZ, HDF5, bags): drop "
        "pixels of lower amplitude (default off).")),
    "max_range": (float | None, typer.Option(
        None, "--max-range", help="Depth/ToF: drop pixels beyond this range, m (default: "
        "the camera's, 7.5 for CamCube).")),
    "flying": (float, typer.Option(
        0.05, "--flying", help="Depth/ToF: flying-pixel jump threshold, fraction of the "
        "range; 0 = off.")),
    "no_flags": (bool, typer.Option(
        False, "--no-flags", help="ToF frames: keep pixels the camera flagged.")),
    "topic": (str | None, typer.Option(
        None, "--topic", help="ROS bags: the topic (or address IN as BAG:TOPIC).")),
    "index": (int, typer.Option(
        0, "--index", help="ROS bags: which message of the topic; HDF5 sequences: which "
        "frame (0 = first).")),
}, _read_options, "Reading the input")


# --------------------------------------------------------------------------- score options
def _threshold(text: str):
    if text in ("auto", "default"):
        return text
    try:
        return float(text)
    except ValueError:
        raise ParameterError("threshold", f"must be 'default', 'auto' or a number, got "
                                          f"{text!r}") from None


def parse_up(text: str | None):
    """--up text -> (3,) tuple or None."""
    if text is None:
        return None
    from tt3d.maps import parse_up as parse

    return tuple(float(v) for v in parse(text))


def _score_params(method="terrain", slope_limit=30.0, step_limit=0.2, clearance=1.5,
                  scales=None,
                  radii=None, normals="scale", normal_k=16, normal_radius=None, min_points=3,
                  threshold="default", up=None, threads=0):
    from tt3d.params import ScoreParams

    return ScoreParams(
        method=method, scales=None if scales is None else pair(scales, int, "scales"),
        radii=None if radii is None else pair(radii, float, "radii"),
        normals=normals, normal_k=normal_k, normal_radius=normal_radius,
        min_points=min_points, threshold=_threshold(threshold), threads=threads,
        up=parse_up(up), slope_limit=slope_limit, step_limit=step_limit,
        clearance=clearance,
    ).validate()


SCORE = Group({
    "method": (str, typer.Option(
        "terrain", help="terrain (slope against the ground's up and step above the local "
        "ground, support grown from the data), paper (eqs. 1-5), slope (degrees between fine "
        "and coarse normals), don or unevenness; docs/accuracy.md compares them.")),
    "slope_limit": (float, typer.Option(
        30.0, "--slope-limit", help="terrain: a surface steeper than this (degrees, against "
        "up) is an obstacle.")),
    "step_limit": (float, typer.Option(
        0.2, "--step-limit", help="terrain: a point this far (metres) above the local ground "
        "is an obstacle.")),
    "clearance": (float, typer.Option(
        1.5, "--clearance", help="terrain: the robot's height (metres): a point more than "
        "this above the local ground is overhead (field tt3d_overhead), and the map decides "
        "its cells from the points below it.")),
    "scales": (str | None, typer.Option(
        None, help="Fine,coarse scales c of r_c = 2^c/sqrt(m*n) (methods other than "
        "terrain); default 5,12 (paper: 6,12).")),
    "radii": (str | None, typer.Option(
        None, help="Fine,coarse radii in metres (replaces --scales), e.g. 0.3,20.")),
    "normals": (str, typer.Option(
        "scale", help="'scale': PCA normals in each scale's ball; 'base': one set of "
        "small-neighbourhood normals.")),
    "normal_k": (int, typer.Option(16, help="Neighbours of the base normals (--normals "
                                       "base).")),
    "normal_radius": (float | None, typer.Option(
        None, help="Base normals from a ball of this radius (m) instead of --normal-k.")),
    "min_points": (int, typer.Option(3, help="Fewest points for a normal or a deviation.")),
    "threshold": (str, typer.Option(
        "default", help="'default' (terrain: 1, either limit crossed; slope: 20 degrees; "
        "paper: auto), 'auto' (median + 2 MAD) or a score.")),
    "up": (str | None, typer.Option(
        None, help="The ground's up axis (score and map): x, y, z, -x, -y, -z or a,b,c. "
        "Default: estimated (terrain: a ground plane near the sensor's up axis; map: that, "
        "else the dominant plane).")),
    "threads": (int, typer.Option(
        0, "--threads", help="Engine threads (per worker in batch); 0 = every core "
        "(batch: cores / workers). Results do not depend on it.")),
}, _score_params, "The score")


# ----------------------------------------------------------------------------- map options
def _map_options(cell=None, free_space="rays", map_server_frame="ground", map_extent="bulk"):
    from tt3d.params import MapOptions

    return MapOptions(cell=cell, free_space=free_space, map_server_frame=map_server_frame,
                      extent=parse_extent(map_extent)).validate()


def parse_extent(text: str) -> float | None:
    """'bulk' -> None, 'all' -> inf, metres -> float; ParameterError naming --map-extent."""
    import math

    if text in ("bulk", "all"):
        return None if text == "bulk" else math.inf
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (value > 0 and math.isfinite(value)):
        raise ParameterError("map_extent", f"must be bulk, all or positive metres, got "
                                           f"{text!r}")
    return value


MAP = Group({
    "cell": (float | None, typer.Option(
        None, help="Map cell size, metres. Default: fitted to the data (the smallest of "
        "0.05, 0.1, 0.2, 0.25, 0.5, 1, 2 ... m whose median cell holds 4 points).")),
    "free_space": (str, typer.Option(
        "rays", "--free-space", help="'rays': a cell a beam crossed on its last metre, "
        "within the step limit of its traversable return's height, is free unless a beam "
        "passed below the ground claimed there (a hole), for clouds seen from their sensor "
        "(not LAS or georeferenced); 'points': only cells with points are known.")),
    "map_server_frame": (str, typer.Option(
        "ground", "--map-server-frame", help="A .yaml map's origin: 'ground' (the map's own "
        "axes) or 'sensor' (origin and yaw in the cloud's own x-y plane, the sensor frame).")),
    "map_extent": (str, typer.Option(
        "bulk", "--map-extent", help="What the map covers: 'bulk' (the 99 % of the points "
        "between quantiles along each axis, 10 % wider: strays left out, with a note), "
        "'all', or metres either side of the sensor.")),
}, _map_options, "The map")
MAP_FORMAT = typer.Option("png", "--map-format", help="Map product of each frame: png "
                          "(picture + .npy grid + .json), yaml (ROS map_server), tif "
                          "(GeoTIFF), npz (every layer).")


# ------------------------------------------------------------------------- single options
FORMAT = typer.Option(None, "--format", help="Input format, if the suffix does not say it "
                      "(tt3d formats).")
TRACEBACK = typer.Option(False, "--traceback", help="Show tracebacks.")
MAX_MEMORY = typer.Option(None, "--max-memory", help="GB a cloud may need (estimated from "
                          "its points); larger ones are refused. Default: what is free.")
FUSE_RULE = typer.Option("majority", "--fuse-rule", help="World map label: 'majority' "
                         "(obstacle where most frames that saw a cell called it one) or "
                         "'max' (where any frame did).")
def parse_shape(text: str, param: str, form: str = "HxW (e.g. 204x204)") -> tuple[int, int]:
    """'AxB' -> (A, B), two positive integers; ParameterError naming ``param`` else."""
    try:
        hw = tuple(int(v) for v in text.lower().split("x"))
    except ValueError:
        hw = ()
    if len(hw) != 2 or min(hw) < 1:
        raise ParameterError(param, f"must be {form}, got {text!r}")
    return hw


AS_JSON = typer.Option(False, "--json", help="Print JSON records to stdout.")
QUIET = typer.Option(False, "-q", "--quiet", help="Print nothing but errors (and --json's "
                     "record).")
COMPRESS = typer.Option(False, "--compress", help="PCD output as binary_compressed (LZF, as "
                        "PCL writes it; PCL, Open3D and pypcd4 read it); NPZ deflated (as "
                        "numpy's savez_compressed; stored otherwise). LAS: write .laz.")
