"""The ``tt3d`` command line: thin commands over ``tt3d.tools`` and ``tt3d.batch``. The only
package that prints or exits. Exit codes: 0 done, 1 data or file error, 2 bad usage.

One module per command family; the options shared by several commands are declared once
in ``tt3d.cli.options``.
"""

from tt3d.cli import batch, figures, files, score, simulate, tiles  # noqa: F401  (registers)
from tt3d.cli.app import app


def main():
    """``tt3d``: usage errors (a flag misspelt, a value of the wrong type) in one line, exit 2;
    the command's own exit code otherwise."""
    import sys

    import typer
    from typer._click.exceptions import NoArgsIsHelpError, UsageError

    try:
        code = app(standalone_mode=False)
    except NoArgsIsHelpError as e:  # ``tt3d`` or ``tt3d score`` alone: the help
        typer.echo(e.ctx.get_help() if e.ctx is not None else str(e), err=True)
        sys.exit(2)
    except UsageError as e:
        where = f" (see {e.ctx.command_path} --help)" if e.ctx is not None else ""
        message = " ".join(e.format_message().split())
        typer.echo(f"tt3d: error: {message}{where}", err=True)
        sys.exit(2)
    except typer.Abort:
        typer.echo("tt3d: interrupted", err=True)
        sys.exit(130)
    except BrokenPipeError:  # stdout closed while printing (a record, a summary)
        from tt3d.cli.common import closed_pipe

        try:
            closed_pipe()
        except typer.Exit as e:
            sys.exit(e.exit_code)
    sys.exit(code if isinstance(code, int) else 0)


__all__ = ["app", "main"]
