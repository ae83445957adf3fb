"""The ``tt3d`` command line: thin commands over ``tt3d.tools`` and ``tt3d.batch``. The only
package that prints or exits. Exit codes: 0 done, 1 data or file error, 2 bad usage.

One module per command family; the options shared by several commands are declared once
in ``tt3d.cli.options``.
"""

from tt3d.cli import batch, figures, files, score, simulate  # noqa: F401  (registers)
from tt3d.cli.app import app


def main():
    app()


__all__ = ["app", "main"]
