"""Every path a command will write, checked together before any work: no two outputs on one
file, no output on an input, no existing file without ``force``, no missing folder."""

from __future__ import annotations

import os
from pathlib import Path

from tt3d.errors import OutputError
from tt3d.io.atomic import check_writable


def file_key(path) -> tuple:
    """What makes two paths one file: the resolved path, and for an existing file its
    device and inode (hard links, bind mounts)."""
    p = Path(path).expanduser().resolve()
    try:
        st = os.stat(p)
        return ("inode", st.st_dev, st.st_ino)
    except OSError:
        return ("path", str(p))


def check_plan(outputs, inputs=(), force: bool = False, replaceable=()) -> None:
    """Raise OutputError naming the first problem of a set of outputs.

    outputs : every file the command will write (a map's grid and sidecar included).
    inputs : every file it reads; none may be written.
    replaceable : outputs that may exist without ``force`` (a resumed run's own files).
    """
    seen: dict[tuple, Path] = {}
    for p in map(Path, outputs):
        key = file_key(p)
        if key in seen:
            raise OutputError(p, f"two outputs would write this file ({seen[key]} and {p})")
        seen[key] = p
    for src in map(Path, inputs):
        key = file_key(src)
        if key in seen:
            raise OutputError(seen[key], "is an input of this run; choose another output path")
    own = {file_key(p) for p in replaceable}
    for p in map(Path, outputs):
        check_writable(p, force or file_key(p) in own)
