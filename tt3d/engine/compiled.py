"""Whether numba must compile the engine's kernels in this process (none cached yet): the
first run after an install compiles them once (about 12 s of kernels, listed in
``bench/compile_times.py``) and caches the machine code; every later run loads it. The
score says so, once, before it starts, and on a machine with a second core starts a helper
process that compiles the later stages' kernels meanwhile (``tt3d.engine.warmup``)."""

from __future__ import annotations

import atexit
import logging
import multiprocessing
import os
import subprocess
import sys

_TOLD = False
#: set to 0 to compile in the scoring process only
HELPER_ENV = "TT3D_COMPILE_HELPER"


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


def tell_if_compiling(method: str = "terrain") -> None:
    """Log (logger ``tt3d``; the CLI prints it as a note) that the kernels compile now,
    when nothing is cached; once a process. For the default ``method`` on two engine
    threads or more (``threads.thread_count``: the caller's), also start the helper that
    compiles the later stages (``start_warmup``)."""
    from tt3d.engine import threads

    global _TOLD
    if _TOLD:
        return
    _TOLD = True
    if nothing_cached(kernels()):
        logging.getLogger("tt3d").warning(
            "compiling the engine's kernels for this machine, once (about 10 seconds; "
            "later runs load them from numba's cache)")
        if method == "terrain" and threads.thread_count() >= 2:
            start_warmup()


def start_warmup() -> subprocess.Popen | None:
    """Start ``python -m tt3d.engine.warmup`` (same interpreter, same environment, so the
    same numba cache), stopped when this process exits; None where it would compete with
    its own kind: in a worker process of a pool (each worker compiles, as before), or when
    ``TT3D_COMPILE_HELPER=0``."""
    if os.environ.get(HELPER_ENV, "1") == "0" or multiprocessing.parent_process() is not None:
        return None
    import tt3d

    # run from the folder that holds this tt3d, so that -m finds this one (not another in
    # the caller's folder), even where a script found it through its own sys.path
    package_parent = os.path.dirname(os.path.dirname(os.path.abspath(tt3d.__file__)))
    env = dict(os.environ, **{HELPER_ENV: "0"})
    if env.get("NUMBA_CACHE_DIR"):  # the same cache from another folder
        env["NUMBA_CACHE_DIR"] = os.path.abspath(env["NUMBA_CACHE_DIR"])
    try:
        helper = subprocess.Popen([sys.executable, "-m", "tt3d.engine.warmup"],
                                  cwd=package_parent, env=env, stdin=subprocess.DEVNULL,
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    except OSError:  # no helper: this process compiles everything, as it would anyway
        return None
    atexit.register(_stop, helper)
    return helper


def _stop(helper: subprocess.Popen) -> None:
    """Stop the helper if it still runs when the scoring process exits (numba writes each
    cache file under a temporary name and renames it: a stopped helper leaves no half
    file in use)."""
    if helper.poll() is None:
        helper.terminate()
        try:
            helper.wait(timeout=5)
        except subprocess.TimeoutExpired:
            helper.kill()
