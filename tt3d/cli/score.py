"""``tt3d score``: one file, many files (a shell loop in one process), or stdin."""

import json
import os
from pathlib import Path

import typer

from tt3d.cli.app import app
from tt3d.cli.common import (
    fail,
    memory_limit,
    pct,
    run,
    show_notes,
    streams,
    terminations_interrupt,
)
from tt3d.cli.options import COMPRESS, FORMAT, MAP, MAX_MEMORY, READ, SCORE, TRACEBACK, uses
from tt3d.errors import OutputError, ParameterError, TT3DError


@app.command()
@uses(read=READ, score_params=SCORE, map_options=MAP)
def score(
    inputs: list[str] = typer.Argument(..., metavar="IN...", help="Point clouds (.pcd .ply "
                                       ".npy .npz .las ...; tt3d formats), globs ('run/*.pcd')"
                                       " or '-' (stdin)."),
    output: str | None = typer.Option(
        None, "-o", "--output", help="Scored cloud; format from the suffix (.ply .pcd .npz "
        ".npy .las .laz), or a folder (existing, or DIR/: made) for IN-stem.tt3d.ply. Default "
        "IN-stem.tt3d.ply beside the input. Missing folders are made."),
    map_png: Path | None = typer.Option(
        None, "--map", help="Top-down map; its suffix picks the product: .png (picture, with "
        "an .npy grid and .json sidecar beside it), .yaml (ROS map_server .pgm + .yaml), .tif "
        "(GeoTIFF of every layer, in the cloud's coordinate system), .npz (every layer). "
        "Default: named after the scored cloud, beside it (-o w/x.ply: w/x.map.png; "
        "no -o: IN-stem.tt3d.map.png)."),
    no_map: bool = typer.Option(False, "--no-map", help="Write no map."),
    max_memory: float | None = MAX_MEMORY,
    fmt: str | None = FORMAT,
    out_fmt: str | None = typer.Option(None, "--to", help="Output format when OUT is '-' "
                                          "(stdout): npy or pcd; default --format."),
    force: bool = typer.Option(False, "--force", help="Overwrite existing outputs."),
    compress: bool = COMPRESS,
    as_json: bool = typer.Option(False, "--json", help="Print one JSON record per input (to "
                                 "stderr when stdout carries data)."),
    quiet: bool = typer.Option(False, "-q", "--quiet", help="Print nothing but errors."),
    traceback: bool = TRACEBACK,
    *, read, score_params, map_options,
):
    """Score every point of each IN; write the scored cloud and a top-down map.

    Several inputs are scored one after the other in this process (start-up paid once);
    every output path is checked before the first is scored. IN or OUT '-' read stdin or
    write stdout (give --format, and --to for the output). Exit 1 if any input failed."""
    from dataclasses import replace

    map_options = replace(map_options, up=score_params.up)
    show_notes(quiet)
    limit = run(lambda: memory_limit(max_memory), traceback)
    echo = _Echo(as_json, quiet)
    if inputs == ["-"] or (len(inputs) == 1 and output is not None and str(output) == "-"):
        rec = run(lambda: _one_stream(inputs[0], output, map_png, no_map, score_params,
                                      map_options, fmt, out_fmt, force, read, limit,
                                      compress),
                  traceback)
        echo(rec)
        return
    plans = run(lambda: _plan(inputs, output, map_png, no_map, force, fmt, compress),
                traceback)
    try:
        with terminations_interrupt():
            failed = _score_all(plans, score_params, map_options, fmt, force, read, limit,
                                traceback, echo)
    except KeyboardInterrupt:
        typer.echo("tt3d: interrupted", err=True)
        raise typer.Exit(130) from None
    if failed:
        typer.echo(f"tt3d: {failed} of {len(plans)} inputs failed", err=True)
        raise typer.Exit(1)


def _score_all(plans, score_params, map_options, fmt, force, read, limit, traceback,
               echo) -> int:
    """Score every planned input in turn; return how many failed."""
    from tt3d.tools.score import score_file

    failed = 0
    for src, paths in plans:
        try:
            rec = score_file(src, paths, score_params, map_options, fmt, force, read, limit)
        except ParameterError as e:  # the same for every input: stop
            fail(e, e.exit_code, traceback)
        except (TT3DError, MemoryError) as e:
            if traceback:
                raise
            if len(plans) == 1:
                fail(e, getattr(e, "exit_code", 1), traceback)
            from tt3d.cli.common import message

            failed += 1
            text = message(e) if isinstance(e, TT3DError) else f"{src}: out of memory"
            typer.echo(f"tt3d: error: {text}", err=True)
            continue
        echo(rec)
    return failed


def _expand(inputs: list[str]) -> list[Path]:
    """Inputs as given; a pattern that names no file is expanded as a glob (natural order;
    ``**`` as tt3d batch reads it, never following folder links)."""
    from tt3d.batch.frames import glob_files, natural_key

    out = []
    for text in inputs:
        if text == "-":
            raise ParameterError("'-' (stdin) cannot be mixed with other inputs")
        if not Path(text).exists() and any(c in text for c in "*?["):
            hits = sorted(glob_files(text), key=lambda q: natural_key(str(q)))
            if not hits:
                raise ParameterError(f"{text!r} matches no file")
            out += hits
        else:
            out.append(Path(text))
    return out


def _plan(inputs, output, map_png, no_map, force, fmt, compress=False):
    """(input, FramePaths) for every input; every output path checked against the others,
    the inputs and existing files before any work."""
    from tt3d.frame import plan_outputs
    from tt3d.io.plan import file_key
    from tt3d.io.rosbag import split_address
    from tt3d.tools.score import default_paths

    srcs = _expand(inputs)
    many = len(srcs) > 1
    folder = output is not None and (str(output).endswith(("/", os.sep)) or
                                     Path(output).is_dir())
    if many and output is not None and not folder:
        raise OutputError(output, "several inputs need -o to be a folder (an existing one, "
                                  "or DIR/ to make it; or no -o: each output goes beside its "
                                  "input)")
    if many and map_png is not None:
        raise ParameterError("--map names one map; with several inputs each map goes "
                             "beside its scored cloud")
    plans = []
    for src in srcs:
        out = None if output is None else Path(output)
        if folder:
            stem = src.name[: -len(src.suffix)] if src.suffix else src.name
            out = Path(output) / f"{stem}.tt3d.ply"
        plans.append((src, default_paths(src, out, map_png, not no_map, compress)))
    seen = {}
    inputs = [split_address(str(s))[0] for s in srcs]
    for src, paths in plans:
        plan_outputs(paths, force, inputs=inputs)
        for p in paths.all():
            key = file_key(p)
            if key in seen:
                raise OutputError(p, f"written for both {seen[key]} and {src}; give -o a "
                                     "folder or rename an input")
            seen[key] = src
    return plans


def _one_stream(src, output, map_png, no_map, params, map_options, fmt, out_fmt, force,
                read, limit, compress=False) -> dict:
    """One input, stdin and/or stdout."""
    from tt3d.tools.score import default_paths, score_file

    piped_in = str(src) == "-"
    out_arg = Path("-") if piped_in and output is None else (
        None if output is None else Path(output))
    with streams(Path(src), out_arg, fmt, out_fmt) as (path, out, to_stdout):
        want_map = not no_map and (map_png is not None or not (piped_in or to_stdout))
        paths = default_paths(path, out, map_png, want_map, compress)
        rec = score_file(path, paths, params, map_options, fmt, force, read, limit)
        rec["input"] = str(src)
        if to_stdout:
            rec["outputs"] = ["-" if p == str(out) else p for p in rec["outputs"]]
        rec["stdout_data"] = to_stdout
        return rec


class _Echo:
    """One line (or one JSON record) per scored input."""

    def __init__(self, as_json: bool, quiet: bool):
        self.as_json, self.quiet = as_json, quiet

    def __call__(self, record: dict) -> None:
        err = record.pop("stdout_data", False)
        if self.as_json:
            typer.echo(json.dumps(record), err=err)
            return
        if self.quiet:
            return
        radii_txt = ", ".join(f"{r:.4g}" for r in record["radii"])
        threshold = record["threshold"]
        typer.echo(f"{record['input']}: {record['valid_points']} of {record['points']} "
                   f"points valid; radii {radii_txt} m; obstacle fraction "
                   f"{pct(record['obstacle_fraction'])} (threshold "
                   f"{'n/a' if threshold is None else format(threshold, '.4g')}); "
                   f"compute {record['compute_s']:.3f} s", err=err)
        for p in record["outputs"]:
            typer.echo(f"  wrote {'stdout' if p == '-' else p}", err=err)
        if record["map"] and "skipped" in record["map"]:
            typer.echo(f"  no map: {record['map']['skipped']}", err=err)

