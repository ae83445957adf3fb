"""Hostile input, every loader: one line on stderr naming the file and the problem, exit 1,
no traceback, no output left behind (tests/hostile.py builds the cases)."""

import os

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


@pytest.mark.skipif(os.geteuid() == 0, reason="root reads files whatever their mode")
def test_unreadable_file(tmp_path):
    from tests.hostile import _valid

    p = tmp_path / "locked.pcd"
    _valid("pcd", p)
    p.chmod(0)
    check_refused(run("score", p, "-o", tmp_path / "s.ply"), p)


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
