"""The engine's threads (tt3d/engine/threads.py): every iteration run once, errors raised in
the caller, the count per calling thread, and results that do not depend on it; the times
a frame reports are wall time where its stages overlap."""

import sys
import threading
import time

import numpy as np
import pytest

from tests.scenes import box_on_ground
from tt3d.cloud import Cloud
from tt3d.engine import threads
from tt3d.engine.score import score_cloud
from tt3d.params import ScoreParams


@pytest.mark.parametrize("n", [0, 1, 2, 5, 16, 17, 1000])
@pytest.mark.parametrize("count", [1, 2, 3])
def test_split_runs_every_iteration_once(n, count):
    hits = np.zeros(n, np.int64)
    lock = threading.Lock()

    def kernel(lo, hi, out):
        with lock:
            out[lo:hi] += 1

    with threads.engine_threads(count):
        threads.split(kernel, n, hits)
    np.testing.assert_array_equal(hits, np.ones(n, np.int64))


def test_split_raises_a_workers_error_in_the_caller():
    def kernel(lo, hi):
        if lo > 0:
            raise ValueError(f"piece at {lo}")

    with threads.engine_threads(2), pytest.raises(ValueError, match="piece at"):
        threads.split(kernel, 100)


def test_the_count_belongs_to_the_calling_thread_and_is_restored(monkeypatch):
    monkeypatch.setenv("NUMBA_NUM_THREADS", "3")
    assert threads.max_threads() == 3
    seen = []
    with threads.engine_threads(1):
        other = threading.Thread(target=lambda: seen.append(threads.thread_count()))
        other.start()
        other.join()
        assert threads.thread_count() == 1
        with threads.engine_threads(99):
            assert threads.thread_count() == 3  # capped by NUMBA_NUM_THREADS
        assert threads.thread_count() == 1
    assert seen == [3] and threads.thread_count() == 3


def test_beside_runs_on_its_own_thread_with_one_engine_thread_while_the_block_runs():
    started, release = threading.Event(), threading.Event()

    def fn(x):
        started.set()
        release.wait(5)
        return x + 1, threading.get_ident(), threads.thread_count()

    with threads.engine_threads(2), threads.beside(fn, 41) as value:
        assert started.wait(5)  # already running while the block is
        release.set()
        answer, ident, count = value()
    assert answer == 42 and ident != threading.get_ident() and count == 1


def test_beside_reraises_its_error_and_waits_for_it_when_the_block_raises():
    done = []

    def slow():
        threading.Event().wait(0.2)
        done.append(True)
        raise KeyError("in the fit")

    with threads.engine_threads(2), pytest.raises(KeyError, match="in the fit"):
        with threads.beside(slow) as value:
            value()
    with threads.engine_threads(2), pytest.raises(ValueError, match="in the block"):
        with threads.beside(slow):
            raise ValueError("in the block")
    assert done == [True, True]  # the second block ended only after its fn did


def test_beside_on_one_thread_runs_first_in_the_callers_thread():
    seen = []
    with threads.engine_threads(1), threads.beside(
            lambda: seen.append(threading.get_ident()) or 7) as value:
        assert seen == [threading.get_ident()]
        assert value() == 7


@pytest.mark.parametrize("method", ["terrain", "paper"])
def test_any_thread_count_gives_bit_identical_results(method, monkeypatch):
    monkeypatch.setenv("NUMBA_NUM_THREADS", "3")  # three threads on a two-core machine too
    pts, _ = box_on_ground(3000, 800, seed=4)
    cloud = Cloud.from_xyz(pts, origin=[0.0, 0.0, 1.5])
    runs = [score_cloud(cloud, ScoreParams(method=method, threads=t)) for t in (1, 2, 3)]
    for r in runs[1:]:
        assert np.array_equal(r.score, runs[0].score, equal_nan=True)
        assert np.array_equal(r.normals, runs[0].normals, equal_nan=True)
        assert np.array_equal(r.label, runs[0].label)


def _blas_threads() -> set[int]:
    from threadpoolctl import threadpool_info

    return {lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"}


def test_blas_runs_on_one_thread_inside_the_engine_and_is_restored_after():
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=2, user_api="blas"):  # a caller's own setting
        assert _blas_threads() == {2}
        inside = []
        with threads.engine_threads(2):
            inside.append(_blas_threads())
            with threads.engine_threads(1):  # nested: still one
                inside.append(_blas_threads())
            inside.append(_blas_threads())
        assert inside == [{1}, {1}, {1}]
        assert _blas_threads() == {2}  # the caller's setting back



def test_concurrent_engine_blocks_share_one_blas_limit(monkeypatch):
    calls = []

    class Limiter:
        def restore_original_limits(self):
            calls.append("restore")

    class Controller:
        def limit(self, limits, user_api):
            calls.append(("limit", limits, user_api))
            return Limiter()

    monkeypatch.setitem(threads._blas, "controller", Controller())
    monkeypatch.setitem(threads._blas, "modules", len(sys.modules))
    entered, leave = threading.Barrier(2), threading.Event()

    def other():
        with threads.engine_threads(1):
            entered.wait()
            leave.wait()

    t = threading.Thread(target=other)
    t.start()
    with threads.engine_threads(1):
        entered.wait()
    assert calls == [("limit", 1, "blas")]  # the other block still runs: still limited
    leave.set()
    t.join()
    assert calls == [("limit", 1, "blas"), "restore"]


def _slow_ground_and_support(monkeypatch, seconds: float) -> None:
    """The ground fit and the support each take ``seconds`` more (a sleep, which frees
    the GIL as the kernels do), so the ground fit beside the support overlaps it for
    about that long."""
    from tt3d.engine import terrain
    from tt3d.engine.whole import WholeCloud

    fit, support = WholeCloud.with_ground, terrain.support_in_cube_order

    def slow_fit(*args, **kwargs):
        time.sleep(seconds)
        return fit(*args, **kwargs)

    def slow_support(*args, **kwargs):
        time.sleep(seconds)
        return support(*args, **kwargs)

    monkeypatch.setattr(WholeCloud, "with_ground", slow_fit)
    monkeypatch.setattr(terrain, "support_in_cube_order", slow_support)
    monkeypatch.setenv("NUMBA_NUM_THREADS", "2")  # the fit beside on a one-core machine too


def test_the_compute_time_a_frame_reports_is_wall_time_not_its_overlapping_stages(
        monkeypatch):
    from tt3d.frame import process_frame

    _slow_ground_and_support(monkeypatch, 0.3)
    pts, _ = box_on_ground(3000, 800, seed=4)
    cloud = Cloud.from_xyz(pts, origin=[0.0, 0.0, 1.5])
    t0 = time.perf_counter()
    products = process_frame(cloud, ScoreParams(threads=2))
    wall = time.perf_counter() - t0
    assert sum(products.seconds.values()) > products.compute_s + 0.2  # the overlap shows
    assert products.compute_s <= wall


def test_a_batch_frames_total_seconds_are_wall_time_not_its_overlapping_stages(
        monkeypatch, tmp_path):
    from tests import sequences
    from tt3d.batch.frames import expand
    from tt3d.batch.work import Job, score_frame
    from tt3d.io.options import ReadOptions

    seq = sequences.write(tmp_path / "seq.h5", 1)
    job = Job(expand([str(seq)])[0], ScoreParams(threads=2).validate(), ReadOptions())
    _slow_ground_and_support(monkeypatch, 0.3)
    t0 = time.perf_counter()
    result = score_frame(job)
    wall = time.perf_counter() - t0
    assert result.status == "ok", result.error
    assert sum(result.seconds.values()) > result.seconds_total + 0.2
    assert result.seconds_total <= wall
