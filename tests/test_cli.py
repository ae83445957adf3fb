"""The command line: outputs, --json, exit codes, messages. In this process (tests.cli),
except the pipe test, which runs the real ``python -m tt3d`` entry point."""

import json
import subprocess
import sys

import numpy as np
import pytest

from tests.cli import tt3d
from tests.scenes import box_on_ground
from tt3d import io


@pytest.fixture
def frame(tmp_path):
    pts, _ = box_on_ground(1500, 500, size=3.0, seed=0)
    path = tmp_path / "frame.npy"
    np.save(path, pts + [0, 0, -1.0])
    return path


def test_score_writes_cloud_and_map_beside_input_and_json(frame):
    run = tt3d("score", frame, "--method", "slope", "--radii", "0.2,10", "--up", "z", "--json")
    assert run.returncode == 0, run.stderr
    rec = json.loads(run.stdout)
    d = frame.parent
    assert sorted(p.name for p in d.iterdir()) == [
        "frame.npy", "frame.tt3d.map.json", "frame.tt3d.map.npy", "frame.tt3d.map.png",
        "frame.tt3d.ply"]
    assert rec["points"] == rec["valid_points"] == len(np.load(frame))
    assert rec["radii"] == [0.2, 10.0]
    assert 0 < rec["obstacle_fraction"] < 0.5
    assert {"load", "tree", "radius_0.2", "radius_10", "score", "write"} <= set(rec["seconds"])
    assert rec["compute_s"] < sum(rec["seconds"].values())
    back = io.load(d / "frame.tt3d.ply")
    assert back.shape == (len(np.load(frame)),)


def test_existing_outputs_are_not_overwritten_without_force(frame):
    out = frame.parent / "frame.tt3d.ply"
    out.write_text("precious")
    run = tt3d("score", frame, "--method", "slope", "--radii", "0.2,10")
    assert run.returncode == 1
    assert run.stderr.strip() == f"tt3d: error: {out}: exists; use --force to overwrite"
    assert out.read_text() == "precious"
    assert not (frame.parent / "frame.tt3d.map.png").exists()
    assert tt3d("score", frame, "--method", "slope", "--radii", "0.2,10", "--force",
                "-q").returncode == 0
    assert io.load(out).shape == (len(np.load(frame)),)


@pytest.mark.parametrize("args, message", [
    (["--method", "slope", "--scales", "12,6"], "scales must be increasing"),
    (["--method", "slope", "--scales", "6"], "--scales takes two comma-separated ints"),
    (["--method", "slope", "--radii", "0,1"], "radii must be positive"),
    (["--normals", "sideways"], "normals must be one of ['scale', 'base']"),
    (["--threshold", "high"], "--threshold must be 'default', 'auto' or a number"),
    (["--up", "w"], "--up must be"),
    (["--cell", "-1"], "--cell must be positive"),
])
def test_bad_parameters_exit_2_before_any_work(frame, args, message):
    run = tt3d("score", frame, *args)
    assert run.returncode == 2
    assert message in run.stderr and run.stderr.count("\n") == 1
    assert sorted(p.name for p in frame.parent.iterdir()) == ["frame.npy"]


def test_bad_input_exits_1_with_one_line(tmp_path, data_dir):
    run = tt3d("score", data_dir / "lying_points.pcd", "-o", tmp_path / "x.ply", "--no-map")
    assert run.returncode == 1
    assert run.stderr.startswith("tt3d: error: ") and "lying_points.pcd" in run.stderr
    assert run.stderr.count("\n") == 1 and "Traceback" not in run.stderr
    assert list(tmp_path.iterdir()) == []
    missing = tt3d("info", tmp_path / "nope.ply")
    assert missing.returncode == 1 and "nope.ply: No such file" in missing.stderr


def test_output_format_from_suffix_and_unknown_suffix(frame, tmp_path):
    out = tmp_path / "s.npz"
    assert tt3d("score", frame, "--method", "slope", "--radii", "0.2,10", "-o", out,
                "--no-map").returncode == 0
    with np.load(out) as z:
        assert set(z.files) >= {"xyz", "tt3d_score", "tt3d_label", "tt3d_normals", "tt3d_scales",
                               "tt3d_params"}
        assert "tau" not in z.files  # slope computes no tau (method paper alone does)
        params = json.loads(str(z["tt3d_params"]))
    assert params["radii"] == [0.2, 10.0] and params["radii_from"] == "given"
    assert params["normals"] == "scale" and params["threshold_used"] > 0
    default = tt3d("score", frame, "-o", tmp_path / "d.npz", "--no-map", "--json")
    rec = json.loads(default.stdout)
    with np.load(tmp_path / "d.npz") as z:
        params = json.loads(str(z["tt3d_params"]))
    assert params["radii"] == rec["radii"] == [0.15, 2.4]  # the support's first and last
    assert params["radii_from"] == "support grown from the data" and params["scales"] is None
    assert params["method"] == "terrain" and params["threshold"] == 1.0
    assert len(params["up_used"]) == 3 and params["up_from"]
    slope = tt3d("score", frame, "--method", "slope", "-o", tmp_path / "sl.npz", "--no-map")
    assert slope.returncode == 0, slope.stderr
    with np.load(tmp_path / "sl.npz") as z:
        params = json.loads(str(z["tt3d_params"]))
    n = len(np.load(frame))
    assert params["radii"] == pytest.approx([32 / n**0.5, 4096 / n**0.5])
    assert params["radii_from"] == "scales" and params["scales"] == [5, 12]
    assert params["method"] == "slope" and params["threshold"] == 20.0
    bad = tt3d("score", frame, "-o", tmp_path / "s.txt", "--no-map")
    assert bad.returncode == 1
    assert f"unknown format; known: {', '.join(sorted(io.WRITERS))}" in bad.stderr


def test_info_json(data_dir):
    run = tt3d("info", data_dir / "organized_compressed.pcd", "--json")
    assert run.returncode == 0, run.stderr
    rec = json.loads(run.stdout)
    assert rec["points"] == 12 and rec["shape"] == [3, 4] and rec["invalid"] == 1
    assert rec["fields"] == ["x", "y", "z", "intensity"]
    lo, hi = rec["bounds"]
    assert lo[0] == 0 and hi[0] == pytest.approx(0.3)


def test_version_and_formats():
    v = tt3d("--version")
    assert v.returncode == 0 and v.stdout.startswith("tt3d ") and "numpy" in v.stdout
    rec = json.loads(tt3d("formats", "--json").stdout)
    assert rec["read"] == sorted(io.READERS) and rec["write"] == sorted(io.WRITERS)
    assert rec["convert"] == sorted(io.CLOUD_WRITERS)
    assert rec["map"] == ["png", "yaml", "tif", "npz"]
    assert set(rec["formats"]) == set(io.FORMATS)
    assert rec["formats"]["depth"]["suffixes"] == [".png", ".tif", ".tiff"]
    table = tt3d("formats").stdout
    assert all(name in table for name in io.FORMATS)


def test_pipes_stdin_to_stdout(frame):
    data = frame.read_bytes()
    run = subprocess.run([sys.executable, "-m", "tt3d", "score", "-", "--format", "npy",
                          "-o", "-", "--method", "slope", "--radii", "0.2,10",
                          "--json"], input=data,
                         capture_output=True, timeout=300)
    assert run.returncode == 0, run.stderr
    import io as pyio

    table = np.load(pyio.BytesIO(run.stdout))  # stdout holds only the data
    assert table.shape == (len(np.load(frame)),) and "tt3d_score" in table.dtype.names
    rec = json.loads(run.stderr.decode().strip().splitlines()[-1])  # the record on stderr
    assert rec["input"] == "-" and rec["outputs"] == ["-"]
    assert sorted(p.name for p in frame.parent.iterdir()) == ["frame.npy"]  # no map, no files
    back = subprocess.run([sys.executable, "-m", "tt3d", "info", "-", "--format", "npy",
                           "--json"], input=run.stdout, capture_output=True, timeout=300)
    assert json.loads(back.stdout)["fields"][:3] == ["x", "y", "z"]


def test_stdin_needs_format(frame):
    run = tt3d("score", "-", input="")
    assert run.returncode == 2 and "needs --format" in run.stderr


def test_traceback_and_min_points(frame, data_dir):
    run = tt3d("score", data_dir / "lying_points.pcd", "--no-map", "--traceback")
    assert run.returncode != 0 and "Traceback" in run.stderr and "InputError" in run.stderr
    a = json.loads(tt3d("score", frame, "--method", "slope", "--radii", "0.05,10", "--no-map",
                        "--json",
                        "-o", frame.parent / "a.npz").stdout)
    b = json.loads(tt3d("score", frame, "--method", "slope", "--radii", "0.05,10", "--no-map",
                        "--json",
                        "--min-points", "8", "-o", frame.parent / "b.npz").stdout)
    assert b["scored_points"] < a["scored_points"]  # sparser balls give NaN with 8


def test_formats_json_agrees_with_the_table_in_docs_formats_md():
    """The documented table (written by hand for readers) and ``tt3d formats --json``
    (built from the registry) must tell the same: names, suffixes, writers, read options."""
    from pathlib import Path

    doc = (Path(__file__).resolve().parents[1] / "docs" / "formats.md").read_text()
    start = doc.index("| format | suffixes |")
    rows = doc[start:].split("\n\n")[0].splitlines()[2:]  # the table, to its blank line
    table = {}
    for line in rows:
        cells = [c.strip() for c in line.split("|")[1:-1]]
        name = cells[0].strip("`")
        suffixes = [t.strip(",") for t in cells[1].split() if t.startswith(".")]
        options = {"no_flags": "use_flags"}
        table[name] = {"suffixes": suffixes, "write": cells[3].startswith("yes"),
                       "convert": cells[3].endswith("yes") or "/ yes" in cells[3],
                       "read_options": sorted(options.get(o, o) for o in cells[4].split())}
    rec = json.loads(tt3d("formats", "--json").stdout)
    assert set(table) == set(rec["formats"])
    for name, want in table.items():
        got = rec["formats"][name]
        assert got["suffixes"] == want["suffixes"], name
        assert got["write"] == want["write"] and (name in rec["convert"]) == want["convert"], name
        assert sorted(set(got["read_options"]) - {"shape"}) == want["read_options"], name


def test_many_inputs_in_one_process_and_every_output_checked_first(tmp_path):
    pts, _ = box_on_ground(1200, 400, size=3.0, seed=1)
    srcs = []
    for k in range(3):
        srcs.append(tmp_path / f"f{k}.npy")
        np.save(srcs[-1], pts + [0.01 * k, 0, -1.0])
    run = tt3d("score", *srcs, "--json", "--no-map")
    assert run.returncode == 0, run.stderr
    recs = [json.loads(line) for line in run.stdout.splitlines()]
    assert [r["input"] for r in recs] == [str(s) for s in srcs]
    assert all((tmp_path / f"f{k}.tt3d.ply").exists() for k in range(3))
    alone = json.loads(tt3d("score", srcs[1], "--json", "--no-map", "-o",
                            tmp_path / "alone.ply").stdout)
    assert alone["obstacle_fraction"] == recs[1]["obstacle_fraction"]
    assert (tmp_path / "alone.ply").read_bytes() == (tmp_path / "f1.tt3d.ply").read_bytes()
    # a quoted glob, into a folder; then again: every output exists, nothing is rewritten
    out = tmp_path / "out"
    out.mkdir()
    assert tt3d("score", str(tmp_path / "f*.npy"), "-o", out, "-q").returncode == 0
    assert sorted(p.name for p in out.iterdir()) == sorted(
        f"f{k}.tt3d{e}" for k in range(3) for e in (".ply", ".map.png", ".map.npy",
                                                       ".map.json"))
    before = {p: p.stat().st_mtime_ns for p in out.iterdir()}
    for p in out.glob("f0.*"):  # the first input's outputs gone, the others' there:
        p.unlink()  # refused before the first is scored
    again = tt3d("score", str(tmp_path / "f*.npy"), "-o", out)
    assert again.returncode == 1 and "f1.tt3d.ply: exists" in again.stderr
    assert not (out / "f0.tt3d.ply").exists()  # nothing was scored
    assert all(p.stat().st_mtime_ns == t for p, t in before.items() if p.exists())
    assert tt3d("score", str(tmp_path / "f*.npy"), "-o", out, "-q", "--force").returncode == 0
    assert (out / "f0.tt3d.ply").read_bytes() == (tmp_path / "f0.tt3d.ply").read_bytes()


def test_many_inputs_one_bad_file_fails_alone(tmp_path, data_dir):
    pts, _ = box_on_ground(800, 300, size=3.0, seed=2)
    good = tmp_path / "good.npy"
    np.save(good, pts)
    run = tt3d("score", data_dir / "lying_points.pcd", good, "-o", tmp_path, "--no-map")
    assert run.returncode == 1
    assert "lying_points.pcd" in run.stderr and "1 of 2 inputs failed" in run.stderr
    assert (tmp_path / "good.tt3d.ply").exists()


def test_outputs_that_collide_with_each_other_or_an_input_are_refused(tmp_path):
    pts, _ = box_on_ground(600, 200, size=3.0, seed=3)
    src = tmp_path / "frame.npy"
    np.save(src, pts)
    for args, what in ((["--map", tmp_path / "frame.png"], "is an input"),
                       (["-o", tmp_path / "x.npy", "--map", tmp_path / "x.png"],
                        "two outputs would write this file")):
        run = tt3d("score", src, *args, "--force")
        assert run.returncode == 1 and what in run.stderr, run.stderr
        assert np.array_equal(np.load(src), pts)  # the input is intact
    both = tt3d("score", src, tmp_path / "sub" / ".." / "frame.npy", "-o", tmp_path)
    assert both.returncode == 1 and "written for both" in both.stderr


def test_read_options_a_format_cannot_use_are_refused(frame, tmp_path):
    run = tt3d("score", frame, "--min-amplitude", "50", "-o", tmp_path / "x.ply")
    assert run.returncode == 2
    assert run.stderr.strip() == ("tt3d: error: --min-amplitude does nothing for npy input "
                                  "(it is used by npz, hdf5, rosbag)")
    assert not (tmp_path / "x.ply").exists()
    b = tt3d("batch", frame, "-o", tmp_path / "r.h5", "--columns", "x,y,z")
    assert b.returncode == 2 and "--columns does nothing for npy input" in b.stderr
    assert not (tmp_path / "r.h5").exists()


def test_score_and_batch_share_one_error_policy(tmp_path):
    """A map cell too fine for the cloud: tt3d score writes nothing and exits 2; tt3d batch
    fails that frame with the same message (it used to store no map without a word)."""
    from tests import sequences

    seq = sequences.write(tmp_path / "s.h5", 2)
    one = tt3d("score", seq, "-o", tmp_path / "one.ply", "--cell", "1e-5")
    assert one.returncode == 2 and "--cell 1e-05 m gives a" in one.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.h5"]  # nothing written
    run = tt3d("batch", seq, "-o", tmp_path / "r.h5", "--cell", "1e-5", "--workers", "1",
               "-q")
    assert run.returncode == 1 and "2 failed" in run.stderr
    import h5py

    with h5py.File(tmp_path / "r.h5", "r") as f:
        errors = [f[f"results/{k:06d}"].attrs["error"] for k in range(2)]
    assert all("cell 1e-05 m gives a" in e and "use a larger cell" in e for e in errors)
    ok = tt3d("batch", seq, "-o", tmp_path / "r2.h5", "--workers", "1", "-q", "--json")
    assert ok.returncode == 0 and json.loads(ok.stdout)["scored"] == 2
