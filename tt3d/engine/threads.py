"""The engine's threads. Every numba kernel is serial and releases the GIL (``nogil``);
the parallel ones take a range of their outer loop (``lo``, ``hi``), and ``split`` runs
that range over a few Python threads in contiguous runs that the threads take as they
finish. Why not numba's ``prange``: its parallel loops cost a third of a first run's
compiling (the demo frame 23-30 s -> 16-26 s without them, ``bench/compile_times.py``)
and start a threading layer in every process. A kernel's iterations write disjoint rows,
so the result does not depend on the thread count (tested).

``engine_threads(n)`` sets the count for the calling thread (as ``numba.set_num_threads``
did: concurrent callers keep their own) and restores it after. While any engine block
runs, BLAS (numpy's OpenBLAS, through threadpoolctl) uses one thread (``blas_serial``):
OpenBLAS's own workers spin for a while after each call and took the cores from the
engine's threads (the demo frame's whole score 156 -> 103 ms on 2 cores, measured in
``bench/run.py``; outputs bit for bit the same on every cloud of ``bench/accuracy.py``).
"""

from __future__ import annotations

import itertools
import os
import sys
import threading
from concurrent.futures import ThreadPoolExecutor, wait
from contextlib import contextmanager

PIECES = 8  # runs of iterations a thread, taken in turn

_local = threading.local()
_pools: dict[int, ThreadPoolExecutor] = {}  # process id -> pool (a forked child makes its own)
_besides: dict[int, ThreadPoolExecutor] = {}  # process id -> the thread of ``beside``
_pools_lock = threading.Lock()


def max_threads() -> int:
    """The most threads a kernel may use: ``NUMBA_NUM_THREADS`` where the environment sets
    it (numba's own knob, which users of numba know), else the machine's cores."""
    given = os.environ.get("NUMBA_NUM_THREADS", "")
    return max(1, int(given)) if given.strip().isdigit() else (os.cpu_count() or 1)


def thread_count() -> int:
    """The calling thread's engine thread count (``engine_threads``; default all)."""
    return getattr(_local, "count", 0) or max_threads()


@contextmanager
def engine_threads(n: int):
    """Run the kernels called in this block on ``n`` threads (at most ``max_threads()``),
    then restore the caller's count: scoring leaves no global state behind."""
    before = getattr(_local, "count", 0)
    _local.count = max(1, min(int(n), max_threads()))
    try:
        with blas_serial():
            yield
    finally:
        _local.count = before


_blas_lock = threading.Lock()
_blas = {"users": 0, "limiter": None, "controller": None, "modules": 0}


@contextmanager
def blas_serial():
    """BLAS libraries on one thread while the block runs (nested and concurrent blocks
    share one limit: the first sets it, the last restores what was there before). The
    libraries are found once (1.6 ms) and again whenever modules were imported since
    (scipy loads a BLAS of its own)."""
    with _blas_lock:
        if _blas["users"] == 0:
            if _blas["controller"] is None or _blas["modules"] != len(sys.modules):
                from threadpoolctl import ThreadpoolController

                _blas["controller"] = ThreadpoolController()
                _blas["modules"] = len(sys.modules)
            _blas["limiter"] = _blas["controller"].limit(limits=1, user_api="blas")
        _blas["users"] += 1
    try:
        yield
    finally:
        with _blas_lock:
            _blas["users"] -= 1
            if _blas["users"] == 0:
                _blas["limiter"].restore_original_limits()
                _blas["limiter"] = None


def _pool() -> ThreadPoolExecutor:
    pid = os.getpid()
    with _pools_lock:
        pool = _pools.get(pid)
        if pool is None:
            pool = _pools[pid] = ThreadPoolExecutor(max_workers=max(1, max_threads() - 1),
                                                    thread_name_prefix="tt3d-engine")
        return pool


def _beside_pool() -> ThreadPoolExecutor:
    pid = os.getpid()
    with _pools_lock:
        pool = _besides.get(pid)
        if pool is None:
            pool = _besides[pid] = ThreadPoolExecutor(max_workers=1,
                                                      thread_name_prefix="tt3d-beside")
        return pool


@contextmanager
def beside(fn, *args):
    """Start ``fn(*args)`` on a thread of its own, its kernels on one engine thread, while
    the block runs on the caller's: yields a function that waits for ``fn``'s value (or
    re-raises its error). The block does not end before ``fn`` has (also when it raises).
    For serial work that can overlap the caller's: its thread fills the time a core would
    idle in the caller's own serial parts. With a thread count of 1 ``fn`` runs first, in
    the caller's thread: a worker given one core gets no second thread."""
    if thread_count() < 2:
        value = fn(*args)
        yield lambda: value
        return

    def on_one_thread():
        with engine_threads(1):
            return fn(*args)

    future = _beside_pool().submit(on_one_thread)
    try:
        yield future.result
    finally:
        wait([future])


def split(kernel, n: int, *args) -> None:
    """Call ``kernel(lo, hi, *args)`` over ``range(n)`` on ``thread_count()`` threads (the
    calling one and the engine's pool): the range is cut into ``PIECES`` contiguous runs a
    thread, which the threads take in turn as they finish (work per iteration varies: a
    walk in a dense region costs more); returns when all are done, re-raising the first
    error."""
    t = max(1, min(thread_count(), n))
    if t == 1:
        kernel(0, n, *args)
        return
    pieces = min(n, t * PIECES)
    bounds = [n * k // pieces for k in range(pieces + 1)]
    taken = itertools.count()  # next() on a count is atomic under the GIL

    def work():
        for k in iter(taken.__next__, None):
            if k >= pieces:
                return
            kernel(bounds[k], bounds[k + 1], *args)

    others = [_pool().submit(work) for _ in range(t - 1)]
    try:
        work()
    finally:
        for f in others:
            f.result()
