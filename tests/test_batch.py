"""tt3d batch: results equal tt3d score's, for any worker count, through kills and resumes,
failures isolated, on a Dask cluster too; the results file readable with plain h5py."""

import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import h5py
import numpy as np
import pytest
import yaml

import tests.bruteforce as bf
from tests import sequences
from tests.cli import tt3d as cli
from tt3d import io
from tt3d.batch import poses as poses_mod
from tt3d.batch.frames import expand, natural_key, stamp_from_name
from tt3d.batch.runner import BatchConfig, run_batch
from tt3d.engine.score import score_cloud
from tt3d.errors import InputError, ParameterError
from tt3d.io.options import ReadOptions
from tt3d.params import MapOptions, ScoreParams

TT3D = [sys.executable, "-m", "tt3d"]
# timings and the creation time are not data; everything else must match
TIMING_ATTRS = {"seconds", "seconds_total", "created"}

MAP = MapOptions(cell=0.1)


def config(inputs, output, **kw) -> BatchConfig:
    """A BatchConfig of one input (or several) and ``output``."""
    inputs = (inputs,) if isinstance(inputs, str) else tuple(inputs)
    return BatchConfig(inputs=inputs, output=output, **kw)


def frames_of(path) -> dict:
    """Every dataset and every non-timing attribute of a results file, by HDF5 path."""
    out = {}
    with h5py.File(path, "r") as f:
        def visit(name, obj):
            for k, v in obj.attrs.items():
                if k not in TIMING_ATTRS:
                    out[f"{name}@{k}"] = v
            if isinstance(obj, h5py.Dataset):
                out[name] = obj[()]
        f.visititems(visit)
        for k, v in f.attrs.items():
            if k not in TIMING_ATTRS:
                out[f"/@{k}"] = v
    return out


def assert_same(a: dict, b: dict):
    assert sorted(a) == sorted(b)
    for k in a:
        va, vb = a[k], b[k]
        if isinstance(va, np.ndarray) and va.dtype.kind == "f":
            np.testing.assert_array_equal(va, vb, err_msg=k)
        elif isinstance(va, np.ndarray):
            assert va.tolist() == vb.tolist(), k
        elif isinstance(va, float) and np.isnan(va):
            assert np.isnan(vb), k
        else:
            assert va == vb, k


@pytest.fixture(scope="module")
def seq(tmp_path_factory):
    return sequences.write(tmp_path_factory.mktemp("seq") / "seq.h5", 12)


@pytest.fixture(scope="module")
def reference(seq, tmp_path_factory):
    """One uninterrupted 2-worker run of ``seq``: the results everything else must equal."""
    out = tmp_path_factory.mktemp("ref") / "ref.h5"
    rec = run_batch(config(str(seq), out, map_options=MAP, threads=2))
    assert rec["scored"] == 12 and rec["failed"] == 0
    return out


def test_results_equal_tt3d_score_frame_by_frame(seq, reference):
    with h5py.File(reference, "r") as f:
        assert f.attrs["format"] == "tt3d-results" and f.attrs["frames"] == 12
        assert [a.decode() for a in f["sequence/address"][()]][3] == f"{seq}[3]"
        for t in range(12):
            g = f[f"results/{t:06d}"]
            cloud = io.load(seq, None, ReadOptions(index=t))
            r = score_cloud(cloud, ScoreParams())
            np.testing.assert_array_equal(g["score"][()], r.score.astype(np.float32))
            np.testing.assert_array_equal(g["label"][()], r.label)
            assert g.attrs["status"] == "ok" and g.attrs["valid_points"] == r.valid.sum()
            assert g.attrs["obstacle_fraction"] == pytest.approx(r.obstacle_fraction)
            assert len(g.attrs["sha256"]) == 64
            assert g["map/score"].ndim == 2
            assert json.loads(g["map/score"].attrs["sidecar"])["cell_m"] == 0.1
            assert g["score"].compression == "gzip" and g["score"].chunks is not None


def test_any_worker_count_gives_the_same_file_contents(seq, reference, tmp_path):
    one = tmp_path / "one.h5"
    run_batch(config(str(seq), one, map_options=MAP, threads=1))
    assert_same(frames_of(one), frames_of(reference))


def test_resume_of_a_finished_run_recomputes_nothing(seq, reference, tmp_path):
    copy = tmp_path / "r.h5"
    copy.write_bytes(reference.read_bytes())
    rec = run_batch(config(str(seq), copy, map_options=MAP, resume=True,
                                workers=1))
    assert rec["scored"] == 0 and rec["skipped"] == 12
    assert_same(frames_of(copy), frames_of(reference))
    assert not list(tmp_path.glob(".r.h5.*"))  # no shadow left behind


def test_resume_refuses_other_options_and_other_inputs(seq, reference, tmp_path):
    copy = tmp_path / "r.h5"
    copy.write_bytes(reference.read_bytes())
    with pytest.raises(ParameterError, match="made with other options.*score"):
        run_batch(config(str(seq), copy, params=ScoreParams(method="paper"),
                              map_options=MAP, resume=True))
    other = sequences.write(tmp_path / "other.h5", 5)
    with pytest.raises(ParameterError, match="not the run's sequence.*12 frames then, 5 now"):
        run_batch(config(str(other), copy, map_options=MAP, resume=True))


def test_existing_outputs_are_refused_before_any_work(seq, reference, tmp_path):
    copy = tmp_path / "r.h5"
    copy.write_bytes(reference.read_bytes())
    before = copy.read_bytes()
    with pytest.raises(Exception, match="exists: resume continues its run .*force starts over"):
        run_batch(config(str(seq), copy))
    assert copy.read_bytes() == before
    assert not (tmp_path / "r.frames.csv").exists()


def test_a_corrupted_frame_fails_alone_and_is_recorded(tmp_path):
    folder = tmp_path / "frames"
    folder.mkdir()
    for k in range(6):
        cloud = io.load(sequences.write(tmp_path / f"s{k}.h5", 1), None, ReadOptions())
        np.save(folder / f"f_{k}.npy", cloud.xyz)
    (folder / "f_3.npy").write_bytes(b"\x93NUMPY garbage")
    out = tmp_path / "r.h5"
    p = cli("batch", str(folder), "-o", str(out), "--workers", "2", "-q")
    assert p.returncode == 1, p.stderr
    assert "5 scored, 1 failed" in p.stderr and "Traceback" not in p.stderr
    with h5py.File(out, "r") as f:
        bad = f["results/000003"]
        assert bad.attrs["status"] == "failed" and "f_3.npy" in bad.attrs["error"]
        assert "score" not in bad
        assert all(f[f"results/{k:06d}"].attrs["status"] == "ok" for k in (0, 1, 2, 4, 5))
    rows = (tmp_path / "r.frames.csv").read_text().splitlines()
    assert rows[0].startswith("frame,address,status") and len(rows) == 7
    assert ",failed," in rows[4]
    assert (tmp_path / "r.frames.png").stat().st_size > 1000
    rep = cli("report", str(out), "--json")
    summary = json.loads(rep.stdout)
    assert summary["ok"] == 5 and summary["failed"] == 1
    assert summary["failures"][0]["frame"] == 3


def _count_done(path: Path) -> int:
    try:
        with h5py.File(path, "r") as f:
            return len(f["results"])
    except (OSError, KeyError):
        return -1


@pytest.mark.parametrize("kill_after", [0, 3, 9])
def test_sigkill_at_any_point_then_resume_gives_the_uninterrupted_results(
        seq, reference, tmp_path, kill_after):
    """Real kills: when the file holds ``kill_after`` frames (0: as soon as it exists), plus
    a random delay; the file must open and hold those frames; resume must finish it equal to
    the uninterrupted run."""
    out = tmp_path / "r.h5"
    cmd = TT3D + ["batch", str(seq), "-o", str(out), "--cell", "0.1", "--workers", "2", "-q"]
    p = subprocess.Popen(cmd + ["--threads", "1"], stderr=subprocess.DEVNULL,
                         start_new_session=True)
    deadline = time.time() + 60
    while _count_done(out) < kill_after and p.poll() is None and time.time() < deadline:
        time.sleep(0.01)
    time.sleep(np.random.default_rng(kill_after).uniform(0, 0.05))
    os.killpg(p.pid, signal.SIGKILL)  # the client and its workers
    p.wait()
    if out.exists():
        n = _count_done(out)
        assert n >= kill_after, "the results file must open and keep every committed frame"
    r = cli(*cmd[3:], "--resume")  # the resume in this process: no start-up to wait for
    assert r.returncode == 0, r.stderr
    assert_same(frames_of(out), frames_of(reference))
    assert not list(tmp_path.glob(".r.h5.*"))


def test_ctrl_c_stops_cleanly_and_keeps_finished_frames(tmp_path):
    seq = sequences.write(tmp_path / "long.h5", 300)
    out = tmp_path / "r.h5"
    p = subprocess.Popen(TT3D + ["batch", str(seq), "-o", str(out), "--workers", "1", "-q",
                                 "--no-map"], stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 60
    while _count_done(out) < 5 and time.time() < deadline:
        time.sleep(0.02)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130, err
    assert "interrupted" in err and "--resume" in err and "Traceback" not in err
    n = _count_done(out)
    assert 5 <= n < 300
    assert not list(tmp_path.glob(".r.h5.*"))


def _die_on_frame_2(job):
    """A worker function that kills its process on frame 2 (a segfault, an OOM kill)."""
    from tt3d.batch.work import score_frame

    if job.ref.index == 2:
        os._exit(9)
    return score_frame(job)


def test_a_frame_that_kills_its_worker_fails_alone(seq, tmp_path):
    from tt3d.batch.pools import DIED, LocalPool
    from tt3d.batch.runner import _jobs
    from tt3d.batch.work import Job

    refs = expand([str(seq)])[:6]
    base = Job(refs[0], ScoreParams(threads=1).validate(), ReadOptions())
    pool = LocalPool(2, _die_on_frame_2)
    results = {}
    for job in _jobs(refs, set(), base, None, None, 0.0):
        pool.submit(job)
    while pool.busy():
        for r in pool.results(1.0):
            results[r.index] = r
    pool.close()
    assert sorted(results) == list(range(6))
    assert results[2].status == "failed" and DIED in results[2].error
    assert all(results[k].status == "ok" for k in (0, 1, 3, 4, 5))


def test_per_frame_outputs_are_the_files_tt3d_score_writes(tmp_path):
    seq = sequences.write(tmp_path / "s.h5", 3)
    per = tmp_path / "per"
    per.mkdir()
    run_batch(config(str(seq), tmp_path / "r.h5", map_options=MAP,
                          per_frame=per, workers=1))
    names = sorted(p.name for p in per.iterdir())
    assert "s_000001.tt3d.ply" in names and "s_000001.tt3d.map.png" in names
    cli("score", str(seq), "--index", "1", "-o", str(tmp_path / "one.ply"),
                           "--map", str(tmp_path / "one.png"), "--cell", "0.1", check=True)
    assert (per / "s_000001.tt3d.ply").read_bytes() == (tmp_path / "one.ply").read_bytes()
    assert (per / "s_000001.tt3d.map.npy").read_bytes() == (tmp_path / "one.npy").read_bytes()


def test_report_renders_the_stored_maps_as_tt3d_score_does(seq, reference, tmp_path):
    p = cli("report", str(reference), "--maps", str(tmp_path), "--frames",
                               "4..5")
    assert p.returncode == 0, p.stderr
    assert "12 frames, 12 scored, 0 failed" in p.stdout
    assert sorted(q.name for q in tmp_path.glob("*.png")) == [
        "seq_000004.tt3d.map.png", "seq_000005.tt3d.map.png"]
    cli("score", str(seq), "--index", "4", "-o", str(tmp_path / "x.npz"),
                           "--map", str(tmp_path / "x.png"), "--cell", "0.1", check=True)
    assert (tmp_path / "seq_000004.tt3d.map.npy").read_bytes() == \
        (tmp_path / "x.npy").read_bytes()


def test_fused_map_equals_a_brute_force_accumulation(tmp_path):
    n = 6
    seq = sequences.write(tmp_path / "s.h5", n)
    traj = sequences.tum(tmp_path / "poses.txt", n)
    out = tmp_path / "r.h5"
    params = ScoreParams(method="slope", threshold=3.0)  # degrees: some cells obstacle
    rec = run_batch(config(str(seq), out, params=params, map_options=None, workers=2,
                                fuse=True, poses=traj, fuse_cell=0.2))
    assert rec["fused"]["frames"] == n
    grid = np.load(tmp_path / "r.fused.npy")
    side = json.loads((tmp_path / "r.fused.json").read_text())
    # brute force: every scored point of every frame, through its pose, into its cell
    best, count, last, votes, free, holes = {}, {}, {}, {}, {}, {}
    for k in range(n):
        cloud = io.load(seq, None, ReadOptions(index=k))
        r = score_cloud(cloud, params)
        pose = sequences.POSE.copy()
        pose[0, 3] = 0.05 * k
        seen = set()
        for p, s in zip(cloud.xyz.reshape(-1, 3), r.score.reshape(-1)):
            if not np.isfinite(s):
                continue
            w = pose[:3, :3] @ p + pose[:3, 3]
            c = (int(np.floor(w[0] / 0.2)), int(np.floor(w[1] / 0.2)))
            best[c] = max(best.get(c, -np.inf), np.float32(s))
            seen.add(c)
        # the cells free by ray and the holes, by the definition (tests/bruteforce.py), on
        # a window of the world grid holding every beam, less the cells of the frame's points
        o = pose[:3, :3] @ cloud.origin + pose[:3, 3]
        ok = np.isfinite(r.score.reshape(-1))
        w = cloud.xyz.reshape(-1, 3)[ok] @ pose[:3, :3].T + pose[:3, 3]
        span = np.vstack([w[:, :2], o[:2]]) / 0.2
        i0, j0 = np.floor(span.min(axis=0)).astype(int)
        cols, rows = np.floor(span.max(axis=0)).astype(int) - (i0, j0) + 1
        grids = bf.free_cells(w, r.score.reshape(-1)[ok] <= r.threshold, o,
                              np.array([0.0, 0.0, 1.0]), params.step_limit,
                              lambda q, i0=i0, j0=j0: (q[:, 0] / 0.2 - i0, q[:, 1] / 0.2 - j0),
                              rows, cols, 0.2, 1.0)
        free[k], holes_k = ({(int(c + i0), int(rr + j0)) for rr, c in zip(*np.nonzero(g))}
                            - seen for g in grids)
        for c in holes_k:
            holes[c] = holes.get(c, 0) + 1
        for c in seen | free[k]:
            count[c] = count.get(c, 0) + 1
            last[c] = k
        frame_best = {}
        for p, s in zip(cloud.xyz.reshape(-1, 3), r.score.reshape(-1)):
            if np.isfinite(s):
                w = pose[:3, :3] @ p + pose[:3, 3]
                c = (int(np.floor(w[0] / 0.2)), int(np.floor(w[1] / 0.2)))
                frame_best[c] = max(frame_best.get(c, -np.inf), np.float32(s))
        for c, s in frame_best.items():
            votes[c] = votes.get(c, 0) + int(s > r.threshold)
    x0, y1 = side["corner"][0], side["corner"][1]
    assert np.isfinite(grid["score"]).sum() == len(best)
    assert (grid["count"] > 0).sum() == len(count) > len(best)  # and cells free by ray
    for (i, j), c in count.items():
        row = int(round(y1 / 0.2)) - 1 - j
        col = i - int(round(x0 / 0.2))
        if (i, j) in best:
            assert grid["score"][row, col] == np.float32(best[(i, j)])
        else:
            assert np.isnan(grid["score"][row, col])
        assert grid["count"][row, col] == c
        assert grid["last_frame"][row, col] == last[(i, j)]
        assert grid["obstacle_count"][row, col] == votes.get((i, j), 0)
        assert grid["last_time"][row, col] == pytest.approx(0.1 * last[(i, j)])
    assert (grid["hole_count"] > 0).sum() == len(holes)
    for (i, j), c in holes.items():
        assert grid["hole_count"][int(round(y1 / 0.2)) - 1 - j, i - int(round(x0 / 0.2))] == c
    assert (tmp_path / "r.fused.png").stat().st_size > 500
    assert side["rule"] == "majority" and 0 < sum(votes.values()) < sum(count.values())


def test_poses_tum_and_matrix_rows_agree_and_interpolate(tmp_path):
    m = sequences.POSE
    tum = tmp_path / "a.txt"
    tum.write_text(poses_mod.tum_text([0.0, 1.0], [m, m @ _rot_z(90)]))
    rows = tmp_path / "b.csv"
    rows.write_text("stamp, T00, T01, T02, T03, T10, T11, T12, T13, T20, T21, T22, T23\n"
                    + "\n".join(", ".join(str(v) for v in [k, *x[:3].ravel()])
                                for k, x in ((0.0, m), (1.0, m @ _rot_z(90)))))
    a, b = poses_mod.read_poses(tum), poses_mod.read_poses(rows)
    for key in (0.0, 0.5, 1.0):
        np.testing.assert_allclose(a.at(key, 0), b.at(key, 0), atol=1e-9)
    np.testing.assert_allclose(a.at(0.5, 0), m @ _rot_z(45), atol=1e-9)  # slerp halfway
    assert a.at(1.2, 0.1) is None and a.at(1.05, 0.1) is not None
    bad = tmp_path / "bad.txt"
    bad.write_text("0 1 2 3\n")
    with pytest.raises(InputError, match="line 1: 4 columns"):
        poses_mod.read_poses(bad)


def _rot_z(deg):
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    r = np.eye(4)
    r[:2, :2] = [[c, -s], [s, c]]
    return r


def test_monoforce_pose_file_reads_and_places_the_scan():
    from tests.conftest import shared_file

    p = poses_mod.read_poses(shared_file("monoforce_offroad/tradr_lidar_poses.csv"))
    assert len(p.keys) == 57
    pose = p.at(stamp_from_name("tradr_1725981157_851716757"), 0.5)
    assert pose is not None
    np.testing.assert_allclose(pose[:3, :3] @ pose[:3, :3].T, np.eye(3), atol=1e-9)
    np.testing.assert_allclose(p.at(p.keys[3], 0), _rows(p.source)[3], atol=2e-3)
    # the MARV scan was taken half an hour after its pose file ends: it has no pose
    marv = poses_mod.read_poses(shared_file("monoforce_offroad/marv_lidar_poses.csv"))
    assert marv.at(stamp_from_name("marv_1727353472_601360559"), 0.5) is None


def _rows(path):
    a = np.loadtxt(path, delimiter=",", skiprows=1)
    m = np.tile(np.eye(4), (len(a), 1, 1))
    m[:, :3, :] = a[:, 1:].reshape(-1, 3, 4)
    return m


def test_inputs_expand_in_natural_order_and_refuse_what_is_not_there(tmp_path):
    for k in (10, 2, 1):
        np.save(tmp_path / f"f{k}.npy", np.zeros((3, 3)))
    (tmp_path / "f1.tt3d.ply").write_text("x")  # tt3d's own outputs are not frames
    refs = expand([str(tmp_path)])
    assert [Path(r.path).name for r in refs] == ["f1.npy", "f2.npy", "f10.npy"]
    assert [r.address for r in expand([str(tmp_path / "f*.npy")])] == [r.address for r in refs]
    with pytest.raises(InputError, match="matches no file"):
        expand([str(tmp_path / "*.pcd")])
    with pytest.raises(InputError, match="no such file"):
        expand([str(tmp_path / "missing.npy")])
    assert sorted(["a10", "a9"], key=natural_key) == ["a9", "a10"]


def test_a_bag_topic_is_a_sequence(tmp_path):
    from tests.rosbags_util import cloud_msg, write_bag

    clouds = []
    for k in range(4):
        xyz = io.load(sequences.write(tmp_path / f"s{k}.h5", 1), None, ReadOptions()).xyz
        clouds.append(np.concatenate([xyz, np.ones(xyz.shape[:2] + (1,))], axis=-1))
    bag = tmp_path / "run.bag"
    write_bag(bag, 1, [("/points", cloud_msg(c.astype(np.float32))) for c in clouds])
    out = tmp_path / "r.h5"
    rec = run_batch(config(f"{bag}:/points", out, map_options=None, workers=2))
    assert rec["scored"] == 4
    with h5py.File(out, "r") as f:
        for k in range(4):
            g = f[f"results/{k:06d}"]
            assert g.attrs["address"] == f"{bag}:/points[{k}]"
            cloud = io.load(f"{bag}:/points", None, ReadOptions(index=k))
            np.testing.assert_array_equal(g["score"][()],
                                          score_cloud(cloud).score.astype(np.float32))


def test_dask_local_cluster_gives_the_local_results(seq, reference, tmp_path):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        out = tmp_path / "dask.h5"
        rec = run_batch(config(str(seq), out, map_options=MAP,
                                    scheduler=cluster.scheduler_address))
    assert rec["scored"] == 12 and rec["workers"] == 0
    assert_same(frames_of(out), frames_of(reference))


def test_bad_options_are_refused_before_any_work(seq, tmp_path):
    out = tmp_path / "r.h5"
    cases = [
        (replace(config(str(seq), out), tau=True), "tau stores"),
        (replace(config(str(seq), out), fuse=True), "fuse needs poses"),
        (replace(config(str(seq), out), poses=Path("p.txt")), "add fuse"),
        (replace(config(str(seq), out), per_frame=seq / "nope"), "is a file, not a folder"),
        (replace(config(str(seq), out), per_frame=tmp_path, per_frame_format="xyz"),
         r"per_frame_format must be one of \['las', 'npy', 'npz', 'pcd', 'ply'\]"),
        (replace(config(str(seq), tmp_path / "r.csv")), ".h5 or .hdf5"),
    ]
    for cfg, message in cases:
        with pytest.raises(Exception, match=message):
            run_batch(cfg)
        assert not out.exists()
    p = cli("batch", str(seq), "-o", str(out), "--scheduler",
                               "tcp://127.0.0.1:9")
    assert p.returncode == 2 and "cannot connect" in p.stderr and "Traceback" not in p.stderr


def _fake(index: int):
    from tt3d.batch.work import FrameResult

    r = FrameResult(index, f"f{index}", "ok", "", f"f{index}", float(index), "0" * 64,
                    record={"points": 400, "valid_points": 400, "scored_points": 400,
                            "obstacle_fraction": 0.5, "threshold": 1.0})
    r.arrays = {"score": np.full((20, 20), index, np.float32)}
    return r


@pytest.mark.skipif(os.environ.get("HDF5_USE_FILE_LOCKING", "").upper() in ("FALSE", "0"),
                    reason="HDF5 file locking is off in this process (read when HDF5 starts)")
def test_a_reader_holding_the_file_open_never_sees_it_change(tmp_path):
    from tt3d.batch.results import ResultsWriter

    path = tmp_path / "r.h5"
    w = ResultsWriter(path, {"x": 1}, [f"f{k}" for k in range(8)], [np.nan] * 8,
                      copy_each_commit=False)
    w.commit([_fake(0), _fake(1)])
    reader = h5py.File(path, "r")  # holds this version open (HDF5 takes a shared lock)
    for k in range(2, 8, 2):
        w.commit([_fake(k), _fake(k + 1)])
        assert sorted(reader["results"]) == ["000000", "000001"]
        assert reader["results/000001/score"][0, 0] == 1
    w.close()
    reader.close()
    with h5py.File(path, "r") as f:
        assert sorted(f["results"]) == [f"{k:06d}" for k in range(8)]
        assert all(f[f"results/{k:06d}/score"][3, 3] == k for k in range(8))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.h5"]


_UNLOCKED_READER = """
import hashlib, sys, h5py
f = h5py.File(sys.argv[1], "r", locking=False)
fd = "/proc/self/fd/%d" % f.id.get_vfd_handle()
for _ in sys.stdin:
    with open(fd, "rb") as g:
        data = g.read()
    print(sorted(f["results"]), float(f["results/000001/score"][0, 0]),
          hashlib.sha256(data).hexdigest(), flush=True)
"""


def test_a_reader_without_file_locks_never_sees_its_file_change(tmp_path, monkeypatch):
    """NFS and Lustre sites set HDF5_USE_FILE_LOCKING=FALSE: their readers (here another
    process) hold the file with no lock the writer could see, so no former results file may
    ever be written again."""
    from tt3d.batch import results

    monkeypatch.setenv("HDF5_USE_FILE_LOCKING", "FALSE")
    monkeypatch.setattr(results, "COPY_SHARE", 1.0)  # commit at once, as the locked case
    path = tmp_path / "r.h5"
    w = results.ResultsWriter(path, {"x": 1}, [f"f{k}" for k in range(8)], [np.nan] * 8)
    assert w.copy_each_commit
    w.commit([_fake(0), _fake(1)])
    reader = subprocess.Popen([sys.executable, "-c", _UNLOCKED_READER, str(path)],
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        seen = []
        for k in range(2, 8, 2):
            reader.stdin.write("\n")
            reader.stdin.flush()
            seen.append(reader.stdout.readline())
            w.commit([_fake(k), _fake(k + 1)])
        reader.stdin.write("\n")
        reader.stdin.flush()
        seen.append(reader.stdout.readline())
    finally:
        reader.stdin.close()
        reader.wait(10)
        reader.stdout.close()
    w.close()
    assert seen[0].startswith("['000000', '000001'] 1.0 ")
    assert len(set(seen)) == 1, seen  # the same frames and the same bytes after 3 commits
    with h5py.File(path, "r") as f:
        assert sorted(f["results"]) == [f"{k:06d}" for k in range(8)]
        assert all(f[f"results/{k:06d}/score"][3, 3] == k for k in range(8))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.h5"]


def test_copying_commits_are_gathered_to_a_tenth_of_the_time_and_flushed_at_the_end(tmp_path):
    from tt3d.batch import results

    path = tmp_path / "r.h5"
    w = results.ResultsWriter(path, {"x": 1}, [f"f{k}" for k in range(6)], [np.nan] * 6,
                              copy_each_commit=True)
    w.copy_seconds = 3600.0  # as if a copy took an hour: nothing is due for ten hours
    for k in range(5):
        w.commit([_fake(k)])
    with h5py.File(path, "r") as f:
        assert len(f["results"]) == 0
    w.flush()
    w.commit([_fake(5)])  # gathered, then dropped by close (a kill loses it the same way)
    w.close()
    with h5py.File(path, "r") as f:
        assert sorted(f["results"]) == [f"{k:06d}" for k in range(5)]
    w = results.ResultsWriter(path, {"x": 1}, [f"f{k}" for k in range(6)], [np.nan] * 6,
                              resume=True, copy_each_commit=True)
    assert w.done == set(range(5))
    w.close()


@pytest.mark.parametrize(("folder", "kind"), [
    ("/data/run", "ext4"), ("/mnt/nfs/seq", "nfs4"), ("/mnt/nfs", "nfs4"),
    ("/mnt/nfsx", "ext4"), ("/mnt/lus tre/a", "lustre"), ("/", "ext4")])
def test_the_filesystem_of_a_folder_is_its_deepest_mount(folder, kind):
    from tt3d.io.mounts import filesystem_type, readers_may_not_lock

    mountinfo = (
        "22 1 8:1 / / rw,relatime shared:1 - ext4 /dev/sda1 rw\n"
        "40 22 0:50 / /mnt/nfs rw,relatime shared:9 - nfs4 srv:/export rw,vers=4.2\n"
        "41 22 0:51 / /mnt/lus\\040tre rw - lustre 10.0.0.1@tcp:/fs rw\n"
        "42 22 0:52 / /mnt/x rw master:3 - tmpfs tmpfs rw\n")
    assert filesystem_type(Path(folder), mountinfo) == kind
    assert readers_may_not_lock(Path(folder), {}, mountinfo) == (kind != "ext4")
    assert readers_may_not_lock(Path(folder), {"HDF5_USE_FILE_LOCKING": "FALSE"}, mountinfo)


def test_outputs_inside_the_input_folder_are_not_taken_for_frames(tmp_path):
    for k in range(3):
        cloud = io.load(sequences.write(tmp_path / f"s{k}.h5", 1), None, ReadOptions())
        np.save(tmp_path / f"f{k}.npy", cloud.xyz)
        (tmp_path / f"s{k}.h5").unlink()
    out = tmp_path / "run.h5"
    cfg = config(str(tmp_path), out, map_options=MAP, workers=1)
    assert run_batch(cfg)["frames"] == 3  # then run.h5, run.frames.csv/.png are in the folder
    rec = run_batch(replace(cfg, resume=True))
    assert rec["frames"] == 3 and rec["skipped"] == 3


def test_simulated_sequence_through_the_cli_with_fuse(tmp_path):
    scene = tmp_path / "tiny.yaml"
    scene.write_text("name: tiny\nartefacts: false\ncamera: {width: 32, height: 24}\n"
                     "boxes:\n  - {center: [3.0, 0.0], size: [0.5, 0.5, 0.5]}\n")
    cli("simulate", str(scene), "--frames", "3", "--step", "0.1", "-o",
                           str(tmp_path), check=True)
    with h5py.File(tmp_path / "tiny.h5", "r") as f:
        assert f["frames/distance"].shape == (3, 24, 32)
        assert f["frames/label"].shape == (3, 24, 32)
    traj = poses_mod.read_poses(tmp_path / "tiny.poses.txt")
    assert traj.at(0.2, 0)[0, 3] == pytest.approx(0.2)  # 0.1 m a frame, 10 Hz
    p = cli("batch", str(tmp_path / "tiny.h5"), "-o", str(tmp_path / "r.h5"),
                               "--fuse", "--poses", str(tmp_path / "tiny.poses.txt"), "--json",
                               "-q")
    assert p.returncode == 0, p.stderr
    rec = json.loads(p.stdout)
    assert rec["fused"]["frames"] == 3 and rec["fused"]["cells_seen"] > 0
    grid = np.load(tmp_path / "r.fused.npy")
    assert grid["count"].max() == 3 and grid.dtype.names[:3] == ("score", "count",
                                                                  "obstacle_count")


def test_80_frames_killed_at_random_moments_resume_to_the_same_results(tmp_path):
    seq = sequences.write(tmp_path / "s.h5", 80)
    ref = tmp_path / "ref.h5"
    cmd = TT3D + ["batch", str(seq), "--workers", "2", "--threads", "1", "-q", "--cell", "0.1"]
    subprocess.run(cmd + ["-o", str(ref)], check=True, capture_output=True)
    out = tmp_path / "r.h5"
    rng = np.random.default_rng(7)
    held = []
    for k in range(2):
        p = subprocess.Popen(cmd + ["-o", str(out)] + (["--resume"] if k else []),
                             stderr=subprocess.DEVNULL, start_new_session=True)
        time.sleep(rng.uniform(1.0, 2.5))  # start-up is ~1.5 s: some kills come before work
        os.killpg(p.pid, signal.SIGKILL)
        p.wait()
        held.append(_count_done(out))
    r = cli(*cmd[3:], "-o", str(out), "--resume")
    assert r.returncode == 0, r.stderr
    assert_same(frames_of(out), frames_of(ref))
    assert held == sorted(held), "a kill never loses committed frames"


def _hang_on_frame_1(job):
    """A worker function that never returns on frame 1 (a library stuck in a loop)."""
    from tt3d.batch.work import score_frame

    if job.ref.index == 1:
        time.sleep(3600)
    return score_frame(job)


def test_a_frame_that_hangs_fails_after_the_frame_timeout_and_the_rest_go_on(seq):
    from tt3d.batch.pools import LocalPool
    from tt3d.batch.runner import _jobs
    from tt3d.batch.work import Job

    refs = expand([str(seq)])[:4]
    base = Job(refs[0], ScoreParams(threads=1).validate(), ReadOptions())
    pool = LocalPool(2, _hang_on_frame_1, frame_timeout=4.0)
    for job in _jobs(refs, set(), base, None, None, 0.0):
        pool.submit(job)
    results = {}
    t0 = time.time()
    while pool.busy() and time.time() - t0 < 120:
        for r in pool.results(0.5):
            results[r.index] = r
    pool.close()
    assert sorted(results) == [0, 1, 2, 3]
    assert results[1].status == "failed" and "--frame-timeout" in results[1].error
    assert all(results[k].status == "ok" for k in (0, 2, 3))


def test_every_batch_and_report_option_takes_effect(tmp_path):
    seq = sequences.write(tmp_path / "s.h5", 3, timestamps=False)
    traj = tmp_path / "poses.txt"  # keyed by frame index: the sequence has no timestamps
    poses = np.repeat(sequences.POSE[None], 2, axis=0)  # frame 2 lies 1 frame past the end:
    poses[:, 0, 3] = [0.0, 0.05]  # fused only because --pose-tolerance 1 lets it
    traj.write_text(poses_mod.tum_text([0, 1], poses))
    per = tmp_path / "per"
    per.mkdir()
    out = tmp_path / "r.h5"
    p = cli(
        "batch", str(seq), "-o", str(out), "--method", "paper", "--tau", "--per-frame",
        str(per), "--per-frame-format", "npz", "--csv", str(tmp_path / "t.csv"), "--plot",
        str(tmp_path / "t.png"), "--fuse", "--poses", str(traj), "--pose-key", "index",
        "--pose-tolerance", "1", "--fuse-rule", "max", "--fuse-map", str(tmp_path / "w.png"),
        "--fuse-cell", "0.2", "--max-memory", "8", "--frame-timeout", "600", "--threads", "1",
        "--workers", "1", "-q", "--json")
    assert p.returncode == 0, p.stderr
    rec = json.loads(p.stdout)
    assert rec["fused"]["frames"] == 3 and rec["fused"]["rule"] == "max"
    assert rec["fused"]["frames_without_pose"] == 0  # (the default 0.1 leaves frame 2 out)
    assert rec["max_memory_bytes"] == 8 * 2 ** 30 and rec["frame_timeout_s"] == 600
    assert rec["threads_per_worker"] == 1 and rec["workers"] == 1
    with h5py.File(out, "r") as f:
        g = f["results/000001"]
        cloud = io.load(seq, None, ReadOptions(index=1))
        r = score_cloud(cloud, ScoreParams(method="paper"))
        np.testing.assert_array_equal(g["tau"][()], r.tau.astype(np.float32))
        assert json.loads(f.attrs["config"])["score"]["method"] == "paper"
    assert sorted(q.name for q in per.glob("*.npz")) == [f"s_{k:06d}.tt3d.npz" for k in range(3)]
    assert (tmp_path / "t.csv").read_text().count("\n") == 4 and (tmp_path / "t.png").exists()
    assert json.loads((tmp_path / "w.json").read_text())["rule"] == "max"
    rep = cli("report", str(out), "--fuse-map", str(tmp_path / "m.png"),
                                 "--fuse-rule", "majority", "--csv", str(tmp_path / "c.csv"),
                                 "--plot", str(tmp_path / "p.png"))
    assert rep.returncode == 0, rep.stderr
    assert json.loads((tmp_path / "m.json").read_text())["rule"] == "majority"
    assert (tmp_path / "c.csv").read_text() == (tmp_path / "t.csv").read_text()
    assert (tmp_path / "p.png").exists()
    again = cli("report", str(out), "--csv", str(tmp_path / "c.csv"))
    assert again.returncode == 1 and "exists; use --force" in again.stderr
    ros = cli("report", str(out), "--fuse-map", str(tmp_path / "w.yaml"))  # for robots
    assert ros.returncode == 0, ros.stderr
    side = json.loads((tmp_path / "w.json").read_text())
    meta = yaml.safe_load((tmp_path / "w.yaml").read_text())
    rows = side["shape"][0]
    assert meta["image"] == "w.pgm" and meta["resolution"] == side["cell_m"] == 0.2
    assert meta["origin"] == pytest.approx([side["corner"][0],
                                            side["corner"][1] - rows * 0.2, 0.0])
    head = (tmp_path / "w.pgm").read_bytes().split(b"\n", 4)
    assert head[0] == b"P5" and head[2] == f"{side['shape'][1]} {rows}".encode()


def test_batch_max_memory_fails_each_frame_alone_with_what_it_needs(tmp_path):
    seq = sequences.write(tmp_path / "s.h5", 2)
    p = cli("batch", str(seq), "-o", str(tmp_path / "r.h5"), "--max-memory",
                               "0.01", "--workers", "1", "-q")
    assert p.returncode == 1 and "2 failed" in p.stderr
    with h5py.File(tmp_path / "r.h5", "r") as f:
        err = f["results/000000"].attrs["error"]
    assert "480 points need about 0.3 GB to score; 0.0 GB allowed (max_memory)" in err


def test_a_results_file_into_missing_folders_makes_them_and_a_refused_run_leaves_none(
        seq, tmp_path):
    """``tt3d batch ... -o nb/x/run.h5`` makes nb/x, as every writer makes its folders (issue
    40, item 2: the lock file beside it failed, 'cannot write'); a refused run leaves no
    folder behind."""
    from tests.cli import tt3d

    out = tmp_path / "nb" / "x" / "run.h5"
    r = tt3d("batch", seq, "-o", out, "-q")
    assert r.returncode == 0, r.stderr
    assert out.is_file() and not (out.parent / f".{out.name}.lock").exists()
    r = tt3d("batch", tmp_path / "missing.h5", "-o", tmp_path / "new" / "sub" / "r.h5", "-q")
    assert r.returncode != 0 and not (tmp_path / "new").exists()
    # the lock's own folders go again when the run leaves no results file
    from tt3d.batch.results import RunLock

    lock = RunLock(tmp_path / "gone" / "deep" / "r.h5").acquire()
    assert (tmp_path / "gone" / "deep").is_dir()
    lock.release()
    assert not (tmp_path / "gone").exists()


def test_a_rerun_onto_its_results_file_names_resume_as_well_as_force(seq, tmp_path):
    """Issue 40, item 11: a rerun without --resume said only 'exists; use --force', where
    --force throws the finished frames away."""
    from tests.cli import tt3d

    out = tmp_path / "r.h5"
    assert tt3d("batch", seq, "-o", out, "-q").returncode == 0
    before = out.read_bytes()
    r = tt3d("batch", seq, "-o", out, "-q")
    assert r.returncode == 1 and "--resume continues its run" in r.stderr
    assert "--force starts over" in r.stderr and out.read_bytes() == before
