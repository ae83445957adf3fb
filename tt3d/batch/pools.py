"""Where frames are scored: a local process pool or a Dask distributed cluster.

Both take jobs (``submit``) while ``can_submit()`` (a bounded window, so memory does not grow
with the sequence) and hand back finished FrameResults (``results``). A worker that dies
(killed, out of memory) fails only the frame that killed it: the frames that were running
beside it are rerun one at a time, and a frame that kills its worker when alone is recorded
as failed.
"""

from __future__ import annotations

import collections
import multiprocessing
import os
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool

from tt3d.batch.work import failed, init_worker, score_frame, worker_version
from tt3d.errors import ParameterError

DIED = "the worker process died scoring this frame (killed, or out of memory)"
#: worker processes a core at most (``--workers``)
MAX_WORKERS_PER_CORE = 4
#: bytes a worker process holds before it reads a frame (interpreter, numpy, numba, engine)
WORKER_BYTES = 300 * 2 ** 20


def check_workers(workers: int, local: bool = True) -> None:
    """ParameterError naming ``workers`` for more than ``MAX_WORKERS_PER_CORE`` a core
    (more only compete for the cores) or, for local processes, more than the free memory
    holds (``WORKER_BYTES`` each): ``tt3d batch`` and ``tt3d tiles`` alike."""
    cores = os.cpu_count() or 1
    if workers > MAX_WORKERS_PER_CORE * cores:
        raise ParameterError("workers", f"must be at most {MAX_WORKERS_PER_CORE * cores} "
                                        f"({MAX_WORKERS_PER_CORE} a core here: more only "
                                        f"compete for the cores), got {workers}")
    if workers and local:
        from tt3d import memory

        room = memory.available_bytes()
        if room is not None and workers * WORKER_BYTES > room:
            raise ParameterError("workers", f"{workers} worker processes need about "
                                            f"{workers * WORKER_BYTES / 2 ** 30:.1f} GB "
                                            f"(each loads the engine), {room / 2 ** 30:.1f} GB "
                                            "are free")


class LocalPool:
    """``workers`` processes (spawned: no state shared with the client) running ``fn``
    (a module-level function of a Job, ``score_frame``)."""

    def __init__(self, workers: int, fn=score_frame, frame_timeout: float = 0.0):
        self.workers = workers
        self.fn = fn
        self.frame_timeout = frame_timeout  # seconds from the start of work; 0 = none
        self.started: dict = {}  # future -> when its worker started it (monotonic)
        self.window = 2 * workers
        self.running: dict = {}
        self.suspects: collections.deque = collections.deque()
        self.solo = False
        self._new()

    def _new(self) -> None:
        # (frame index, time) as workers start frames; a new queue with each new pool, so a
        # worker killed while writing to it cannot block the next pool's
        self.starts = SPAWN.SimpleQueue()
        self.by_index = {}
        self.ex = ProcessPoolExecutor(self.workers, WorkerContext(), initializer=init_process,
                                      initargs=(self.starts, os.getpid()))

    def can_submit(self) -> bool:
        return not self.suspects and not self.solo and len(self.running) < self.window

    def busy(self) -> int:
        return len(self.running) + len(self.suspects)

    def submit(self, job) -> None:
        fut = self.ex.submit(_started, self.fn, job)
        self.running[fut] = job
        self.by_index[job.ref.index] = fut

    def _note_starts(self) -> None:
        """The frames workers have begun since the last look: their clocks start now."""
        while not self.starts.empty():
            index, t = self.starts.get()
            fut = self.by_index.get(index)
            if fut is not None and fut in self.running:
                self.started[fut] = t

    def results(self, timeout: float) -> list:
        if self.suspects and not self.running:  # rerun a frame that was beside a death
            self.solo = True
            self.submit(self.suspects.popleft())
        done, _ = wait(list(self.running), timeout, FIRST_COMPLETED)
        out, broken = [], False
        self._note_starts()
        late = self._late()
        if late is not None and late not in done:  # a frame that hangs: stop its worker
            job = self.running.pop(late)
            self.started.pop(late, None)
            out.append(failed(job, f"{job.ref.address}: not done after {self.frame_timeout:g}"
                                   " s (--frame-timeout); its worker was stopped"))
            broken = True
        for fut in done:
            self.started.pop(fut, None)
            job = self.running.pop(fut)
            self.by_index.pop(job.ref.index, None)
            try:
                out.append(fut.result())
            except BrokenProcessPool:
                broken = True
                if self.solo:
                    out.append(failed(job, f"{job.ref.address}: {DIED}"))
                else:
                    self.suspects.append(job)
            except Exception as e:  # pickling and the like: the frame fails, not the run
                out.append(failed(job, f"{job.ref.address}: {type(e).__name__}: {e}"))
        if broken:
            self.suspects.extend(self.running.values())
            self.running.clear()
            self.started.clear()
            self._kill()
            self.ex.shutdown(wait=False, cancel_futures=True)
            self._new()
        if not self.running:
            self.solo = False
        return sorted(out, key=lambda r: r.index)

    def _late(self):
        """The oldest running future past the frame timeout, if any."""
        if not self.frame_timeout or not self.started:
            return None
        fut, t0 = min(self.started.items(), key=lambda kv: kv[1])
        return fut if time.monotonic() - t0 > self.frame_timeout else None

    def _kill(self) -> None:
        kill_workers(self.ex)

    def stop(self) -> None:
        """Stop now: running frames are abandoned (``--resume`` reruns them)."""
        self._kill()
        self.ex.shutdown(wait=True, cancel_futures=True)

    def close(self) -> None:
        self.ex.shutdown(wait=True)


def kill_workers(executor: ProcessPoolExecutor) -> None:
    """SIGKILL every worker process of ``executor`` (a hung one answers nothing else)."""
    for p in list((getattr(executor, "_processes", None) or {}).values()):
        p.kill()


SPAWN = multiprocessing.get_context("spawn")
_BLAS_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


class _WorkerProcess(SPAWN.Process):
    """A spawned worker with one BLAS thread: an idle OpenBLAS pool spins for a while after
    each call (the map's plane fit) and steals the cores from the engine's threads."""

    def start(self):
        old = {v: os.environ.get(v) for v in _BLAS_VARS}
        os.environ.update(dict.fromkeys(_BLAS_VARS, "1"))
        try:
            super().start()
        finally:
            for v, val in old.items():
                if val is None:
                    os.environ.pop(v, None)
                else:
                    os.environ[v] = val


class WorkerContext(type(SPAWN)):
    Process = _WorkerProcess


_STARTS = None  # in a worker: the queue its job starts go to


def init_process(starts, client: int) -> None:
    """A spawned worker's initializer (batch frames and tiles alike): Ctrl-C is the
    client's, the worker ends with its client (pid ``client``), and ``tell_start`` reports
    on ``starts``."""
    global _STARTS
    _STARTS = starts
    init_worker()
    exit_with_parent(client)


def tell_start(what) -> None:
    """Tell the client this worker starts job ``what`` now (its timeout counts from here,
    not from its submission: a job waiting for a free worker is not late)."""
    if _STARTS is not None:
        _STARTS.put((what, time.monotonic()))


def exit_with_parent(parent: int) -> None:
    """A worker ends when its client (pid ``parent``) does, however the client ended
    (SIGKILL included, even before this worker was up): a thread watches the parent
    process and exits the worker when it is gone."""
    import threading

    if os.getppid() != parent:
        os._exit(1)

    def watch():
        while True:
            time.sleep(0.5)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, name="tt3d-parent-watch", daemon=True).start()


def _started(fn, job):
    """``fn(job)``, the client told first (``tell_start``)."""
    tell_start(job.ref.index)
    return fn(job)


class DaskPool:
    """Frames sent to an existing Dask scheduler; results come back to this process, which
    alone writes the results file."""

    def __init__(self, address: str):
        self.client, threads = connect(address)
        self.window = 2 * threads
        self.running: dict = {}

    def can_submit(self) -> bool:
        return len(self.running) < self.window

    def busy(self) -> int:
        return len(self.running)

    def submit(self, job) -> None:
        fut = self.client.submit(score_frame, job, pure=False)
        self.running[fut] = job

    def results(self, timeout: float) -> list:
        from distributed import wait as dask_wait

        try:
            done, _ = dask_wait(list(self.running), timeout=timeout,
                                return_when="FIRST_COMPLETED")
        except TimeoutError:
            return []
        out = []
        for fut in done:
            job = self.running.pop(fut)
            if fut.status == "finished":
                out.append(fut.result())
            else:  # the cluster lost it (KilledWorker, cancelled)
                e = fut.exception()
                out.append(failed(job, f"{job.ref.address}: {type(e).__name__}: {e}"))
            fut.release()
        return sorted(out, key=lambda r: r.index)

    def stop(self) -> None:
        self.client.cancel(list(self.running))
        self.running.clear()
        self.client.close()

    def close(self) -> None:
        self.client.close()


def connect(address: str):
    """(a Dask Client of the scheduler at ``address``, its worker threads); ParameterError
    naming the problem if it cannot be reached, runs another tt3d, or has no workers."""
    try:
        from distributed import Client
    except ImportError:
        raise ParameterError("scheduler", "needs Dask: pip install 'tt3d[cluster]' "
                             "(dask[distributed])") from None
    _reachable(address)
    try:
        client = Client(address, timeout="15s")
    except (OSError, TimeoutError, ValueError) as e:
        raise ParameterError("scheduler", f"{address}: cannot connect ({e})") from None
    versions = client.run(worker_version)
    mine = worker_version()
    other = {w: v for w, v in versions.items() if v != mine}
    if other:
        client.close()
        w, v = next(iter(other.items()))
        raise ParameterError("scheduler", f"{address}: worker {w} runs tt3d {v}, this is "
                             f"tt3d {mine}; install the same version everywhere")
    threads = sum(client.nthreads().values())
    if not threads:
        client.close()
        raise ParameterError("scheduler", f"{address}: the cluster has no workers")
    return client, threads


def _reachable(address: str) -> None:
    """Fail fast (not after Dask's connect timeout) when nothing listens at a tcp:// address."""
    import socket
    from urllib.parse import urlsplit

    if not address.startswith("tcp://"):
        return
    u = urlsplit(address)
    try:
        socket.create_connection((u.hostname, u.port or 8786), timeout=5).close()
    except (OSError, ValueError) as e:
        raise ParameterError("scheduler", f"{address}: cannot connect "
                             f"({getattr(e, 'strerror', None) or e})") from None
