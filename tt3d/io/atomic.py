"""Writes that never leave a half-written file and never overwrite without ``force``."""

from __future__ import annotations

import os
import shutil
import stat
import tempfile
from contextlib import contextmanager
from pathlib import Path

from tt3d.errors import OutputError


def target_kind(path: Path) -> str:
    """What stands at ``path`` (links followed): "missing", "file" (a regular file),
    "folder", "stream" (a character device or a FIFO: written into, as ``cp`` and ``tee``
    do, never replaced) or "other" (a block device, a socket: never written)."""
    try:
        mode = os.stat(path).st_mode
    except (FileNotFoundError, NotADirectoryError):  # (a file where a folder would go:
        return "missing"  # ``_check_makeable`` says so)
    except OSError as e:  # a link loop, a name too long, a folder we may not enter
        raise OutputError(path, f"cannot write: {e.strerror or e}") from None
    if stat.S_ISREG(mode):
        return "file"
    if stat.S_ISDIR(mode):
        return "folder"
    if stat.S_ISCHR(mode) or stat.S_ISFIFO(mode):
        return "stream"
    return "other"


def check_writable(path: Path, force: bool, streams: bool = True) -> str:
    """Raise OutputError if ``path`` cannot be written: an existing regular file (unless
    ``force``), a folder, a block device or socket, a character device or FIFO where only a
    file will do (not ``streams``: a file that is reopened, such as the HDF5 results), or a
    missing folder that cannot be made (a file stands where a folder would go). A missing
    folder is made when the file is written (``atomic_path``). Returns ``target_kind``."""
    path = Path(path)
    kind = target_kind(path)
    if kind == "folder":
        raise OutputError(path, "is a directory")
    if kind == "other" or (kind == "stream" and not streams):
        raise OutputError(path, "is a device, FIFO or socket, not a regular file: tt3d "
                                "does not write " + ("into it" if kind == "other" else
                                                     "this output into one"))
    if kind == "file" and not force:
        raise OutputError(path, "exists; use force to overwrite", params=("force",))
    if kind == "missing":
        _check_makeable(path.parent, path)
    return kind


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
    """Yield a temporary path for the file ``path``; put it in place only on success.

    A regular file (or none) at ``path``: the temporary file lies beside it and is renamed
    over it; a link is followed (the link stays, its file is replaced). A character device
    or FIFO: the temporary file lies in the system's temporary folder and its bytes are
    copied into the device at the end (nothing half-written reaches it; ``/dev/full``
    fails with a full disk). On any exception the temporary file is removed and ``path``
    is left as it was.
    """
    path = Path(path)
    if check_writable(path, force) == "stream":
        with _streamed(path) as tmp:
            yield tmp
        return
    path = path.resolve() if path.is_symlink() else path
    made = make_folders(path.parent)
    _remove_orphans(path)
    tmp = None
    try:
        # a signal (Ctrl-C, SIGTERM) between the file's creation and this ``try`` taking
        # charge of it would leave it behind: held back until ``tmp`` is known
        with _signals_deferred():
            tmp = _temporary(path, path.parent)
        yield Path(tmp)
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except OSError as e:
        _unlink(tmp)
        remove_folders(made)
        raise OutputError(path, f"cannot write: {e.strerror or e}") from e
    except BaseException:
        _unlink(tmp)
        remove_folders(made)
        raise


def _temporary(path: Path, folder) -> str:
    """A new empty file in ``folder`` named after ``path``: its suffix (some writers, LAZ,
    go by it) and the writer's pid (a killed writer's leftover is known as one)."""
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.{os.getpid()}.",
                                   suffix=f".part{path.suffix}", dir=folder)
    except OSError as e:
        raise OutputError(path, f"cannot write: {e.strerror}") from e
    os.close(fd)
    return tmp


@contextmanager
def _streamed(path: Path):
    """A temporary file whose bytes go into the device or FIFO ``path`` on success."""
    tmp = None
    try:
        with _signals_deferred():
            tmp = _temporary(path, None)
        yield Path(tmp)
        with open(tmp, "rb") as src, open(path, "wb") as dst:
            shutil.copyfileobj(src, dst, 1 << 20)
    except OSError as e:
        raise OutputError(path, f"cannot write: {e.strerror or e}") from e
    finally:
        _unlink(tmp)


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


def make_folders(folder: Path) -> list[Path]:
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


def remove_folders(made: list[Path]) -> None:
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
