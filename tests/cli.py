"""Run the ``tt3d`` command in this process (typer's CliRunner): what a subprocess would
print and return, without a new interpreter's start-up for every call. Tests that need a
real process (kill, resume, the ``python -m tt3d`` entry point) use subprocess instead."""

import os
import traceback
from contextlib import contextmanager
from typing import NamedTuple

from typer.testing import CliRunner

from tt3d.cli import app


class Run(NamedTuple):
    """The fields of ``subprocess.CompletedProcess`` the tests read."""

    returncode: int
    stdout: str
    stderr: str
    stdout_bytes: bytes


@contextmanager
def _cwd(path):
    if path is None:
        yield
        return
    before = os.getcwd()
    os.chdir(path)
    try:
        yield
    finally:
        os.chdir(before)


def tt3d(*args, input=None, cwd=None, check: bool = False) -> Run:
    """``tt3d ARGS...``; an unexpected exception shows as a traceback on stderr, exit 1,
    as it would from the real command."""
    with _cwd(cwd):
        r = CliRunner().invoke(app, [str(a) for a in args], input=input)
    stderr = r.stderr
    if r.exception is not None and not isinstance(r.exception, SystemExit):
        stderr += "Traceback (most recent call last):\n" + "".join(
            traceback.format_exception(r.exception))
    run = Run(r.exit_code, r.stdout, stderr, r.stdout_bytes)
    if check and run.returncode != 0:
        raise AssertionError(f"tt3d {' '.join(map(str, args))} exited {run.returncode}: "
                             f"{stderr}")
    return run
