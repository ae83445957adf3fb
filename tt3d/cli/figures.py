"""``tt3d sweep`` and ``tt3d view``: the paper's Figs. 2 and 4 of a frame."""

from pathlib import Path

import typer

from tt3d.cli.app import app
from tt3d.cli.common import run
from tt3d.cli.options import FORMAT, QUIET, READ, TRACEBACK, parse_up, uses


@app.command()
@uses(read=READ)
def sweep(
    src: Path = typer.Argument(..., metavar="IN"),
    output: Path = typer.Option(..., "-o", "--output", help="The picture (.png)."),
    scales: str = typer.Option("1..12", help="Scales c: 'a..b' or 'a,b,c'."),
    normals: str = typer.Option("scale", help="'scale' or 'base' normals (as --method paper)."),
    cell: float = typer.Option(0.05, help="Cell size, metres."),
    up: str | None = typer.Option(None, help="Up axis (as tt3d score)."),
    fmt: str | None = FORMAT,
    force: bool = typer.Option(False, "--force", help="Overwrite OUT."),
    quiet: bool = QUIET,
    traceback: bool = TRACEBACK,
    *, read,
):
    """The per-scale deviation of the normals, tau^c, as top-down panels (the paper's Fig. 2)."""
    from tt3d.tools.figures import parse_scales, sweep_file

    def tool():
        return sweep_file(src, output, parse_scales(scales), normals, cell, _up(up), fmt,
                          read, force)

    rec = run(tool, traceback)
    if not quiet:
        typer.echo(f"wrote {rec['output']}: scales {rec['scales'][0]}..{rec['scales'][-1]}")


@app.command("view")
@uses(read=READ)
def view_cmd(
    src: Path = typer.Argument(..., metavar="IN", help="A scored cloud, or any cloud (scored "
                               "with the defaults)."),
    output: Path = typer.Option(..., "-o", "--output", help="The picture (.png)."),
    kind: str = typer.Option("oblique", "--view", help="'oblique' (behind and above the "
                             "sensor) or 'sensor'."),
    up: str | None = typer.Option(None, help="Up axis (as tt3d score)."),
    fmt: str | None = FORMAT,
    force: bool = typer.Option(False, "--force", help="Overwrite OUT."),
    quiet: bool = QUIET,
    traceback: bool = TRACEBACK,
    *, read,
):
    """The scored cloud in 3D, blue traversable to red obstacle (the paper's Fig. 4)."""
    from tt3d.tools.figures import view_file

    def tool():
        return view_file(src, output, kind, None, _up(up), fmt, read, force)

    rec = run(tool, traceback)
    if not quiet:
        typer.echo(f"wrote {rec['output']} ({rec['view']} view, scores from {rec['scores']})")


def _up(text):
    import numpy as np

    up = parse_up(text)
    return None if up is None else np.asarray(up)
