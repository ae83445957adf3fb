"""Loaders and writers, in registries keyed by format name.

``READERS[fmt](path) -> Cloud``; ``WRITERS[fmt](path, cloud, result)`` writes a scored cloud.
The CLI's choices, ``tt3d formats`` and the tests all come from these dicts.
"""

from __future__ import annotations

from pathlib import Path

from tt3d.cloud import Cloud
from tt3d.errors import InputError, OutputError
from tt3d.io import npy, pcd, ply
from tt3d.io.atomic import atomic_path
from tt3d.io.columns import scored_columns

READERS = {"pcd": pcd.read, "ply": ply.read, "npy": npy.read_npy, "npz": npy.read_npz}


def _write_table(module):
    def write(path, cloud, result):
        module.write(path, scored_columns(cloud, result), cloud.shape, cloud.origin)
    return write


WRITERS = {"ply": _write_table(ply), "pcd": _write_table(pcd), "npz": npy.write_npz}


def format_of(path, registry: dict, override: str | None = None) -> str:
    """The format name for ``path``: ``override`` if given, else its suffix."""
    fmt = override or Path(path).suffix.lower().lstrip(".")
    if fmt not in registry:
        known = ", ".join(sorted(registry))
        what = f"format {override!r}" if override else "unknown format"
        err = InputError if registry is READERS else OutputError
        raise err(path, f"{what}; known: {known}; use --format" if registry is READERS
                  else f"{what}; known: {known}")
    return fmt


def load(path, fmt: str | None = None) -> Cloud:
    """Read a cloud; any failure is an InputError naming the file and the problem."""
    fmt = format_of(path, READERS, fmt)
    p = Path(path)
    if p.is_dir():
        raise InputError(path, "is a directory, not a point-cloud file")
    try:
        return READERS[fmt](p)
    except InputError:
        raise
    except OSError as e:
        raise InputError(path, e.strerror or str(e)) from None
    except (ValueError, TypeError, IndexError, KeyError, UnicodeDecodeError) as e:
        raise InputError(path, f"cannot read as {fmt}: {e}") from None


def save(path, cloud: Cloud, result, fmt: str | None = None, force: bool = False) -> None:
    """Write a scored cloud atomically (temporary file, then rename)."""
    fmt = format_of(path, WRITERS, fmt)
    with atomic_path(Path(path), force) as tmp:
        WRITERS[fmt](tmp, cloud, result)
