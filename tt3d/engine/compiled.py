"""Whether numba must compile the engine's kernels in this process (none cached yet): the
first run after an install compiles them once (25-35 s on 2 cores, kernel by kernel in
``bench/compile_times.py``) and caches the machine code; every later run loads it. The
score says so, once, before it starts."""

from __future__ import annotations

import logging

_TOLD = False


def kernels() -> list:
    """Every numba kernel of the engine (dispatchers compiled with ``cache=True``)."""
    from numba.core.registry import CPUDispatcher

    from tt3d.engine import cells, ground, kdtree, normals, terrain

    return [v for m in (cells, ground, kdtree, normals, terrain) for v in vars(m).values()
            if isinstance(v, CPUDispatcher)]


def nothing_cached(dispatchers) -> bool:
    """True when none of ``dispatchers`` has machine code in numba's cache for this source
    (its index absent or stale); False also when numba's cache cannot be asked."""
    try:
        return not any(d._cache._cache_file._load_index() for d in dispatchers)
    except Exception:  # numba's cache internals moved: say nothing rather than fail
        return False


def tell_if_compiling() -> None:
    """Log (logger ``tt3d``; the CLI prints it as a note) that the kernels compile now,
    when nothing is cached; once a process."""
    global _TOLD
    if _TOLD:
        return
    _TOLD = True
    if nothing_cached(kernels()):
        logging.getLogger("tt3d").warning(
            "compiling the engine's kernels for this machine, once (about 15 seconds; "
            "later runs load them from numba's cache)")
