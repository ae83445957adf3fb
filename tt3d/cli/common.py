"""What every command shares: error handling (exit codes, parameter names shown as flags),
``-`` for stdin/stdout, small parsers and the progress bar. Imports no numerics."""

import logging
import re
import shutil
import sys
import tempfile
from contextlib import contextmanager
from pathlib import Path

import typer

from tt3d.errors import InputError, OutputError, ParameterError, TT3DError

#: library parameter name -> the CLI's flag, where it is not ``--`` + name with dashes
FLAGS = {"fmt": "--format", "out_fmt": "--to", "use_flags": "--no-flags",
         "map_png": "--map", "csv": "--csv"}


def flag(name: str) -> str:
    """The CLI flag of a library parameter: ``fuse_cell`` -> ``--fuse-cell``."""
    return FLAGS.get(name, "--" + name.replace("_", "-"))


def message(err: TT3DError) -> str:
    """The error's one line, with the parameters it names shown as the CLI's flags."""
    def as_flags(text: str) -> str:
        # a parameter's name as a word of its own: not inside a file name (a.camera.yaml)
        for name in err.params:
            text = re.sub(rf"(?<![\w.\-/]){re.escape(name)}(?![\w\-]|\.\w)", flag(name),
                          text)
        return text

    if isinstance(err, (InputError, OutputError)):
        return f"{err.path}: {as_flags(err.problem)}"
    if isinstance(err, ParameterError) and err.param:
        return f"{flag(err.param)} {as_flags(err.problem)}"
    return as_flags(str(err))


#: the exit status of a process a closed pipe ended (128 + SIGPIPE), as other Unix tools'
CLOSED_PIPE = 141


def closed_pipe():
    """End quietly after the reader of stdout went away (``tt3d score ... -o - | head``):
    stdout points at /dev/null so that nothing more is tried on it, and the exit status is
    ``CLOSED_PIPE``, with no message."""
    import os
    import sys

    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):  # no real stdout (a test runner's): nothing to silence
        pass
    raise typer.Exit(CLOSED_PIPE)


def fail(err: BaseException, code: int, traceback: bool):
    if traceback:
        raise err
    text = message(err) if isinstance(err, TT3DError) else str(err)
    typer.echo(f"tt3d: error: {text}", err=True)
    raise typer.Exit(code)


@contextmanager
def terminations_interrupt():
    """SIGTERM and SIGHUP (a terminal closed, a job killed politely) end a command like
    Ctrl-C: the write under way removes its temporary file, nothing half-written stays."""
    import signal

    def interrupt(signum, frame):
        raise KeyboardInterrupt

    old = {}
    for sig in (signal.SIGTERM, signal.SIGHUP):
        try:
            old[sig] = signal.signal(sig, interrupt)
        except ValueError:  # not the main thread
            pass
    try:
        yield
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)


class _Notes(logging.Handler):
    """The library's notes (logger ``tt3d``: a choice a user should know of, such as float64
    coordinates in a PCD) as ``tt3d: note: ...`` lines on stderr."""

    def emit(self, record: logging.LogRecord) -> None:
        typer.echo(f"tt3d: note: {record.getMessage()}", err=True)


def show_notes(quiet: bool = False) -> None:
    """Print the library's notes on stderr (none with ``quiet``)."""
    log = logging.getLogger("tt3d")
    for h in [h for h in log.handlers if isinstance(h, (_Notes, logging.NullHandler))]:
        log.removeHandler(h)
    log.addHandler(logging.NullHandler() if quiet else _Notes(logging.WARNING))
    log.propagate = False  # printed here only


def run(fn, traceback: bool = False):
    """``fn()``'s value; a tt3d error becomes one line on stderr and its exit code."""
    try:
        with terminations_interrupt():
            return fn()
    except TT3DError as e:
        fail(e, e.exit_code, traceback)
    except BrokenPipeError:  # the reader went away (``| head``): a quiet end
        closed_pipe()
    except MemoryError:
        fail(RuntimeError("out of memory"), 1, traceback)
    except OSError as e:  # what no tt3d layer turned into its own error: still one line
        where = f"{e.filename}: " if e.filename else ""
        fail(RuntimeError(f"{where}{e.strerror or e}"), 1, traceback)
    except KeyboardInterrupt:
        typer.echo("tt3d: interrupted", err=True)
        raise typer.Exit(130) from None


@contextmanager
def streams(src: Path, out: Path | None, fmt: str | None, out_fmt: str | None):
    """Let ``-`` stand for stdin (IN) and stdout (OUT): stdin is saved to a temporary file
    first, and OUT is written to a temporary file that is copied to stdout on success.
    Yields (input path, output path or None, whether stdout carries data)."""
    with tempfile.TemporaryDirectory(prefix="tt3d-") as tmp:
        stand_ins = {}
        if str(src) == "-":
            if fmt is None:
                raise ParameterError("reading stdin ('-') needs --format (e.g. --format npy)")
            src = Path(tmp) / f"stdin.{fmt}"
            stand_ins[str(src)] = "-"
            with open(src, "wb") as f:
                shutil.copyfileobj(sys.stdin.buffer, f)
        to_stdout = out is not None and str(out) == "-"
        if to_stdout:
            kind = out_fmt or fmt
            if kind is None:
                raise ParameterError("writing stdout ('-o -') needs --to (e.g. --to npy)")
            out = Path(tmp) / f"stdout.{kind}"
            stand_ins[str(out)] = "-"
        try:
            yield src, out, to_stdout
        except (InputError, OutputError) as e:  # name "-", not the temporary copy
            if e.path in stand_ins:
                raise type(e)(stand_ins[e.path], e.problem, e.params) from None
            raise
        if to_stdout and out.exists():
            with open(out, "rb") as f:
                shutil.copyfileobj(f, sys.stdout.buffer)
            sys.stdout.buffer.flush()


def pair(text: str, kind, name: str) -> tuple:
    """'a,b' -> (kind(a), kind(b)); ParameterError naming ``--name`` otherwise."""
    try:
        vals = tuple(kind(p) for p in text.split(","))
    except ValueError:
        vals = ()
    if len(vals) != 2:
        raise ParameterError(f"--{name} takes two comma-separated {kind.__name__}s "
                             f"'fine,coarse', got {text!r}")
    return vals


def memory_limit(gb: float | None) -> int | None:
    """``--max-memory`` GB -> bytes (None: what is free)."""
    if gb is None:
        return None
    if not (gb > 0 and gb < 2 ** 33):
        raise ParameterError(f"--max-memory must be positive GB (below 2^33), got {gb}")
    return int(gb * 2 ** 30)


def frame_list(text: str) -> list[int]:
    """'0,10,20' or '100..200' (inclusive) -> frame indices."""
    try:
        if ".." in text:
            a, b = (int(v) for v in text.split(".."))
            return list(range(a, b + 1))
        return [int(v) for v in text.split(",")]
    except ValueError:
        raise ParameterError(f"--frames must be 'a,b,c' or 'a..b', got {text!r}") from None


def pct(x) -> str:
    return "n/a" if x is None else f"{100 * x:.1f} %"


class Progress:
    """Frames done on stderr: a tqdm bar (rate, ETA, failures) on a terminal; in a piped or
    redirected log, one plain line each tenth of the run (a bar's redraws would fill it)."""

    def __init__(self, quiet: bool, stream=None):
        self.quiet = quiet
        self.stream = stream or sys.stderr
        self.bar = None
        self.failed = 0
        self.done = self.total = 0
        self.shown = 0
        self.t0 = 0.0

    def start(self, total: int, done: int) -> None:
        import time

        self.total, self.done, self.shown, self.t0 = total, done, done, time.perf_counter()
        if self.quiet or not self.stream.isatty():
            return
        from tqdm import tqdm

        self.bar = tqdm(total=total, initial=done, unit="frame", file=self.stream,
                        dynamic_ncols=True, smoothing=0.05, desc="tt3d batch")

    def __call__(self, n: int, failed: int) -> None:
        self.failed += failed
        self.done += n
        if self.bar is not None:
            if failed:
                self.bar.set_postfix(failed=self.failed, refresh=False)
            self.bar.update(n)
        elif not self.quiet and self.done - self.shown >= max(1, self.total // 10):
            self._line()

    def _line(self) -> None:
        import time

        self.shown = self.done
        print(f"tt3d batch: {self.done}/{self.total} frames, {self.failed} failed, "
              f"{time.perf_counter() - self.t0:.1f} s", file=self.stream, flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
