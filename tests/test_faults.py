"""Faults: a full disk and a read-only folder give one clear line, leave no partial file and
never damage an existing output; a batch that hits one keeps its results file whole."""

import errno
import os
import subprocess
import uuid
from contextlib import contextmanager
from pathlib import Path

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from tests import sequences
from tests.scenes import box_on_ground
from tt3d.cli import app

RUNNER = CliRunner()


def run(*args):
    return RUNNER.invoke(app, [str(a) for a in args], catch_exceptions=False)


@pytest.fixture
def frame(tmp_path):
    pts, _ = box_on_ground(1500, 500, size=3.0, seed=0)
    np.save(tmp_path / "frame.npy", pts + [0, 0, -1.0])
    return tmp_path / "frame.npy"


@contextmanager
def tmpfs(size: str, readonly: bool = False):
    """A real small filesystem (needs root and mount; the test skips otherwise)."""
    where = Path(f"/tmp/tt3d-tmpfs-{uuid.uuid4().hex[:8]}")
    where.mkdir()
    opts = f"size={size}" + (",ro" if readonly else "")
    if os.geteuid() != 0 or subprocess.run(["mount", "-t", "tmpfs", "-o", opts, "tmpfs",
                                            str(where)], capture_output=True).returncode:
        where.rmdir()
        pytest.skip("cannot mount a tmpfs here (needs root)")
    try:
        yield where
    finally:
        subprocess.run(["umount", str(where)], check=True)
        where.rmdir()


def check_one_line(r, *words):
    assert r.exit_code == 1, (r.exit_code, r.stderr)
    assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr, r.stderr
    for w in words:
        assert w in r.stderr, r.stderr


def test_real_full_disk_keeps_the_existing_output(frame):
    with tmpfs("32k") as disk:
        out = disk / "scored.ply"
        out.write_bytes(b"an earlier result the user keeps")
        r = run("score", frame, "-o", out, "--no-map", "--force")  # the PLY needs ~70 kB
        check_one_line(r, "scored.ply", "No space left on device")
        assert out.read_bytes() == b"an earlier result the user keeps"
        assert sorted(p.name for p in disk.iterdir()) == ["scored.ply"]


def test_real_read_only_folder(frame):
    with tmpfs("1m", readonly=True) as disk:
        r = run("score", frame, "-o", disk / "scored.ply", "--no-map")
        check_one_line(r, "scored.ply", "Read-only file system")
        assert list(disk.iterdir()) == []


@pytest.mark.parametrize("fmt", ["ply", "pcd", "npz", "npy", "las"])
@pytest.mark.parametrize("code", [errno.ENOSPC, errno.EROFS, errno.EIO])
def test_any_write_failure_leaves_nothing_and_keeps_what_was_there(frame, monkeypatch, fmt,
                                                                    code):
    """Injected: every writer fails half-way (after writing some bytes)."""
    from tt3d import io

    real = io.WRITERS[fmt]

    def failing(path, cloud, result):
        real(path, cloud, result)
        with open(path, "r+b") as f:
            f.truncate(100)
        raise OSError(code, os.strerror(code))

    monkeypatch.setitem(io.WRITERS, fmt, failing)
    out = frame.with_name(f"scored.{fmt}")
    out.write_bytes(b"kept")
    r = run("score", frame, "-o", out, "--no-map", "--force")
    check_one_line(r, out.name, os.strerror(code))
    assert out.read_bytes() == b"kept"
    assert sorted(p.name for p in frame.parent.iterdir()) == ["frame.npy", out.name]


def test_batch_that_hits_a_full_disk_keeps_its_results_and_resumes(tmp_path, monkeypatch):
    from tt3d.batch import results
    from tt3d.batch.runner import BatchConfig, run_batch
    from tt3d.errors import OutputError

    seq = sequences.write(tmp_path / "s.h5", 8)
    out = tmp_path / "r.h5"
    calls = {"n": 0}
    real = results._fsync

    def fsync(path):
        calls["n"] += 1
        if calls["n"] == 7:  # mid-way through the third commit or so
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        real(path)

    monkeypatch.setattr(results, "_fsync", fsync)
    with pytest.raises(OutputError, match="No space left on device"):
        run_batch(BatchConfig(inputs=(str(seq),), output=out, workers=1))
    with h5py.File(out, "r") as f:  # whole, with the frames committed before the fault
        held = len(f["results"])
    assert 1 <= held < 8
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.h5", "s.h5"]
    monkeypatch.setattr(results, "_fsync", real)
    rec = run_batch(BatchConfig(inputs=(str(seq),), output=out, workers=1, resume=True))
    assert rec["skipped"] == held and rec["scored"] == 8 - held
