"""Writes that never leave a half-written file and never overwrite without ``force``."""

from __future__ import annotations

import os
import tempfile
from contextlib import contextmanager
from pathlib import Path

from tt3d.errors import OutputError


def check_writable(path: Path, force: bool) -> None:
    """Raise OutputError if ``path`` exists (and not ``force``), is a folder, or its folder
    cannot be made (a file stands where a folder would go). A missing folder is made when
    the file is written (``atomic_path``)."""
    path = Path(path)
    if path.is_dir():
        raise OutputError(path, "is a directory")
    if path.exists() and not force:
        raise OutputError(path, "exists; use force to overwrite", params=("force",))
    _check_makeable(path.parent, path)


def check_folder(folder: Path) -> None:
    """Raise OutputError if ``folder`` cannot be an output folder (it, or what would be its
    parent, is a file); a missing folder is made by the first write into it."""
    _check_makeable(folder, folder)


def _missing(folder: Path) -> tuple[list[Path], Path]:
    """(the missing folders on the way to ``folder``, deepest first; the nearest that
    exists)."""
    missing, p = [], Path(folder)
    while not p.exists():
        missing.append(p)
        p = p.parent
    return missing, p


def _check_makeable(folder: Path, name) -> None:
    """OutputError naming ``name`` if a file stands where ``folder`` or a parent would go."""
    _, existing = _missing(Path(folder).resolve())
    if not existing.is_dir():
        raise OutputError(name, f"{str(existing)!r} is a file, not a folder")


@contextmanager
def atomic_path(path: Path, force: bool = False):
    """Yield a temporary path beside ``path``; rename it over ``path`` only on success.

    On any exception the temporary file is removed and ``path`` is left as it was.
    """
    path = Path(path)
    check_writable(path, force)
    made = _make_folders(path.parent)
    _remove_orphans(path)
    tmp = None
    try:
        # a signal (Ctrl-C, SIGTERM) between the file's creation and this ``try`` taking
        # charge of it would leave it behind: held back until ``tmp`` is known
        with _signals_deferred():
            # the temporary name ends in the target's suffix: some writers (LAZ) go by it,
            # and holds the writer's pid: a killed writer's leftover is known as one
            try:
                fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.{os.getpid()}.",
                                           suffix=f".part{path.suffix}", dir=path.parent)
            except OSError as e:
                raise OutputError(path, f"cannot write: {e.strerror}") from e
            os.close(fd)
        yield Path(tmp)
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except OSError as e:
        _unlink(tmp)
        _remove_folders(made)
        raise OutputError(path, f"cannot write: {e.strerror or e}") from e
    except BaseException:
        _unlink(tmp)
        _remove_folders(made)
        raise


@contextmanager
def _signals_deferred():
    """SIGINT, SIGTERM and SIGHUP received inside are delivered at its end (to the handlers
    in place before), not in the middle. Only the main thread handles signals."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    got, old = [], {}
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        before = signal.getsignal(sig)
        if before is not None:  # None: a handler not set from Python, left alone
            old[sig] = signal.signal(sig, lambda signum, frame: got.append(signum))
    try:
        yield
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)
        for sig in got:
            signal.raise_signal(sig)


def _make_folders(folder: Path) -> list[Path]:
    """Make ``folder`` and its missing parents; return those made, deepest first."""
    made, _ = _missing(folder)
    for p in reversed(made):
        try:
            p.mkdir()
        except FileExistsError:
            pass
        except OSError as e:
            raise OutputError(p, f"cannot make the folder: {e.strerror}") from e
    return made


def _remove_folders(made: list[Path]) -> None:
    """A failed write leaves no folder it made (only empty ones are removed)."""
    for p in made:
        try:
            p.rmdir()
        except OSError:
            return


def _remove_orphans(path: Path) -> None:
    """Remove the temporary files earlier writes of ``path`` left when their process was
    killed (SIGKILL leaves no chance to clean up): those whose writer's pid is gone."""
    prefix = f".{path.stem}."
    try:
        names = os.listdir(path.parent)
    except OSError:
        return
    for name in names:
        if not (name.startswith(prefix) and name.endswith(f".part{path.suffix}")):
            continue
        pid = name[len(prefix):].split(".", 1)[0]
        if pid.isdigit() and not _alive(int(pid)):
            _unlink(path.parent / name)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _unlink(p) -> None:
    if p is None:
        return
    try:
        os.unlink(p)
    except FileNotFoundError:
        pass


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask
