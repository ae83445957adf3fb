"""Nothing a user had is lost: every command computes all its output paths first and
refuses two that coincide, one that is an input, and an existing one without --force
(issue 13). The cases are generated: every pair of output options, every output option
pointed at every input."""

import itertools
import json

import numpy as np
import pytest

from tests import sequences
from tests.cli import tt3d
from tt3d.batch import poses as poses_mod


def snapshot(folder):
    """name -> bytes of every file below ``folder``."""
    return {p.relative_to(folder).as_posix(): p.read_bytes()
            for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """A 3-frame sequence with poses, and a finished run's results file."""
    d = tmp_path_factory.mktemp("run")
    seq = sequences.write(d / "s.h5", 3, timestamps=False)
    traj = d / "poses.txt"
    poses = np.repeat(sequences.POSE[None], 3, axis=0)
    traj.write_text(poses_mod.tum_text([0, 1, 2], poses))
    done = tt3d("batch", seq, "-o", d / "done.h5", "--workers", "1", "-q")
    assert done.returncode == 0, done.stderr
    return d


# the batch's output options, each with a file name its own suffix rule accepts
BATCH_OUTPUTS = {"-o": "x.h5", "--csv": "x.csv", "--plot": "x.png", "--fuse-map": "x.png"}


def _batch(d, extra):
    return tt3d("batch", d / "s.h5", "--workers", "1", "-q", "--fuse", "--poses",
                d / "poses.txt", "--pose-key", "index", *extra)


@pytest.mark.parametrize("a,b", list(itertools.combinations(BATCH_OUTPUTS, 2)))
def test_batch_refuses_two_outputs_on_one_file(run_dir, tmp_path, a, b):
    target = tmp_path / BATCH_OUTPUTS[b]
    args = {"-o": tmp_path / "r.h5", a: target, b: target}
    extra = [str(v) for kv in args.items() for v in kv]
    run = _batch(run_dir, extra)
    assert run.returncode in (1, 2), run.stderr
    assert "two outputs would write this file" in run.stderr or "must be" in run.stderr
    assert list(tmp_path.iterdir()) == []  # nothing written at all


@pytest.mark.parametrize("option", list(BATCH_OUTPUTS))
@pytest.mark.parametrize("victim", ["s.h5", "poses.txt"])
def test_batch_refuses_an_output_that_is_an_input(run_dir, tmp_path, option, victim):
    before = snapshot(run_dir)
    target = run_dir / victim
    args = {"-o": tmp_path / "r.h5", option: target}
    extra = [str(v) for kv in args.items() for v in kv]
    run = _batch(run_dir, extra + ["--force"])
    assert run.returncode in (1, 2), run.stderr
    assert snapshot(run_dir) == before  # every input intact, even with --force
    assert not (tmp_path / "r.h5").exists()


def test_a_world_map_whose_grid_is_an_input_frame_is_refused(tmp_path):
    """--fuse-map X.png writes X.npy and X.json too: X.npy may be a frame of the run."""
    cloud = np.random.default_rng(0).uniform(-1, 1, (500, 3))
    (tmp_path / "frames").mkdir()
    for name in ("X", "Y"):
        np.save(tmp_path / "frames" / f"{name}.npy", cloud)
    traj = tmp_path / "p.txt"
    traj.write_text(poses_mod.tum_text([0, 1], np.repeat(sequences.POSE[None], 2, axis=0)))
    before = snapshot(tmp_path)
    run = tt3d("batch", tmp_path / "frames" / "X.npy", tmp_path / "frames" / "Y.npy", "-o",
               tmp_path / "r.h5", "--fuse", "--poses", traj, "--pose-key", "index",
               "--fuse-map", tmp_path / "frames" / "X.png", "--force", "-q")
    assert run.returncode == 1 and "X.npy: is an input" in run.stderr
    assert snapshot(tmp_path) == before


@pytest.mark.parametrize("option", ["--csv", "--plot"])
def test_resume_without_a_results_file_still_refuses_existing_outputs(run_dir, tmp_path,
                                                                      option):
    """--resume of a run that never started is a new run: its outputs must not exist."""
    target = tmp_path / ("c.csv" if option == "--csv" else "p.png")
    target.write_bytes(b"precious")
    run = tt3d("batch", run_dir / "s.h5", "-o", tmp_path / "r.h5", "--resume", option, target,
               "--workers", "1", "-q")
    assert run.returncode == 1 and "exists; use --force" in run.stderr
    assert target.read_bytes() == b"precious" and not (tmp_path / "r.h5").exists()
    per = tmp_path / "per"
    per.mkdir()
    (per / "s_000001.tt3d.ply").write_bytes(b"precious")
    again = tt3d("batch", run_dir / "s.h5", "-o", tmp_path / "r2.h5", "--resume",
                 "--per-frame", per, "--workers", "1", "-q")
    assert again.returncode == 1 and "s_000001.tt3d.ply: exists" in again.stderr
    assert (per / "s_000001.tt3d.ply").read_bytes() == b"precious"


def test_resume_may_replace_the_runs_own_summary_files(run_dir, tmp_path):
    out = tmp_path / "r.h5"
    out.write_bytes((run_dir / "done.h5").read_bytes())
    (tmp_path / "r.frames.csv").write_text("old")
    run = tt3d("batch", run_dir / "s.h5", "-o", out, "--resume", "--workers", "1", "-q")
    assert run.returncode == 0, run.stderr
    assert (tmp_path / "r.frames.csv").read_text().startswith("frame,")


REPORT_OUTPUTS = {"--csv": "x.csv", "--plot": "x.png", "--fuse-map": "x.png"}


@pytest.mark.parametrize("a,b", list(itertools.combinations(REPORT_OUTPUTS, 2)))
def test_report_refuses_two_outputs_on_one_file(run_dir, tmp_path, a, b):
    target = tmp_path / REPORT_OUTPUTS[b]
    run = tt3d("report", run_dir / "done.h5", a, target, b, target)
    assert run.returncode in (1, 2), run.stderr
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("option", list(REPORT_OUTPUTS))
def test_report_refuses_to_write_over_its_results_file(run_dir, option):
    before = (run_dir / "done.h5").read_bytes()
    run = tt3d("report", run_dir / "done.h5", option, run_dir / "done.h5", "--force")
    assert run.returncode in (1, 2)
    assert (run_dir / "done.h5").read_bytes() == before


def test_report_maps_refuse_names_that_leave_the_folder(run_dir, tmp_path):
    import h5py

    bad = tmp_path / "bad.h5"
    bad.write_bytes((run_dir / "done.h5").read_bytes())
    with h5py.File(bad, "a") as f:
        f["results/000001"].attrs["name"] = "../escaped"
    (tmp_path / "maps").mkdir()
    run = tt3d("report", bad, "--maps", tmp_path / "maps")
    assert run.returncode == 1 and "not a plain file name" in run.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.h5", "maps"]
    assert list((tmp_path / "maps").iterdir()) == []
    with h5py.File(bad, "a") as f:
        f["results/000001"].attrs["name"] = f["results/000002"].attrs["name"]
    dup = tt3d("report", bad, "--maps", tmp_path / "maps")
    assert dup.returncode == 1 and "two outputs would write this file" in dup.stderr
    assert list((tmp_path / "maps").iterdir()) == []


@pytest.mark.parametrize("fmt", ["ply", "pcd", "npz", "npy", "las"])
def test_score_refuses_a_map_whose_files_meet_the_cloud_or_the_input(tmp_path, fmt):
    pts = np.random.default_rng(1).uniform(-1, 1, (400, 3))
    src = tmp_path / "frame.npy"
    np.save(src, pts)
    before = snapshot(tmp_path)
    cases = [(["-o", tmp_path / f"o.{fmt}", "--map", tmp_path / "frame.png"], "is an input")]
    if fmt == "npy":
        cases += [(["-o", src], "is an input"),  # the scored cloud over its own input
                  (["-o", tmp_path / "X.npy", "--map", tmp_path / "X.png"],  # the map's grid
                   "two outputs would write this file")]
    for args, what in cases:
        run = tt3d("score", src, *args, "--force")
        assert run.returncode == 1 and what in run.stderr, (args, run.stderr)
        assert snapshot(tmp_path) == before  # nothing written, the input intact


def test_every_refusal_is_one_line_naming_the_file(run_dir, tmp_path):
    run = _batch(run_dir, ["-o", tmp_path / "r.h5", "--csv", tmp_path / "r.h5"])
    assert run.returncode == 1
    line = run.stderr.strip()
    assert "\n" not in line and line.startswith("tt3d: error: ") and "r.h5" in line


def _wait_for(path, seconds=60.0):
    import time

    t0 = time.time()
    while time.time() - t0 < seconds:
        if path.exists() and path.read_text().strip():
            return
        time.sleep(0.05)
    raise AssertionError(f"{path} never appeared")


def test_a_second_run_on_a_results_file_in_use_is_refused_and_the_first_goes_on(tmp_path):
    """A cron job starting while last night's run goes on: refused, whether it resumes or
    starts anew with --force; the first run ends with every frame, readable."""
    import subprocess
    import sys

    from tests.test_batch import assert_same, frames_of

    seq = sequences.write(tmp_path / "s.h5", 60)
    out = tmp_path / "r.h5"
    cmd = [sys.executable, "-m", "tt3d", "batch", str(seq), "-o", str(out), "--workers", "1",
           "--threads", "1", "-q", "--no-map"]
    first = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True)
    lock = tmp_path / ".r.h5.lock"
    _wait_for(lock)
    for extra in (["--resume"], ["--force"]):
        second = tt3d("batch", seq, "-o", out, "--workers", "1", "-q", "--no-map", *extra)
        assert second.returncode == 1, second.stderr
        assert f"in use by another tt3d batch (pid {first.pid} on " in second.stderr
    _, err = first.communicate(timeout=300)
    assert first.returncode == 0, err
    assert not lock.exists()
    ref = tmp_path / "ref.h5"
    assert tt3d("batch", seq, "-o", ref, "--workers", "1", "-q", "--no-map").returncode == 0
    assert_same(frames_of(out), frames_of(ref))


def test_a_killed_run_leaves_no_lock_that_blocks_the_next(tmp_path):
    import os
    import signal
    import subprocess
    import sys

    seq = sequences.write(tmp_path / "s.h5", 60)
    out = tmp_path / "r.h5"
    cmd = [sys.executable, "-m", "tt3d", "batch", str(seq), "-o", str(out), "--workers", "1",
           "--threads", "1", "-q", "--no-map"]
    p = subprocess.Popen(cmd, stderr=subprocess.DEVNULL, start_new_session=True)
    _wait_for(tmp_path / ".r.h5.lock")
    os.killpg(p.pid, signal.SIGKILL)
    p.wait()
    again = tt3d("batch", seq, "-o", out, "--resume", "--workers", "1", "-q", "--no-map")
    assert again.returncode == 0, again.stderr
    assert not (tmp_path / ".r.h5.lock").exists()


def _frames_folder(folder, n=4):
    from tests.scenes import box_on_ground

    folder.mkdir()
    for k in range(n):
        pts, _ = box_on_ground(600, 200, size=3.0, seed=k)
        np.save(folder / f"f{k}.npy", pts)
    return folder


def _score_now(path, **read):
    """The score tt3d gives the file now (float32, as the results file stores it)."""
    import tt3d

    return tt3d.score(tt3d.read(path, **read)).score.astype(np.float32)


def _scores(path):
    import h5py

    with h5py.File(path, "r") as f:
        return {int(k): f["results"][k]["score"][()] for k in f["results"]
                if f["results"][k].attrs["status"] == "ok"}


def test_resume_scores_again_the_frames_whose_file_changed(tmp_path):
    """One run, then three kinds of change, each followed by a resume: another cloud (a
    new size), the same file touched (nothing to redo), the same size with other values."""
    import os

    from tests.scenes import box_on_ground

    frames = _frames_folder(tmp_path / "frames")
    out = tmp_path / "r.h5"
    assert tt3d("batch", frames, "-o", out, "--workers", "1", "-q", "--no-map").returncode == 0
    victim = frames / "f2.npy"
    for change, redo in (("content", 1), ("touched_only", 0), ("same_size_new_time", 1)):
        st = os.stat(victim)
        if change == "content":
            np.save(victim, box_on_ground(900, 300, size=3.0, seed=9)[0])
        elif change == "touched_only":
            os.utime(victim, ns=(st.st_atime_ns, st.st_mtime_ns + 10 ** 9))
        else:
            np.save(victim, np.load(victim) * 1.01)  # other values, the same bytes
            assert os.stat(victim).st_size == st.st_size
        run = tt3d("batch", frames, "-o", out, "--resume", "--workers", "1", "-q", "--no-map",
                   "--json")
        assert run.returncode == 0, run.stderr
        assert json.loads(run.stdout)["rescored_changed"] == redo, change
        got = _scores(out)
        assert sorted(got) == [0, 1, 2, 3]
        for k in got:  # every stored score is the score of the file as it is now
            np.testing.assert_array_equal(got[k], _score_now(frames / f"f{k}.npy"), change)


def test_resume_of_a_sequence_scores_again_only_the_frames_whose_data_changed(tmp_path):
    import h5py

    seq = sequences.write(tmp_path / "s.h5", 4, timestamps=False)
    out = tmp_path / "r.h5"
    assert tt3d("batch", seq, "-o", out, "--workers", "1", "-q", "--no-map").returncode == 0
    with h5py.File(seq, "a") as f:  # frame 1 of the sequence re-recorded
        f["frames/distance"][1] = f["frames/distance"][1] * 0.9
    run = tt3d("batch", seq, "-o", out, "--resume", "--workers", "1", "-q", "--no-map",
               "--json")
    assert run.returncode == 0, run.stderr
    assert json.loads(run.stdout)["rescored_changed"] == 1
    got = _scores(out)
    assert sorted(got) == [0, 1, 2, 3]
    for k in got:
        np.testing.assert_array_equal(got[k], _score_now(seq, index=k))


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    """A 3-frame sequence and its finished results file (with maps)."""
    d = tmp_path_factory.mktemp("finished")
    seq = sequences.write(d / "s.h5", 3)
    assert tt3d("batch", seq, "-o", d / "ref.h5", "--workers", "1", "-q").returncode == 0
    return seq, d / "ref.h5"


@pytest.mark.parametrize("dataset", ["score", "map/score"])
def test_a_damaged_block_counts_as_not_done(finished_run, tmp_path, dataset):
    """Bytes of one frame's stored data overwritten on disk: report says damaged, resume
    scores that frame again, and the file ends equal to an undamaged run."""
    import h5py

    from tests.test_batch import assert_same, frames_of

    seq, ref = finished_run
    out = tmp_path / "r.h5"
    out.write_bytes(ref.read_bytes())
    with h5py.File(out, "r") as f:
        ds = f[f"results/000001/{dataset}"]
        info = ds.id.get_chunk_info(0) if ds.chunks else None
        offset = info.byte_offset if info else ds.id.get_offset()
        size = info.size if info else ds.id.get_storage_size()
    with open(out, "r+b") as fh:
        fh.seek(offset + size // 3)
        fh.write(b"\xff" * max(8, size // 3))
    rep = tt3d("report", out, "--json")
    assert rep.returncode == 0, rep.stderr
    summary = json.loads(rep.stdout)
    assert summary["damaged"] == 1 and summary["ok"] == 2
    assert summary["failures"][0]["frame"] == 1
    run = tt3d("batch", seq, "-o", out, "--resume", "--workers", "1", "-q", "--json")
    assert run.returncode == 0, run.stderr
    assert json.loads(run.stdout)["scored"] == 1
    assert_same(frames_of(out), frames_of(ref))


def _slow(job):
    """A worker function taking 2 s a frame (a big frame), but frame 0 (the worker's
    warm-up: its first frame loads the engine)."""
    import time

    from tt3d.batch.work import score_frame

    if job.ref.index:
        time.sleep(2.0)
    return score_frame(job)


def test_the_frame_timeout_counts_from_when_a_worker_starts_the_frame(tmp_path):
    """One worker, a window of two frames, 2 s a frame, a 3 s timeout: frame 2 waits 2 s
    for the worker and then takes 2 s (4 s from its submission). It never hung; it must not
    fail."""
    import time

    from tt3d.batch.frames import expand
    from tt3d.batch.pools import LocalPool
    from tt3d.batch.runner import _jobs
    from tt3d.batch.work import Job
    from tt3d.io.options import ReadOptions
    from tt3d.params import ScoreParams

    seq = sequences.write(tmp_path / "s.h5", 3)
    refs = expand([str(seq)])
    base = Job(refs[0], ScoreParams(threads=1).validate(), ReadOptions())
    pool = LocalPool(1, _slow, frame_timeout=3.0)
    jobs = _jobs(refs, set(), base, None, None, 0.0)
    results, t0 = {}, time.time()
    try:
        while time.time() - t0 < 120:
            while pool.can_submit() and (job := next(jobs, None)) is not None:
                pool.submit(job)
            for r in pool.results(0.2):
                results[r.index] = r
            if len(results) == 3:
                break
    finally:
        pool.close()
    assert {k: r.status for k, r in results.items()} == {0: "ok", 1: "ok", 2: "ok"}, \
        [r.error for r in results.values()]


def _bag(tmp_path, clouds):
    from tests.rosbags_util import cloud_msg, write_bag

    return write_bag(tmp_path / "run.bag", 1, [
        ("/points", cloud_msg(np.asarray(c, np.float32).reshape(1, -1, 4))) for c in clouds])


def _plane(n=300, seed=0):
    rng = np.random.default_rng(seed)
    return np.c_[rng.uniform(-2, 2, (n, 2)), np.zeros(n), np.ones(n)]  # x y z intensity


@pytest.mark.parametrize("second", ["{bag}", "{bag}:/points", "{folder}"])
def test_the_same_frames_named_twice_are_refused(tmp_path, second):
    bag = _bag(tmp_path, [_plane(seed=k) for k in range(3)])
    frames = _frames_folder(tmp_path / "frames", 2)
    first = str(bag) if "bag" in second else str(frames / "f1.npy")
    other = second.format(bag=bag, folder=frames)
    run = tt3d("batch", first, other, "-o", tmp_path / "r.h5", "--workers", "1", "-q")
    assert run.returncode == 2 and "is named twice in the inputs" in run.stderr
    assert not (tmp_path / "r.h5").exists()


def test_bag_frames_get_the_checks_of_every_file(tmp_path):
    """A bag message is a frame like a file: a coordinate no sensor gives, an empty cloud
    fail that frame with the loader's own message; --shape organizes it."""
    import h5py

    huge = _plane(seed=1)
    huge[5, 0] = 1e37
    bag = _bag(tmp_path, [_plane(seed=0), huge, np.zeros((0, 4)), _plane(seed=2)])
    out = tmp_path / "r.h5"
    run = tt3d("batch", f"{bag}:/points", "-o", out, "--workers", "1", "-q", "--no-map")
    assert run.returncode == 1 and "2 failed" in run.stderr
    with h5py.File(out, "r") as f:
        errors = {int(k): str(f["results"][k].attrs["error"]) for k in f["results"]}
    assert "beyond 1e+09 m" in errors[1] and "holds no points" in errors[2]
    assert errors[0] == errors[3] == ""
    shaped = tt3d("batch", f"{bag}:/points", "-o", tmp_path / "s.h5", "--workers", "1", "-q",
                  "--no-map", "--shape", "15x20")
    with h5py.File(tmp_path / "s.h5", "r") as f:
        assert f["results/000000/score"].shape == (15, 20)
    assert shaped.returncode == 1  # the two bad frames still fail


CAMERA = {"width": 8, "height": 6, "fx": 10.0, "fy": 10.0, "cx": 3.5, "cy": 2.5,
          "depth": "z", "depth_scale": 0.001}


@pytest.mark.parametrize("key,value,what", [
    ("cx", ".nan", "cx must be a finite number"), ("fy", ".inf", "fy must be a finite"),
    ("depth_scale", "0", "depth_scale must be positive"),
    ("depth_scale", "-0.001", "depth_scale must be positive"),
    ("max_range", "-1", "max_range must be positive"),
    ("max_range", ".nan", "max_range must be positive"),
])
def test_camera_files_with_values_no_camera_has_are_refused_naming_the_file(
        tmp_path, data_dir, key, value, what):
    cam = tmp_path / "cam.yaml"
    cam.write_text("".join(f"{k}: {value if k == key else v}\n"
                           for k, v in (CAMERA | {key: None}).items()))
    run = tt3d("score", data_dir / "tiny_depth.png", "--camera", cam, "-o", tmp_path / "x.ply")
    assert run.returncode == 1 and f"{cam}: camera file: " in run.stderr and what in run.stderr
    assert not (tmp_path / "x.ply").exists()


@pytest.mark.parametrize("header", ["x,x,y,z", "x y y z", "X,Y,Z,z"])
def test_a_text_header_naming_a_column_twice_is_refused(tmp_path, header):
    src = tmp_path / "t.csv"
    sep = "," if "," in header else " "
    src.write_text(header + "\n" + "\n".join(sep.join(["1", "2", "3", "4"]) for _ in range(5)))
    run = tt3d("info", src)
    assert run.returncode == 1 and "comes twice" in run.stderr


@pytest.mark.parametrize("axis", [0, 1, 2])
@pytest.mark.parametrize("value", [0.0, -0.01, float("nan")])
def test_a_las_header_scale_that_is_not_positive_is_refused(tmp_path, axis, value):
    import struct

    from tt3d import io
    from tt3d.cloud import Cloud

    src = tmp_path / "t.las"
    io.save_cloud(src, Cloud.from_xyz(np.random.default_rng(0).uniform(0, 5, (50, 3))))
    data = bytearray(src.read_bytes())
    struct.pack_into("<d", data, 131 + 8 * axis, value)  # x, y, z scale factors
    src.write_bytes(bytes(data))
    run = tt3d("info", src)
    assert run.returncode == 1 and "each must be a positive number" in run.stderr


def test_a_pose_whose_rotation_is_not_a_rotation_is_refused(tmp_path):
    seq = sequences.write(tmp_path / "s.h5", 2, timestamps=False)
    rows = ["0 1 0 0 0 0 1 0 0 0 0 1 0", "1 0 0 0 0 0 0 0 0 0 0 0 0"]  # key + 3x4 rows
    (tmp_path / "p.txt").write_text("\n".join(rows) + "\n")
    run = tt3d("batch", seq, "-o", tmp_path / "r.h5", "--fuse", "--poses", tmp_path / "p.txt",
               "--pose-key", "index", "-q")
    assert run.returncode == 1 and "the pose of key 1 is not a rotation" in run.stderr
    assert not (tmp_path / "r.h5").exists()


@pytest.mark.parametrize("n", ["0", "1", "100001", "1000000000000"])
def test_min_points_beyond_any_ball_is_refused(tmp_path, n):
    src = tmp_path / "f.npy"
    np.save(src, np.random.default_rng(0).uniform(-1, 1, (300, 3)))
    run = tt3d("score", src, "--method", "slope", "--min-points", n, "-o", tmp_path / "x.ply")
    assert run.returncode == 2 and "--min-points must be in 2..100000" in run.stderr


class _Deadline:
    """Fail (not hang) a test whose call takes longer than ``seconds``."""

    def __init__(self, seconds: int):
        self.seconds = seconds

    def __enter__(self):
        import signal

        def late(signum, frame):
            raise AssertionError(f"still running after {self.seconds} s (a hang)")

        self.old = signal.signal(signal.SIGALRM, late)
        signal.alarm(self.seconds)

    def __exit__(self, *exc):
        import signal

        signal.alarm(0)
        signal.signal(signal.SIGALRM, self.old)


@pytest.mark.parametrize("count_type,item_type,count_bytes", [
    ("char", "char", b"\xff"), ("char", "int", b"\xff"), ("short", "int", b"\xff\xff"),
    ("int", "uchar", b"\xff\xff\xff\xff"), ("uchar", "int", b"\x00"),
])
@pytest.mark.parametrize("faces", [2_000_000_000, 40])
def test_a_tiny_ply_with_a_lying_element_before_the_vertices_is_refused_at_once(
        tmp_path, count_type, item_type, count_bytes, faces):
    import struct

    from tt3d import io
    from tt3d.errors import InputError

    header = ("ply\nformat binary_little_endian 1.0\n"
              f"element face {faces}\nproperty list {count_type} {item_type} vertex_indices\n"
              "element vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
              "end_header\n").encode()
    src = tmp_path / "t.ply"
    src.write_bytes(header + count_bytes * 8 + struct.pack("<9f", *range(9)))
    with _Deadline(20), pytest.raises(InputError) as e:
        io.load(src)
    assert "t.ply" in str(e.value)


def test_a_recursive_glob_never_follows_folder_links(tmp_path):
    """Two link loops under a recording: '**' finds each real file once, in no time."""
    rec = tmp_path / "rec"
    (rec / "a").mkdir(parents=True)
    for k in range(2):
        np.save(rec / "a" / f"f{k}.npy", np.random.default_rng(k).uniform(-1, 1, (300, 3)))
    (rec / "a" / "loop").symlink_to(rec)  # rec/a/loop -> rec
    (rec / "up").symlink_to(tmp_path)  # rec/up -> the folder above
    with _Deadline(30):
        run = tt3d("batch", str(rec / "**" / "*.npy"), "-o", tmp_path / "r.h5", "--workers",
                   "1", "-q", "--json", "--no-map")
    assert run.returncode == 0, run.stderr
    assert json.loads(run.stdout)["frames"] == 2


def test_a_tiny_las_declaring_a_huge_organized_frame_is_refused_before_allocating(tmp_path):
    import laspy

    from tt3d import io
    from tt3d.cloud import Cloud
    from tt3d.errors import InputError

    src = tmp_path / "t.las"
    xyz = np.random.default_rng(0).uniform(0, 5, (2, 3, 3))
    io.save_cloud(src, Cloud.from_xyz(xyz))
    for shape, what in (([100_000, 100_000], "GB available"), ([2, -3], "is not N or H x W"),
                        ([1, 2], "outside the 1 x 2 frame")):
        las = laspy.read(src)
        vlr = next(v for v in las.vlrs if v.user_id == "tt3d")
        vlr.record_data = json.dumps({"shape": shape}).encode()
        las.write(tmp_path / "bad.las")
        assert (tmp_path / "bad.las").stat().st_size < 2000
        with _Deadline(20), pytest.raises(InputError, match=what):
            io.load(tmp_path / "bad.las")


def test_an_npz_whose_members_declare_more_than_they_hold_is_refused_unread(tmp_path):
    import io as pyio
    import zipfile

    from numpy.lib import format as npformat

    from tt3d import io
    from tt3d.errors import InputError

    def member(shape, data: bytes) -> bytes:
        buf = pyio.BytesIO()
        npformat.write_array_header_1_0(buf, {"descr": "<f8", "fortran_order": False,
                                              "shape": shape})
        return buf.getvalue() + data

    for shape, what in (((600_000_000, 3), "declares"), ((4, 3), None)):
        src = tmp_path / "b.npz"
        with zipfile.ZipFile(src, "w", zipfile.ZIP_DEFLATED) as z:
            z.writestr("xyz.npy", member(shape, np.zeros(12).tobytes()))
        if what is None:
            assert io.load(src).shape == (4,)
            continue
        with _Deadline(20), pytest.raises(InputError, match=what):
            io.load(src)


def test_a_small_png_declaring_a_hundred_million_pixels_is_refused_undecoded(tmp_path):
    import struct
    import zlib

    from tt3d import io
    from tt3d.errors import InputError

    def chunk(kind: bytes, data: bytes) -> bytes:
        return (struct.pack(">I", len(data)) + kind + data
                + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF))

    ihdr = struct.pack(">IIBBBBB", 10_000, 10_000, 16, 0, 0, 0, 0)  # 16-bit grey
    png = (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr)
           + chunk(b"IDAT", zlib.compress(b"\0" * 1000)) + chunk(b"IEND", b""))
    src = tmp_path / "d.png"
    src.write_bytes(png)
    (tmp_path / "d.camera.yaml").write_text("width: 10000\nheight: 10000\nfx: 5000\n"
                                            "fy: 5000\ncx: 5000\ncy: 5000\ndepth: z\n")
    with _Deadline(20), pytest.raises(InputError, match="GB available|too large"):
        io.load(src)


def test_workers_beyond_what_the_machine_can_run_are_refused(run_dir, tmp_path):
    import os

    many = tt3d("batch", run_dir / "s.h5", "-o", tmp_path / "r.h5", "--workers", "1000", "-q")
    assert many.returncode == 2 and "--workers must be at most" in many.stderr
    assert not (tmp_path / "r.h5").exists()
    cap = 4 * (os.cpu_count() or 1)
    run = tt3d("batch", run_dir / "s.h5", "-o", tmp_path / "r.h5", "--workers", cap, "-q",
               "--json", "--no-map")
    assert run.returncode == 0, run.stderr
    assert json.loads(run.stdout)["workers"] == 3  # a process for each of the 3 frames, no more


def _children(pid):
    import psutil

    return [c.pid for c in psutil.Process(pid).children(recursive=True)]


@pytest.mark.parametrize("how", ["SIGKILL", "SIGHUP"])
def test_workers_end_with_their_client_however_it_ends(tmp_path, how):
    import os
    import signal
    import subprocess
    import sys
    import time

    import psutil

    seq = sequences.write(tmp_path / "s.h5", 80)
    cmd = [sys.executable, "-m", "tt3d", "batch", str(seq), "-o", str(tmp_path / "r.h5"),
           "--workers", "2", "--threads", "1", "-q", "--no-map"]
    client = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True)
    _wait_for(tmp_path / ".r.h5.lock")
    t0 = time.time()
    while len(_children(client.pid)) < 2 and time.time() - t0 < 30:
        time.sleep(0.1)
    workers = _children(client.pid)
    assert len(workers) >= 2
    os.kill(client.pid, getattr(signal, how))
    _, err = client.communicate(timeout=60)
    if how == "SIGHUP":  # the terminal closed: stopped like Ctrl-C, frames kept
        assert client.returncode == 130 and "continue with --resume" in err
    t0 = time.time()
    while any(psutil.pid_exists(p) and psutil.Process(p).status() != psutil.STATUS_ZOMBIE
              for p in workers) and time.time() - t0 < 10:
        time.sleep(0.1)
    alive = [p for p in workers if psutil.pid_exists(p)
             and psutil.Process(p).status() != psutil.STATUS_ZOMBIE]
    assert alive == [], f"workers left running after the client's {how}"


def test_one_damaged_sequence_in_a_folder_fails_alone(tmp_path):
    folder = tmp_path / "rec"
    folder.mkdir()
    sequences.write(folder / "a.h5", 2)
    (folder / "b.h5").write_bytes(b"\x89HDF\r\n\x1a\n" + b"\x00" * 200)  # a damaged file
    run = tt3d("batch", folder, "-o", tmp_path / "r.h5", "--workers", "1", "-q", "--json",
               "--no-map")
    assert run.returncode == 1, run.stderr
    rec = json.loads(run.stdout)
    assert rec["frames"] == 3 and rec["scored"] == 2 and rec["failed"] == 1


def assert_one_line(run, code):
    assert run.returncode == code, (run.returncode, run.stderr)
    assert "Traceback" not in run.stderr and run.stderr.count("\n") == 1, run.stderr
    assert run.stderr.startswith("tt3d: error: "), run.stderr


@pytest.fixture(scope="module")
def odd_files(tmp_path_factory):
    """Files that made tt3d print a traceback: each a way a real file can be wrong."""
    import shutil

    import h5py

    from tt3d import io
    from tt3d.cloud import Cloud

    d = tmp_path_factory.mktemp("odd")
    np.save(d / "one.npy", np.array([[0.0, 0.0, 1.0]]))
    np.save(d / "two.npy", np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 1.0]]))
    io.save_cloud(d / "c.laz", Cloud.from_xyz(np.random.default_rng(0).uniform(0, 9, (4000, 3))))
    data = bytearray((d / "c.laz").read_bytes())
    data[len(data) // 2:len(data) // 2 + 200] = b"\0" * 200
    (d / "corrupt.laz").write_bytes(bytes(data))
    (d / "truncated.laz").write_bytes((d / "c.laz").read_bytes()[: len(data) * 2 // 3])
    seq = sequences.write(d / "ok.h5", 2)
    for name in ("strings", "loop", "dangling"):
        shutil.copy(seq, d / f"{name}.h5")
    with h5py.File(d / "strings.h5", "a") as f:
        del f["frames/timestamp"]
        f["frames/timestamp"] = np.array([b"noon", b"later"])
    with h5py.File(d / "loop.h5", "a") as f:
        del f["frames/distance"]
        f["frames/distance"] = h5py.SoftLink("/frames/distance")
    with h5py.File(d / "dangling.h5", "a") as f:
        del f["frames/distance"]
        f["frames/distance"] = h5py.ExternalLink("nowhere.h5", "/x")
    assert tt3d("batch", seq, "-o", d / "r.h5", "--workers", "1", "-q").returncode == 0
    edits = {"config": lambda f: f.attrs.__setitem__("config", "{not json"),
             "attr": lambda f: f["results/000000"].attrs.__delitem__("points"),
             "group": lambda f: f.__delitem__("results"),
             "addresses": lambda f: f.__delitem__("sequence")}
    for name, edit in edits.items():
        shutil.copy(d / "r.h5", d / f"edited_{name}.h5")
        with h5py.File(d / f"edited_{name}.h5", "a") as f:
            edit(f)
    return d


@pytest.mark.parametrize("args,code", [
    (["score", "{d}/ok.h5", "-o", "{t}/x.ply", "--max-memory", "inf"], 2),
    (["score", "{d}/ok.h5", "-o", "{t}/x.ply", "--max-memory", "nan"], 2),
    (["score", "{d}/ok.h5", "-o", "{t}/x.ply", "--cell", "5e-324"], 2),
    (["score", "{d}/ok.h5", "-o", "{t}/x.ply", "--cell", "1e-300"], 2),
    (["view", "{d}/one.npy", "-o", "{t}/v.png"], 1),
    (["view", "{d}/two.npy", "-o", "{t}/v.png"], 1),
    (["sweep", "{d}/two.npy", "-o", "{t}/s.png"], 1),
    (["info", "{d}/corrupt.laz"], 1),
    (["info", "{d}/truncated.laz"], 1),
    (["score", "{d}/loop.h5", "-o", "{t}/x.ply"], 1),
    (["score", "{d}/dangling.h5", "-o", "{t}/x.ply"], 1),
    (["report", "{d}/edited_config.h5"], 1),
    (["report", "{d}/edited_group.h5"], 1),
    (["report", "{d}/edited_addresses.h5"], 1),
    (["batch", "{d}/ok.h5", "-o", "{d}/edited_config.h5", "--resume", "-q"], 1),
])
def test_what_printed_a_traceback_is_one_line_now(odd_files, tmp_path, args, code):
    run = tt3d(*[a.format(d=odd_files, t=tmp_path) for a in args])
    assert_one_line(run, code)
    assert list(tmp_path.iterdir()) == []  # and nothing was written


@pytest.mark.parametrize("name", ["strings", "loop", "dangling"])
def test_a_sequence_that_cannot_be_read_fails_as_a_frame_with_one_line(odd_files, tmp_path,
                                                                      name):
    run = tt3d("batch", odd_files / f"{name}.h5", "-o", tmp_path / "r.h5", "--workers", "1",
               "-q", "--json")
    assert run.returncode == 1 and "Traceback" not in run.stderr
    assert json.loads(run.stdout)["failed"] >= 1


def test_a_hand_edited_frame_record_is_damaged_and_scored_again(odd_files, tmp_path):
    import shutil

    edited = tmp_path / "r.h5"
    shutil.copy(odd_files / "edited_attr.h5", edited)
    rep = tt3d("report", edited, "--json")
    assert rep.returncode == 0 and json.loads(rep.stdout)["damaged"] == 1
    run = tt3d("batch", odd_files / "ok.h5", "-o", edited, "--resume", "--workers", "1",
               "-q", "--json")
    assert run.returncode == 0 and json.loads(run.stdout)["scored"] == 1


def test_a_cloud_wider_than_a_fine_scale_allows_is_written_to_las(tmp_path):
    from tt3d import io

    src = tmp_path / "wide.npy"
    pts = np.array([[0.0, 0.0, 2.0], [1e8, 0.0, 1.0], [5.0, 5.0, 5.0], [3.0, 1.0, 0.0]])
    np.save(src, pts)
    run = tt3d("convert", src, tmp_path / "w.las")
    assert run.returncode == 0, run.stderr
    back = io.load(tmp_path / "w.las")
    np.testing.assert_allclose(back.xyz, pts, rtol=0, atol=0.1)  # a 0.1 m scale for 100,000 km


@pytest.mark.parametrize("sig", ["SIGTERM", "SIGHUP"])
def test_score_stopped_by_a_signal_leaves_no_partial_file(tmp_path, sig):
    import signal
    import subprocess
    import sys
    import time

    n = 300_000
    rng = np.random.default_rng(3)
    np.save(tmp_path / "big.npy", np.c_[rng.uniform(0, 30, (n, 2)), 0.05 * rng.normal(size=n)])
    out = tmp_path / "out"
    out.mkdir()
    p = subprocess.Popen([sys.executable, "-m", "tt3d", "score", str(tmp_path / "big.npy"),
                          "-o", str(out / "s.ply"), "--map", str(out / "m.png")],
                         stderr=subprocess.PIPE, text=True)
    t0 = time.time()  # wait for the write to begin (its temporary file), then signal
    while not any(q.name.endswith(".part.ply") for q in out.iterdir()):
        assert p.poll() is None and time.time() - t0 < 120, "the write never began"
        time.sleep(0.002)
    p.send_signal(getattr(signal, sig))
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130 and "interrupted" in err and "Traceback" not in err, err
    assert list(out.iterdir()) == []  # no partial file, no output: the run said it stopped


def test_a_killed_writers_temporary_file_is_removed_by_the_next_write(tmp_path):
    import os

    np.save(tmp_path / "f.npy", np.random.default_rng(0).uniform(-1, 1, (300, 3)))
    dead = tmp_path / ".s.999999999.abc123.part.ply"  # no such process
    dead.write_bytes(b"half a file")
    alive = tmp_path / f".s.{os.getpid()}.def456.part.ply"  # a writer still at work
    alive.write_bytes(b"being written")
    run = tt3d("score", tmp_path / "f.npy", "-o", tmp_path / "s.ply", "--no-map")
    assert run.returncode == 0, run.stderr
    assert not dead.exists() and alive.exists()


def test_stdin_errors_name_stdin_not_a_temporary_copy(tmp_path):
    run = tt3d("score", "-", "--format", "npy", "-o", tmp_path / "x.ply", input=b"\x93NUMPY junk")
    assert_one_line(run, 1)
    assert run.stderr.startswith("tt3d: error: -: ") and "stdin" not in run.stderr


@pytest.mark.parametrize("copy_each_commit", [False, True])
def test_a_full_disk_inside_hdf5_is_one_line_and_the_file_keeps_its_frames(tmp_path,
                                                                          monkeypatch,
                                                                          copy_each_commit):
    """h5py reports a full disk as RuntimeError (not OSError) from inside a write: the
    commit fails with one OutputError and the results file still holds what it held."""
    import h5py

    from tests.test_batch import _fake
    from tt3d.batch import results
    from tt3d.errors import OutputError

    path = tmp_path / "r.h5"
    monkeypatch.setattr(results, "COPY_SHARE", 1.0)  # every commit at once
    w = results.ResultsWriter(path, {"x": 1}, [f"f{k}" for k in range(4)], [np.nan] * 4,
                              copy_each_commit=copy_each_commit)
    w.commit([_fake(0)])

    def full(f, r, total):
        raise RuntimeError("Can't write data (file write failed: errno = 28, error message "
                           "= 'No space left on device')")

    monkeypatch.setattr(results, "write_frame", full)
    with pytest.raises(OutputError, match="cannot write: Can't write data"):
        w.commit([_fake(1)])
    w.close()
    with h5py.File(path, "r") as f:
        assert sorted(f["results"]) == ["000000"]
