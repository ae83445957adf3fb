"""``tt3d info``, ``tt3d convert`` and ``tt3d formats``: files, not scores (no numba)."""

import json
from pathlib import Path

import typer

from tt3d.cli.app import app
from tt3d.cli.common import run, show_notes, streams
from tt3d.cli.options import AS_JSON, COMPRESS, FORMAT, QUIET, READ, TRACEBACK, uses


@app.command()
@uses(read=READ)
def info(
    src: Path = typer.Argument(..., metavar="IN"),
    fmt: str | None = FORMAT,
    as_json: bool = AS_JSON,
    traceback: bool = TRACEBACK,
    *, read,
):
    """Points, organized shape, fields, invalid count and bounds of IN."""
    from tt3d.tools.info import describe

    def tool():
        with streams(src, None, fmt, None) as (path, _, _):
            return describe(path, fmt, read) | {"input": str(src)}

    rec = run(tool, traceback)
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
@uses(read=READ)
def convert(
    src: Path = typer.Argument(..., metavar="IN"),
    dst: Path = typer.Argument(..., metavar="OUT", help="Output; format from the suffix "
                               "(.pcd .ply .npz .npy .las .laz)."),
    fmt: str | None = FORMAT,
    out_fmt: str | None = typer.Option(None, "--to", help="Output format, if OUT's suffix "
                                          "does not say it."),
    force: bool = typer.Option(False, "--force", help="Overwrite OUT."),
    compress: bool = COMPRESS,
    as_json: bool = AS_JSON,
    quiet: bool = QUIET,
    traceback: bool = TRACEBACK,
    *, read,
):
    """Convert IN to OUT (any readable format to PCD, PLY, NPZ, NPY or LAS), organization
    kept."""
    from tt3d.tools.info import convert_file

    def tool():
        with streams(src, dst, fmt, out_fmt) as (path, out, to_stdout):
            rec = convert_file(path, out, fmt, out_fmt or (fmt if to_stdout else None), force,
                               read, compress)
            return rec | {"input": str(src), "output": str(dst), "stdout_data": to_stdout}

    show_notes(quiet)
    rec = run(tool, traceback)
    err = rec.pop("stdout_data")
    if as_json:
        typer.echo(json.dumps(rec), err=err)
    elif not quiet:
        typer.echo(f"{rec['input']} -> {rec['output']}: {rec['points']} points, shape "
                   f"{' x '.join(map(str, rec['shape']))}, {rec['valid']} valid", err=err)


@app.command()
def formats(as_json: bool = AS_JSON):
    """The formats tt3d reads and writes."""
    from tt3d import io
    from tt3d.io.mapfiles import MAP_PRODUCTS
    from tt3d.io.options import USED_BY

    rec = {"read": sorted(io.READERS), "write": sorted(io.WRITERS),
           "convert": sorted(io.CLOUD_WRITERS), "map": [s[1:] for s in MAP_PRODUCTS],
           "map_products": {s[1:]: what for s, what in MAP_PRODUCTS.items()},
           "formats": {n: {"suffixes": list(f.suffixes), "description": f.description,
                           "read": f.read is not None, "write": f.write is not None,
                           "read_options": [o for o, users in USED_BY.items() if n in users]
                           + (["shape"] if f.read is not None else [])}
                       for n, f in io.FORMATS.items()}}
    if as_json:
        typer.echo(json.dumps(rec))
        return
    typer.echo(f"{'format':7} {'read':5} {'write':6} {'suffixes':22} description")
    for n, f in rec["formats"].items():
        typer.echo(f"{n:7} {'yes' if f['read'] else '':5} {'yes' if f['write'] else '':6} "
                   f"{' '.join(f['suffixes']):22} {f['description']}")
    typer.echo("maps (--map's suffix picks one):")
    for suffix, what in rec["map_products"].items():
        typer.echo(f"  .{suffix:6} {what}")
