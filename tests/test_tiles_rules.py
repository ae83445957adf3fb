"""``tt3d tiles`` and the Python API under the rules ``tt3d score`` and ``tt3d batch`` keep
(issue 21): workers bounded and ended with their client, a per-tile timeout, options
checked before any input is read, resume by content, collisions planned first, every
failure of every pass one line; the API refuses what it cannot score with a TT3DError
naming the parameter, and checks memory for the full shape it will allocate."""

from __future__ import annotations

import fcntl
import os
import signal
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import tt3d as api
from tests.cli import tt3d
from tests.test_faults import tmpfs
from tt3d.tiles.run import TilesConfig, run_tiles


def _patch(n=3000, size=30.0, seed=0, at=(0.0, 0.0)):
    rng = np.random.default_rng(seed)
    xy = rng.uniform(0, size, (n, 2)) + at
    return np.c_[xy, 0.05 * np.sin(xy[:, 0]) + rng.normal(0, 0.01, n)]


@pytest.fixture
def cloud(tmp_path):
    np.save(tmp_path / "c.npy", _patch())
    return tmp_path / "c.npy"


def _one_line(run, code):
    assert run.returncode == code, (run.returncode, run.stderr)
    assert run.stderr.count("\n") == 1 and "Traceback" not in run.stderr, run.stderr
    return run.stderr


def _labels(path) -> np.ndarray:
    return np.asarray(api.read(path).fields["tt3d_label"])


# --- options: checked first, each one line -----------------------------------------
@pytest.mark.parametrize("args,names", [
    (["--workers", str(4 * (os.cpu_count() or 1) + 1)], "--workers"),
    (["--workers", "500"], "--workers"),
    (["--halo-m", "0"], "--halo-m"), (["--halo-m", "-1"], "--halo-m"),
    (["--halo-m", "nan"], "--halo-m"),
    (["--tile-m", "1"], "--tile-m"),  # below the 2.4 m reach of method terrain
    (["--map", "m.png", "--map-cell", "0"], "--map-cell"),
    (["--map", "m.png", "--map-cell", "-2"], "--map-cell"),
    (["--map", "m.png", "--map-cell", "inf"], "--map-cell"),
    (["--tile-timeout", "-1"], "--tile-timeout"),
])
def test_options_out_of_range_are_usage_errors_before_any_input_is_read(tmp_path, args,
                                                                         names):
    run = tt3d("tiles", tmp_path / "missing.npy", "-o", tmp_path / "out", *args)
    assert names in _one_line(run, 2)
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("cell", ["5e-324", "1e-9"])
def test_a_map_cell_too_fine_for_the_box_is_refused_before_scoring(cloud, tmp_path, cell):
    run = tt3d("tiles", cloud, "-o", tmp_path / "out", "--workers", "1",
               "--map", tmp_path / "m.tif", "--map-cell", cell)
    assert "--map-cell" in _one_line(run, 2)
    assert not (tmp_path / "out" / ".tt3d-tiles").exists()  # nothing to resume: no work


def test_inputs_far_apart_with_a_fitted_cell_are_refused_before_scoring(tmp_path):
    np.save(tmp_path / "a.npy", _patch())
    np.save(tmp_path / "b.npy", _patch(at=(4e8, 4e8)))
    run = tt3d("tiles", tmp_path / "a.npy", tmp_path / "b.npy", "-o", tmp_path / "out",
               "--workers", "1", "--map", tmp_path / "m.png")
    assert "--map-cell" in _one_line(run, 2)
    assert not (tmp_path / "out" / ".tt3d-tiles").exists()


def test_score_tiled_refuses_a_halo_that_is_not_positive():
    pts = _patch(500)
    for halo in (-1.0, 0.0, float("nan")):
        with pytest.raises(api.ParameterError, match="halo_m"):
            api.score_tiled(pts, tile_m=10.0, halo_m=halo)


# --- inputs that crashed a run ----------------------------------------------------------
def test_an_input_inside_one_tiles_interior_is_scored_like_the_untiled_run(tmp_path):
    a, b, c = (_patch(2000, size=40.0, seed=k, at=(500.0 * k, 500.0 * k)) for k in range(3))
    for name, pts in zip("abc", (a, b, c)):  # b: 500 m from every edge of a 1 km tile
        np.save(tmp_path / f"{name}.npy", pts)
    run = tt3d("tiles", *(tmp_path / f"{n}.npy" for n in "abc"), "-o", tmp_path / "out",
               "--workers", "1", "-q", "--to", ".npz", "--tile-m", "1000")
    assert run.returncode == 0, run.stderr
    whole = api.score(np.r_[a, b, c]).label
    assert np.array_equal(_labels(tmp_path / "out" / "b.tt3d.npz"), whole[2000:4000])


def test_a_chunk_wholly_inside_one_tile_is_indexed(tmp_path):
    rng = np.random.default_rng(2)
    inner = np.c_[rng.uniform(45, 55, (1000, 2)), rng.normal(0, 0.01, 1000)]
    pts = np.r_[inner, _patch(3000, size=100.0)]  # the first chunk: no point near an edge
    np.save(tmp_path / "p.npy", pts)
    cfg = TilesConfig(inputs=(tmp_path / "p.npy",), out_dir=tmp_path / "out", workers=1,
                      chunk=1000, to=".npz")
    run_tiles(cfg)
    assert np.array_equal(_labels(tmp_path / "out" / "p.tt3d.npz"), api.score(pts).label)


def _bad_las(tmp_path, how: str) -> Path:
    path = tmp_path / f"{how}.las"
    api.write(path, _patch(2000))
    b = bytearray(path.read_bytes())
    if how == "scale0":
        b[131:139] = struct.pack("<d", 0.0)  # x scale
    elif how == "count10x":
        n = struct.unpack_from("<I", b, 107)[0]
        b[107:111] = struct.pack("<I", 10 * n)
        if b[25] >= 4:
            b[247:255] = struct.pack("<Q", 10 * n)
    elif how == "offset1e300":
        b[155:163] = struct.pack("<d", 1e300)  # x offset
    path.write_bytes(bytes(b))
    return path


@pytest.mark.parametrize("how", ["scale0", "count10x", "offset1e300", "npy3e38"])
def test_a_damaged_input_is_refused_in_the_first_pass_and_leaves_no_work(tmp_path, how):
    if how == "npy3e38":
        pts = _patch(2000)
        pts[7, 1] = 3e38
        np.save(tmp_path / "bad.npy", pts)
        path = tmp_path / "bad.npy"
    else:
        path = _bad_las(tmp_path, how)
    run = tt3d("tiles", path, "-o", tmp_path / "out", "--workers", "1")
    assert str(path) in _one_line(run, 1)
    assert not (tmp_path / "out" / ".tt3d-tiles").exists()


def test_an_input_inside_the_work_folder_is_refused_and_kept(cloud, tmp_path):
    work = tmp_path / "out" / ".tt3d-tiles"
    work.mkdir(parents=True)
    inside = work / "c.npy"
    inside.write_bytes(cloud.read_bytes())
    run = tt3d("tiles", inside, "-o", tmp_path / "out", "--workers", "1")
    assert "work folder" in _one_line(run, 1)
    assert inside.read_bytes() == cloud.read_bytes()


# --- resume --------------------------------------------------------------------------
def test_resume_without_a_work_folder_overwrites_nothing(cloud, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    mine = {out / "c.tt3d.ply": b"my scored file", tmp_path / "m.png": b"my map"}
    for p, data in mine.items():
        p.write_bytes(data)
    run = tt3d("tiles", cloud, "-o", out, "--workers", "1", "--resume",
               "--map", tmp_path / "m.png")
    assert "--force" in _one_line(run, 1)
    assert all(p.read_bytes() == data for p, data in mine.items())


def test_resume_after_an_input_was_rewritten_with_its_size_and_time_is_refused(tmp_path):
    path = tmp_path / "c.npy"
    np.save(path, _patch())
    cfg = TilesConfig(inputs=(path,), out_dir=tmp_path / "out", workers=1, tile_m=10.0)

    def stop(stage, done, total):
        if stage == "score" and done == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_tiles(cfg, stop)
    st = path.stat()
    other = _patch(seed=1)
    np.save(path, other)  # the same size ...
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns))  # ... and the same time
    assert path.stat().st_size == st.st_size and path.stat().st_mtime_ns == st.st_mtime_ns
    run = tt3d("tiles", path, "-o", tmp_path / "out", "--workers", "1", "--tile-m", "10",
               "--resume")
    assert "inputs" in _one_line(run, 1)


def _hold_lock(work: Path):
    work.mkdir(parents=True, exist_ok=True)
    (work / "run.json").write_text("{}")
    f = open(work / "lock", "a")
    fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
    return f


@pytest.mark.parametrize("resume", [False, True])
def test_a_run_under_way_is_named_as_such_to_a_plain_run_and_to_resume(cloud, tmp_path,
                                                                       resume):
    lock = _hold_lock(tmp_path / "out" / ".tt3d-tiles")
    try:
        run = tt3d("tiles", cloud, "-o", tmp_path / "out", "--workers", "1",
                   *(["--resume"] if resume else []))
        assert "another tiled run is using this folder" in _one_line(run, 1)
    finally:
        lock.close()


# --- a full disk in every pass -------------------------------------------------------
@pytest.fixture
def full_disk():
    with tmpfs("8k") as disk:
        filler = disk / "filler"
        with open(filler, "wb") as f:
            try:
                f.write(b"\0" * 16384)
            except OSError:
                pass
        yield disk


def _fill_pass(monkeypatch, full: Path, where: str, cfg: TilesConfig) -> TilesConfig:
    """Send the writes of one pass onto the full disk (the others stay on the real one)."""
    from tt3d.tiles import run as run_mod
    from tt3d.tiles import work as work_mod

    if where == "stats":  # the run's record, written when the run starts
        return TilesConfig(**{**cfg.__dict__, "out_dir": full / "out"})
    if where == "index":
        monkeypatch.setattr(work_mod.WorkFolder, "bucket",
                            lambda self, key, part: full / f"{key[0]}_{key[1]}.{part}")
    elif where == "score":
        monkeypatch.setattr(work_mod.WorkFolder, "result_path",
                            lambda self, key: full / f"{key[0]}_{key[1]}.npy")
    elif where == "write":
        real = run_mod.output_path
        monkeypatch.setattr(run_mod, "output_path",
                            lambda c, s: full / real(c, s).name)
    return cfg


@pytest.mark.parametrize("where", ["stats", "index", "score", "write"])
def test_a_full_disk_in_any_pass_is_one_line_and_resume_finishes(cloud, tmp_path,
                                                                 full_disk, monkeypatch,
                                                                 where):
    from tt3d.cli.common import run as cli_run

    cfg = TilesConfig(inputs=(cloud,), out_dir=tmp_path / "out", workers=1, tile_m=10.0,
                      to=".npz")
    with monkeypatch.context() as m:
        bad = _fill_pass(m, full_disk, where, cfg)
        with pytest.raises(api.OutputError, match="No space left on device"):
            run_tiles(bad)
        import typer

        with pytest.raises(typer.Exit):  # the CLI's handler: one line, exit 1
            cli_run(lambda: run_tiles(bad))
    if where == "stats":
        assert not (full_disk / "out" / ".tt3d-tiles").exists()
        return
    rec = run_tiles(TilesConfig(**{**cfg.__dict__, "resume": True}))
    assert rec["resumed"] is (where != "index")
    assert np.array_equal(_labels(tmp_path / "out" / "c.tt3d.npz"), api.score(
        np.load(cloud)).label)


def test_a_real_full_disk_under_the_cli_is_one_line(cloud):
    with tmpfs("64k") as disk:
        run = tt3d("tiles", cloud, "-o", disk / "out", "--workers", "1")
        assert "No space left on device" in _one_line(run, 1)


# --- workers: ended with their client, timed out ---------------------------------------
def _children(pid: int) -> list[int]:
    out = subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True).stdout
    return [int(v) for v in out.split()]


def test_a_killed_client_takes_its_tile_workers_and_tracker_with_it(tmp_path):
    np.save(tmp_path / "c.npy", _patch(200_000, size=200.0))
    proc = subprocess.Popen([sys.executable, "-m", "tt3d", "tiles", tmp_path / "c.npy",
                             "-o", tmp_path / "out", "--workers", "2", "--tile-m", "20"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    workers = []
    while time.monotonic() < deadline and len(workers) < 2:
        workers = [c for c in _children(proc.pid)
                   if b"spawn_main" in Path(f"/proc/{c}/cmdline").read_bytes()]
        time.sleep(0.2)
    assert len(workers) >= 2, f"no workers seen (client exit {proc.poll()})"
    workers = _children(proc.pid)  # the resource tracker too
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    deadline = time.monotonic() + 15
    while time.monotonic() < deadline and any(Path(f"/proc/{w}").exists() and
                                              b"zombie" not in _state(w) for w in workers):
        time.sleep(0.2)
    alive = [w for w in workers if Path(f"/proc/{w}").exists() and b"zombie" not in _state(w)]
    assert not alive


def _state(pid: int) -> bytes:
    try:
        line = Path(f"/proc/{pid}/status").read_bytes().split(b"\n")[2]
    except (OSError, IndexError):
        return b"zombie"
    return line.lower()


def test_a_tile_past_its_timeout_stops_the_run_and_resume_finishes(tmp_path):
    pts = _patch(400_000, size=60.0)
    np.save(tmp_path / "c.npy", pts)
    cfg = TilesConfig(inputs=(tmp_path / "c.npy",), out_dir=tmp_path / "out", workers=2,
                      tile_timeout=0.05, to=".npz")
    with pytest.raises(api.TT3DError, match="--tile-timeout"):
        run_tiles(cfg)
    assert (tmp_path / "out" / ".tt3d-tiles" / "indexed").exists()
    rec = run_tiles(TilesConfig(**{**cfg.__dict__, "tile_timeout": 0.0, "resume": True,
                                   "workers": 1}))
    assert rec["resumed"] and rec["tiles_scored_now"] >= 1


# --- the API: every entry against every bad value ---------------------------------------
GOOD = _patch(400, size=8.0)
BAD_POINTS = {
    "complex": GOOD.astype(complex),
    "text": GOOD.astype(str),
    "objects": GOOD.astype(object),
    "booleans": GOOD > 1,
    "shape (N, 2)": GOOD[:, :2],
    "shape (N,)": GOOD[:, 0],
    "beyond 1e9 m": GOOD * [1.0, 1.0, 1e12],
}


def _entries():
    """Every API call that takes points: name -> call(points)."""
    result = api.score(GOOD)
    return {
        "score": lambda p: api.score(p),
        "as_cloud": lambda p: api.as_cloud(p),
        "top_down_map": lambda p: api.top_down_map(p, result),
        "write": lambda p: api.write(Path("/nonexistent-dir/x.ply"), p),
        "process_frame": lambda p: api.process_frame(p, api.ScoreParams()),
        "score_tiled": lambda p: api.score_tiled(p, tile_m=10.0),
    }


@pytest.mark.parametrize("entry", list(_entries()))
@pytest.mark.parametrize("bad", list(BAD_POINTS))
def test_every_api_entry_refuses_points_it_cannot_score(entry, bad):
    with pytest.raises(api.ParameterError) as e:
        _entries()[entry](BAD_POINTS[bad])
    assert "points" in str(e.value) or "cloud" in str(e.value)


@pytest.mark.parametrize("origin", [(0, 0), (0, np.nan, 0), (0, np.inf, 0), "abc"])
def test_an_origin_that_is_not_three_finite_numbers_is_refused(origin):
    with pytest.raises(api.ParameterError, match="origin"):
        api.score(GOOD, origin=origin)


@pytest.mark.parametrize("call,name", [
    (lambda: api.score(GOOD, bogus=1), "bogus"),
    (lambda: api.score(GOOD, radii=("a", "b"), method="slope"), "radii"),
    (lambda: api.score(GOOD, {"method": "paper"}), "params"),
    (lambda: api.score(GOOD, slope_limit="30"), "slope_limit"),
    (lambda: api.score(GOOD, threads=True), "threads"),
    (lambda: api.score(GOOD, up=(0, 0, np.nan)), "up"),
    (lambda: api.write("/tmp/x.ply", GOOD, result=object()), "result"),
    (lambda: api.top_down_map(GOOD, object()), "result"),
    (lambda: api.top_down_map(GOOD, api.score(GOOD), cell=float("inf")), "cell"),
    (lambda: api.top_down_map(GOOD, api.score(GOOD), up="ab"), "up"),
    (lambda: api.process_frame(GOOD, {"method": "terrain"}), "score"),
    (lambda: api.read("data/camcube_container.pcd", options={}), "options"),
    (lambda: api.score_tiled(GOOD, tile_m="10"), "tile_m"),
])
def test_api_misuse_is_a_parameter_error_naming_the_parameter(call, name):
    with pytest.raises(api.ParameterError, match=name):
        call()


def test_the_memory_check_counts_the_full_shape_not_the_valid_points(tmp_path):
    big = np.lib.format.open_memmap(tmp_path / "big.npy", mode="w+", dtype=np.float32,
                                    shape=(300_000_000, 3))  # sparse: 3.6 GB never written
    big[:1000] = _patch(1000)  # the rest is 0: invalid points (at the sensor)
    with pytest.raises(api.InputError, match="300000000 points need"):
        api.score(big)


def test_process_frame_scores_an_array_as_score_does():
    assert np.array_equal(api.process_frame(GOOD, api.ScoreParams()).result.label,
                          api.score(GOOD).label)


def test_a_refused_tiles_run_writes_nothing(tmp_path):
    """Refused in its plan (a missing input): no folder, no record on stdout."""
    run = tt3d("tiles", tmp_path / "nope.npy", "-o", tmp_path / "out", "--json")
    _one_line(run, 1)
    assert not (tmp_path / "out").exists() and run.stdout == ""


def test_a_tile_that_finished_is_never_late_afterwards():
    from concurrent.futures import Future

    from tt3d.tiles.pools import LocalTiles

    pool = LocalTiles(2, 2, timeout=0.3)  # its processes start with the first submit: none
    try:
        pool.starts.put(((0, 0), time.monotonic() - 10))  # a worker told its start ...
        fut = Future()
        fut.set_result("scored")  # ... and finished before the client looked at the queue
        assert pool.result(fut, (0, 0)) == "scored"
        pool._stop_late()  # the finished tile is not late
        assert not pool.started
    finally:
        pool.close()
