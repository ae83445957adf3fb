"""Hostile input, every loader: one line on stderr naming the file and the problem, exit 1,
no traceback, no output left behind (tests/hostile.py builds the cases)."""

import json
import os
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from tests.hostile import CASES, SUFFIX, read_args
from tt3d.cli import app

RUNNER = CliRunner()


def run(*args):
    return RUNNER.invoke(app, [str(a) for a in args], catch_exceptions=False)


def check_refused(result, path, code=1):
    err = result.stderr
    assert result.exit_code == code, (result.exit_code, err, result.stdout)
    assert "Traceback" not in err and err.count("\n") == 1, err
    assert err.startswith("tt3d: error: ") and path.name in err, err


@pytest.mark.parametrize("fmt, case, make", CASES, ids=[f"{f}-{c}" for f, c, _ in CASES])
def test_bad_file_is_refused_cleanly(tmp_path, fmt, case, make):
    src = tmp_path / "in"
    src.mkdir()
    path = make(src, fmt)
    out = tmp_path / "out"
    out.mkdir()
    r = run("score", path, *read_args(fmt), "-o", out / "s.ply", "--map", out / "m.png")
    check_refused(r, path)
    assert not list(out.iterdir()), "nothing may be left in the output folder"


@pytest.mark.parametrize("fmt", sorted(SUFFIX))
def test_missing_file_and_directory(tmp_path, fmt):
    missing = tmp_path / f"missing{SUFFIX[fmt]}"
    check_refused(run("score", missing, "-o", tmp_path / "s.ply"), missing)
    if fmt != "rosbag":  # a folder is a ROS 2 bag only with its metadata.yaml
        folder = tmp_path / f"folder{SUFFIX[fmt]}"
        folder.mkdir()
        check_refused(run("score", folder, "-o", tmp_path / "s.ply"), folder)
    assert not (tmp_path / "s.ply").exists()


def test_unreadable_file(tmp_path):
    """No read permission. Root reads any file, so as root the command runs with the
    effective user 'nobody' (in this process: the interpreter lives in root's home)."""
    import shutil
    import tempfile

    import tt3d.engine.score  # noqa: F401  (imported while we may still read everything)
    import tt3d.tools.score  # noqa: F401
    from tests.hostile import _valid

    folder = Path(tempfile.mkdtemp(prefix="tt3d-perm-", dir="/tmp"))
    try:
        folder.chmod(0o777)
        locked = folder / "locked.pcd"
        _valid("pcd", locked)
        locked.chmod(0)
        if os.geteuid() == 0:
            warm = folder / "readable.pcd"  # import everything the command needs, as root
            _valid("pcd", warm)
            run("score", warm, "-o", folder / "w.ply", "--no-map")
            for q in (warm, folder / "w.ply"):
                q.unlink()
            os.seteuid(65534)
            try:
                r = run("score", locked, "-o", folder / "s.ply", "--no-map")
            finally:
                os.seteuid(0)
        else:
            r = run("score", locked, "-o", folder / "s.ply", "--no-map")
        check_refused(r, locked)
        assert "Permission denied" in r.stderr
        assert sorted(q.name for q in folder.iterdir()) == ["locked.pcd"]
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def test_las_field_named_like_a_standard_dimension_round_trips(tmp_path):
    """Found by the sweep: a float 'intensity' field made the LAS writer fail."""
    import numpy as np

    from tests.hostile import TINY
    from tt3d import io
    from tt3d.cloud import Cloud

    cloud = Cloud.from_xyz(TINY, {"intensity": np.linspace(0.5, 7.5, 12).reshape(3, 4)})
    io.save_cloud(tmp_path / "c.las", cloud)
    back = io.load(tmp_path / "c.las")
    np.testing.assert_array_equal(back.fields["intensity"], cloud.fields["intensity"])


# Geometry: a correct result (exit 0, NaN where a score is undefined) or a clear refusal.
def _grid(n=20):
    u, v = np.meshgrid(np.linspace(0.1, 2.1, n), np.linspace(0.1, 2.1, n))
    return np.stack([u, v, 0.02 * np.sin(3 * u) * np.cos(2 * v)], -1).reshape(-1, 3)


GEOMETRY = {
    "one_point": (np.array([[1.0, 2.0, 3.0]]), 0),
    "two_points": (np.array([[1.0, 2.0, 3.0], [1.1, 2.0, 3.0]]), 0),
    "identical": (np.ones((50, 3)), 0),
    "collinear": (np.c_[np.linspace(0.1, 1, 50), np.zeros(50), np.zeros(50)], 0),
    "coplanar": (np.c_[_grid()[:, :2], np.zeros(400)], 0),
    "all_nan": (np.full((30, 3), np.nan), 0),
    "with_inf": (np.r_[_grid(), [[np.inf, 0, 0], [0, -np.inf, 1]]], 0),
    "float32": (_grid().astype(np.float32), 0),
    "float64": (_grid(), 0),
}


@pytest.mark.parametrize("case", sorted(GEOMETRY))
def test_degenerate_geometry_gives_a_result_or_one_line(tmp_path, case):
    import numpy as np

    pts, code = GEOMETRY[case]
    src = tmp_path / f"{case}.npy"
    np.save(src, pts)
    out = tmp_path / "s.npz"
    r = run("score", src, "-o", out, "--map", tmp_path / "m.png", "--json")
    assert r.exit_code == code, r.stderr
    assert "Traceback" not in r.stderr and "Warning" not in r.stderr, r.stderr
    rec = json.loads(r.stdout)
    with np.load(out) as z:
        score = z["tt3d_score"]
    finite = np.isfinite(pts).all(axis=1)
    assert rec["valid_points"] == int(finite.sum())
    assert np.isnan(score[~finite]).all()
    if case in ("one_point", "two_points", "identical", "collinear", "all_nan"):
        assert rec["scored_points"] == 0 and np.isnan(score).all()  # no normal exists
    if case == "coplanar":
        assert np.nanmax(score) < 1e-6  # a plane is flat everywhere


def test_a_survey_offset_changes_no_score(tmp_path):
    """10^6 m from the origin (a UTM offset; the sensor moved with the points, as a PCD
    VIEWPOINT says): the scores equal those near the origin within 1e-6."""
    from tt3d import io
    from tt3d.cloud import Cloud

    pts, sensor = _grid(40), np.array([1.0, 1.0, 1.5])
    offset = np.array([6.5e5, 5.3e6, 310.0])
    io.save_cloud(tmp_path / "near.pcd", Cloud.from_xyz(pts, origin=sensor))
    io.save_cloud(tmp_path / "far.pcd", Cloud.from_xyz(pts + offset, origin=sensor + offset))
    scores = {}
    for name in ("near", "far"):
        r = run("score", tmp_path / f"{name}.pcd", "-o", tmp_path / f"{name}.npz", "--no-map")
        assert r.exit_code == 0, r.stderr
        with np.load(tmp_path / f"{name}.npz") as z:
            scores[name] = z["tt3d_score"]
    assert np.isfinite(scores["near"]).mean() > 0.9
    np.testing.assert_allclose(scores["far"], scores["near"], rtol=0, atol=1e-6)


# Parameters: refused before any file is read (the input here does not even exist: a usage
# error must win over the missing file), exit 2, the allowed values named.
PARAMETERS = [
    (["--method", "slope", "--scales", "12,6"], "scales must be increasing"),
    (["--method", "slope", "--scales", "6,6"], "scales must be increasing"),
    (["--method", "slope", "--scales", "a,b"], "--scales takes two comma-separated ints"),
    (["--method", "slope", "--radii", "-1,2"], "radii must be positive"),
    (["--method", "slope", "--radii", "0,2"], "radii must be positive"),
    (["--method", "slope", "--radii", "2,1"], "radii must be increasing"),
    (["--method", "magic"],
     "method must be one of ['terrain', 'paper', 'don', 'slope', 'unevenness']"),
    (["--normals", "up"], "normals must be one of ['scale', 'base']"),
    (["--threshold", "high"], "--threshold must be 'default', 'auto' or a number"),
    (["--threshold", "nan"], "threshold must be finite"),
    (["--normal-k", "1"], "--normal-k must be in 3..1000"),
    (["--min-points", "1"], "--min-points must be in 2..100000"),
    (["--cell", "0"], "--cell must be positive"),
    (["--up", "sideways"], "--up must be x, y, z"),
    (["--shape", "3by4"], "--shape must be HxW"),
    (["--depth", "deep"], "--depth must be one of ['radial', 'z']"),
    (["--columns", "a,b"], "--columns must name x, y and z"),
    (["--flying", "-1"], "flying"),
]


@pytest.mark.parametrize("command", ["score", "batch"])
@pytest.mark.parametrize("args, message", PARAMETERS, ids=[a[0] + "=" + a[1] for a, _ in
                                                            PARAMETERS])
def test_bad_parameters_are_refused_before_any_work(tmp_path, command, args, message):
    missing = tmp_path / "not_there.pcd"
    extra = ["-o", tmp_path / "r.h5"] if command == "batch" else []
    r = run(command, missing, *extra, *args)
    assert r.exit_code == 2, (r.exit_code, r.stderr)
    assert message in r.stderr and r.stderr.count("\n") == 1, r.stderr
    assert list(tmp_path.iterdir()) == []


def test_a_cloud_too_large_for_the_memory_is_refused_with_what_it_needs(tmp_path):
    pts = np.random.default_rng(0).uniform(0, 10, (200_000, 3))
    np.save(tmp_path / "big.npy", pts)
    r = run("score", tmp_path / "big.npy", "-o", tmp_path / "s.ply", "--max-memory", "0.1")
    check_refused(r, tmp_path / "big.npy")
    assert "200000 points need about 0.4 GB to score; 0.1 GB allowed" in r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["big.npy"]


def test_the_memory_estimate_bounds_the_real_peak(tmp_path):
    """The estimate must not be below what scoring really takes (peak RSS of a process)."""
    import subprocess
    import sys

    from tt3d.memory import estimate_bytes

    n = 400_000
    rng = np.random.default_rng(1)
    xy = rng.uniform(0, 13, (n, 2))
    np.save(tmp_path / "t.npy", np.c_[xy, 0.1 * np.sin(xy[:, 0]) + 0.01 * rng.normal(size=n)])
    # the child reports its own high-water mark (VmHWM of its address space after exec):
    # the rusage of a child counts the parent's pages it held between fork and exec
    code = ("import atexit, runpy, sys\n"
            "def hwm():\n"
            "    for line in open('/proc/self/status'):\n"
            "        if line.startswith('VmHWM:'):\n"
            "            sys.stderr.write('HWM ' + line.split()[1] + '\\n')\n"
            "atexit.register(hwm)\n"
            "sys.argv = ['tt3d', 'score', sys.argv[1], '-o', sys.argv[2], '-q']\n"
            "runpy.run_module('tt3d', run_name='__main__')\n")
    run = subprocess.run([sys.executable, "-c", code, str(tmp_path / "t.npy"),
                          str(tmp_path / "t.ply")], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    peak = int(run.stderr.split("HWM ")[1].split()[0]) * 1024
    need = estimate_bytes(n, "terrain")  # the default method's
    assert need >= peak, (need, peak)
    assert need < 2 * peak  # and not uselessly generous


def test_an_hdf5_file_that_makes_the_hdf5_library_allocate_gigabytes_is_refused(data_dir):
    """Found by `make fuzz`: a 13.7 kB damaged file for which libhdf5 allocates over 4 GB;
    the probe child's memory is capped, and the file is never read in this process."""
    from tt3d import io
    from tt3d.errors import InputError

    with pytest.raises(InputError, match="hdf5_allocates_gigabytes.h5: .*(memory|GB)"):
        io.load(data_dir / "hdf5_allocates_gigabytes.h5")


def test_an_hdf5_file_that_hangs_the_hdf5_library_is_refused(data_dir, monkeypatch):
    """Found by `make fuzz`: this damaged file sends libhdf5 into an endless loop."""
    from tt3d import io
    from tt3d.errors import InputError
    from tt3d.io import h5seq

    monkeypatch.setattr(h5seq, "PROBE_SECONDS", 2.0)
    with pytest.raises(InputError, match="did not finish reading frame 0 in 2 s"):
        io.load(data_dir / "hdf5_hangs_libhdf5.h5")


def test_signalling_nans_are_invalid_points_without_a_warning(tmp_path):
    """Found by `make fuzz`: sNaN bit patterns made numpy warn while converting."""
    from tt3d import io

    rows = np.full((8, 4), 0x7F800001, "<u4")  # signalling NaN, float32
    rows[:4, :3] = np.array([1.0, 2.0, 3.0], "<f4").view("<u4")
    rows.tofile(tmp_path / "snan.bin")
    cloud = io.load(tmp_path / "snan.bin")  # warnings are errors in this suite
    assert cloud.size == 8 and int(cloud.valid.sum()) == 4
