"""Freed memory kept for the next score: glibc's allocator told not to hand it back.

A score allocates and frees arrays of megabytes (cube moments, neighbour tables, the
envelope's dense grids). With glibc's defaults, each one larger than the allocator's
moving threshold (128 kB to 32 MB) is a fresh ``mmap`` and each freed heap top is returned
to the system, so the next score touches new pages again: 10,700 page faults a RELLIS-3D
OS1 scan and 16,800 at 10^6 points, measured with ``getrusage``. ``retain_freed_memory``
sets, once per process, ``M_MMAP_THRESHOLD`` to 256 MB (smaller arrays come from the
heap) and ``M_TRIM_THRESHOLD`` to 1 GB (freed memory stays in the heap for reuse): no
faults after the first score, the scan 158 -> 120 ms and 10^6 points 1.32 -> 1.05 s (the
same settings by environment against none, one session; docs/performance.md). The cost:
the process keeps up to 1 GB of freed heap, what its largest score freed, until it exits;
a robot's scoring loop reuses it every frame.

Nothing is changed where the allocator is not glibc's (macOS, Windows, musl) or where the
user has chosen its behaviour (any of ``MALLOC_MMAP_THRESHOLD_``,
``MALLOC_TRIM_THRESHOLD_``, ``MALLOC_TOP_PAD_`` or ``GLIBC_TUNABLES`` set), and
``TT3D_KEEP_HEAP=0`` turns it off.
"""

from __future__ import annotations

import ctypes
import os
import sys
import threading

MMAP_THRESHOLD = 256 * 2**20  # bytes: arrays smaller than this come from the heap
TRIM_THRESHOLD = 2**30  # bytes: freed heap kept up to this much
_M_TRIM_THRESHOLD = -1  # glibc's mallopt parameters (malloc.h)
_M_MMAP_THRESHOLD = -3
_USER_CHOICE = ("MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_", "MALLOC_TOP_PAD_",
                "GLIBC_TUNABLES")

_lock = threading.Lock()
_done: dict[int, bool] = {}  # process id -> whether it is in effect (a fork inherits it)


def retain_freed_memory() -> bool:
    """Tell glibc's allocator, once per process, to keep freed memory (module doc).
    Returns whether it is in effect."""
    with _lock:
        pid = os.getpid()
        if pid not in _done:
            _done[pid] = _set()
        return _done[pid]


def _set() -> bool:
    if not sys.platform.startswith("linux") or os.environ.get("TT3D_KEEP_HEAP") == "0":
        return False
    if any(name in os.environ for name in _USER_CHOICE):
        return False
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):  # not glibc (musl has no mallopt)
        return False
    mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
    mallopt.restype = ctypes.c_int
    return bool(mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD)) and \
        bool(mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD))
