"""Writes that never leave a half-written file and never overwrite without ``force``."""

from __future__ import annotations

import os
import tempfile
from contextlib import contextmanager
from pathlib import Path

from tt3d.errors import OutputError


def check_writable(path: Path, force: bool) -> None:
    """Raise OutputError if ``path`` exists (and not ``force``) or its folder is missing."""
    path = Path(path)
    if path.is_dir():
        raise OutputError(path, "is a directory")
    if path.exists() and not force:
        raise OutputError(path, "exists; use force to overwrite", params=("force",))
    if not path.parent.resolve().is_dir():
        raise OutputError(path, f"folder {str(path.parent)!r} does not exist")


@contextmanager
def atomic_path(path: Path, force: bool = False):
    """Yield a temporary path beside ``path``; rename it over ``path`` only on success.

    On any exception the temporary file is removed and ``path`` is left as it was.
    """
    path = Path(path)
    check_writable(path, force)
    _remove_orphans(path)
    try:
        # the temporary name ends in the target's suffix: some writers (LAZ) go by it, and
        # holds the writer's pid: a killed writer's leftover is known as one
        fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.{os.getpid()}.",
                                   suffix=f".part{path.suffix}", dir=path.parent)
    except OSError as e:
        raise OutputError(path, f"cannot write: {e.strerror}") from e
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except OSError as e:
        _unlink(tmp)
        raise OutputError(path, f"cannot write: {e.strerror or e}") from e
    except BaseException:
        _unlink(tmp)
        raise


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
    try:
        os.unlink(p)
    except FileNotFoundError:
        pass


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask
