"""The typer application every command module registers on."""

import sys

import typer

from tt3d import __version__

app = typer.Typer(add_completion=False, no_args_is_help=True,
                  help="Terrain traversability of 3D point clouds, point by point.",
                  context_settings={"help_option_names": ["-h", "--help"]})


def versions() -> str:
    """tt3d's version and its dependencies', one per line."""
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
        typer.echo(versions())
        raise typer.Exit()


@app.callback()
def _root(version: bool = typer.Option(False, "--version", callback=_version_callback,
                                       is_eager=True, help="Versions of tt3d and its "
                                       "dependencies.")):
    """tt3d scores every point of a 3D cloud: high score = obstacle."""
    from tt3d.cli.common import show_notes

    show_notes()  # commands with -q silence them
