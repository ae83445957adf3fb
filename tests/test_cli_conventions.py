"""The command line's conventions (issue 12): -q on every command that writes, no progress
bar in a piped log, usage errors in one line, -o DIR/ and missing folders made, a library
where a library is better (text reader, camera rays kept)."""

from __future__ import annotations

import io as pyio
import subprocess
import sys

import numpy as np
import pytest

from tests.cli import tt3d
from tt3d import io
from tt3d.errors import InputError, OutputError, ParameterError
from tt3d.tiles.pools import TileFailed


@pytest.fixture
def frame(tmp_path):
    rng = np.random.default_rng(0)
    pts = np.c_[rng.uniform(-2, 2, (600, 2)), rng.normal(0, 0.01, 600)] + [0, 0, -1.0]
    np.save(tmp_path / "f.npy", pts)
    return tmp_path / "f.npy"


def test_every_command_that_writes_is_silent_with_q(frame, tmp_path):
    scene = tmp_path / "tiny.yaml"
    scene.write_text("name: tiny\nartefacts: false\ncamera: {width: 24, height: 16}\n")
    runs = {
        "score": tt3d("score", frame, "-o", tmp_path / "s.ply", "-q"),
        "convert": tt3d("convert", frame, tmp_path / "c.pcd", "-q"),
        "view": tt3d("view", tmp_path / "s.ply", "-o", tmp_path / "v.png", "-q"),
        "sweep": tt3d("sweep", frame, "-o", tmp_path / "w.png", "--scales", "5,7", "-q"),
        "simulate": tt3d("simulate", scene, "-o", tmp_path / "sim", "-q"),
    }
    for name, run in runs.items():
        assert run.returncode == 0, (name, run.stderr)
        assert run.stdout == "" and run.stderr == "", (name, run.stdout, run.stderr)
    assert (tmp_path / "sim" / "tiny.npz").exists()


def test_a_piped_log_gets_a_line_a_tenth_not_a_bar():
    from tt3d.cli.common import Progress

    log = pyio.StringIO()  # not a terminal
    p = Progress(False, log)
    p.start(100, 0)
    for k in range(100):
        p(1, int(k == 50))
    p.close()
    lines = log.getvalue().splitlines()
    assert "\r" not in log.getvalue() and len(lines) == 10
    assert lines[-1].startswith("tt3d batch: 100/100 frames, 1 failed")
    quiet = pyio.StringIO()
    q = Progress(True, quiet)
    q.start(10, 0)
    q(10, 0)
    assert quiet.getvalue() == ""


@pytest.mark.parametrize(("args", "says"), [
    (["score", "f.npy", "--nope"], "No such option: --nope"),
    (["score", "f.npy", "--cell", "abc"], "Invalid value for '--cell'"),
    (["score"], "Missing argument 'IN...'"),
])
def test_usage_errors_are_one_line_with_exit_2(frame, args, says):
    run = subprocess.run([sys.executable, "-m", "tt3d", *args], cwd=frame.parent,
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 2
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("tt3d: error: ") and says in lines[0]
    assert "╭" not in run.stderr


def test_o_dir_and_missing_folders_are_made(frame, tmp_path):
    run = tt3d("score", frame, "-o", f"{tmp_path}/new/", "--no-map", "-q")
    assert run.returncode == 0, run.stderr
    assert (tmp_path / "new" / "f.tt3d.ply").exists()
    run = tt3d("score", frame, "-o", tmp_path / "a" / "b" / "s.ply", "-q")
    assert run.returncode == 0, run.stderr
    assert sorted(p.name for p in (tmp_path / "a" / "b").iterdir()) == [
        "s.map.json", "s.map.npy", "s.map.png", "s.ply"]  # the map after -o, not the input


def test_a_file_where_a_folder_would_go_is_refused_and_nothing_is_made(frame, tmp_path):
    (tmp_path / "afile").write_text("mine")
    run = tt3d("score", frame, "-o", tmp_path / "afile" / "x" / "s.ply")
    assert run.returncode == 1 and "is a file, not a folder" in run.stderr
    assert (tmp_path / "afile").read_text() == "mine"


def test_a_failed_write_leaves_no_folder_it_made(tmp_path):
    from tt3d.io.atomic import atomic_path

    with pytest.raises(RuntimeError):
        with atomic_path(tmp_path / "x" / "y" / "f.ply") as tmp:
            tmp.write_bytes(b"half")
            raise RuntimeError("disk on fire")
    assert list(tmp_path.iterdir()) == []


def test_text_rows_of_different_lengths_are_refused_in_one_line(tmp_path):
    p = tmp_path / "t.xyz"
    p.write_text("x y z i\n1 2 3 4\n5 6 7\n")
    with pytest.raises(InputError, match="t.xyz: a value is not a number, or a row is short"):
        io.load(p)
    p.write_text("# only a comment\nx,y,z\n")
    with pytest.raises(InputError, match="no points"):
        io.load(p)


def test_text_with_commas_semicolons_tabs_and_comments_reads_as_the_definition(tmp_path):
    rng = np.random.default_rng(1)
    table = np.round(rng.normal(size=(50, 4)), 6)
    seps = [",", ";", "\t", " ", ", "]
    lines = ["// exported", "x,y,z,intensity"]
    for k, row in enumerate(table):
        lines.append(seps[k % len(seps)].join(repr(float(v)) for v in row))
        if k == 10:
            lines.append("# a comment in the middle")
    p = tmp_path / "t.csv"
    p.write_text("\r\n".join(lines) + "\r\n")
    c = io.load(p)
    np.testing.assert_array_equal(c.xyz, table[:, :3])
    np.testing.assert_array_equal(c.fields["intensity"], table[:, 3])


def test_camera_rays_are_computed_once_and_read_only():
    from tt3d.camera import CameraModel

    cam = CameraModel(64, 48, 50.0, 50.0, 31.5, 23.5, (0.1, -0.05, 0.0, 0.0, 0.01))
    a = cam.rays()
    assert cam.rays() is a and not a.flags.writeable
    same = CameraModel(64, 48, 50.0, 50.0, 31.5, 23.5, (0.1, -0.05, 0.0, 0.0, 0.01),
                       name="another name")
    assert same.rays() is a  # the same intrinsics share the rays
    unit = cam.rays(unit=True)
    np.testing.assert_allclose(np.linalg.norm(unit, axis=-1), 1.0)
    np.testing.assert_allclose(unit, a / np.linalg.norm(a, axis=-1, keepdims=True))


@pytest.mark.parametrize("err", [
    InputError("/data/a.laz", "changed during the run", ("fmt",)),
    OutputError("/out", "No space left on device"),
    ParameterError("tile_m", "must be positive metres, got 0", ("halo_m",)),
    ParameterError("tile_m and halo_m clash", params=("tile_m", "halo_m")),
    TileFailed(("writing", "/data/a.laz"), "BrokenProcessPool: gone"),
])
def test_every_error_reaches_a_client_from_its_worker_as_itself(err):
    """A worker process's error is pickled back to its client: the same class, one line,
    path and parameters (unpicklable errors broke the whole pool instead)."""
    import pickle

    got = pickle.loads(pickle.dumps(err))
    assert type(got) is type(err) and str(got) == str(err)
    assert got.params == err.params and getattr(got, "path", None) == getattr(err, "path", None)


@pytest.mark.parametrize("command", [["score", "f.npy", "-o", "-", "--format", "npy", "--no-map"],
                                     ["convert", "f.npy", "-", "--to", "npy"]])
def test_a_closed_pipe_is_a_quiet_end(tmp_path, command):
    """``tt3d score ... -o - | head -c 100``: no 'Broken pipe' error, the exit status of a
    process a closed pipe ended (141), as other Unix tools (issue 40, item 12)."""
    import subprocess
    import sys

    np.save(tmp_path / "f.npy", np.random.default_rng(0).normal(size=(20000, 3)))
    p = subprocess.Popen([sys.executable, "-m", "tt3d", *command], cwd=tmp_path,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    p.stdout.read(100)
    p.stdout.close()  # the reader goes away
    with p.stderr:
        err = p.stderr.read().decode()
    assert p.wait(timeout=120) == 141, err
    assert "Broken pipe" not in err and "Traceback" not in err


def test_a_flag_is_named_as_a_word_never_inside_a_file_name(tmp_path):
    """Issue 40, item 7: the depth hint read 'put <stem>.--camera.yaml beside it': the
    parameter's name was rewritten as a flag inside a file name. It names the files it
    looks for, and the flag once."""
    from PIL import Image

    Image.fromarray(np.full((8, 10), 1500, np.uint16)).save(tmp_path / "d.png")
    r = tt3d("score", tmp_path / "d.png", "-o", tmp_path / "s.npz")
    assert r.returncode == 1
    assert "d.camera.yaml" in r.stderr and ".--camera" not in r.stderr
    assert "give --camera" in r.stderr and "calibration*.json" in r.stderr


def test_a_folder_is_refused_with_what_to_use_and_a_misnamed_file_read_by_content(tmp_path):
    """Issue 40, item 10: 'tt3d score seq/' said 'unknown format; give --format'; a PCD with
    no extension, or named .ply, was not read by its content."""
    import shutil
    from pathlib import Path

    demo = Path(__file__).resolve().parents[1] / "data" / "camcube_container.pcd"
    (tmp_path / "seq").mkdir()
    r = tt3d("score", tmp_path / "seq", "-o", tmp_path / "s.npz")
    assert r.returncode == 1 and "is a folder" in r.stderr and "tt3d batch" in r.stderr
    for name in ("frame", "frame.ply"):
        shutil.copy(demo, tmp_path / name)
        assert io.load(tmp_path / name).shape == (204, 204)
    (tmp_path / "junk.ply").write_bytes(b"\x00" * 64)  # no magic: the suffix's reader says
    with pytest.raises(InputError, match="junk.ply"):
        io.load(tmp_path / "junk.ply")
