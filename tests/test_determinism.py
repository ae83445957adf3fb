"""The same input and parameters give byte-identical outputs across runs and worker counts
(the results file: identical data and attributes, timings and creation time aside)."""

import time

import numpy as np
import pytest

from tests import sequences
from tests.cli import tt3d as cli_run
from tests.scenes import box_on_ground

FORMATS = ["ply", "pcd", "npz", "npy", "las", "laz"]


def tt3d(*args):
    cli_run(*args, check=True)


def test_every_output_is_byte_identical_across_runs_and_workers(tmp_path):
    pts, _ = box_on_ground(3000, 800, size=3.0, seed=2)
    src = tmp_path / "frame.npy"
    np.save(src, pts + [0, 0, -1.0])
    for run, workers in (("a", 1), ("b", 2)):
        (tmp_path / run).mkdir()
        for fmt in FORMATS:
            tt3d("score", src, "-o", tmp_path / run / f"s.{fmt}", "--threads", workers,
                 "--map", tmp_path / run / f"m_{fmt}.png")
        if run == "a":
            time.sleep(2.1)  # zip and other stamps have 2 s steps: make any of them show
    a = sorted(p.name for p in (tmp_path / "a").iterdir())
    assert a == sorted(p.name for p in (tmp_path / "b").iterdir()) and len(a) == 4 * 6
    for name in a:
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), \
            name


def test_batch_outputs_are_identical_across_runs_and_workers(tmp_path):
    from tests.test_batch import assert_same, frames_of

    seq = sequences.write(tmp_path / "s.h5", 6)
    for run, workers in (("a", 1), ("b", 2)):
        (tmp_path / run).mkdir()
        tt3d("batch", seq, "-o", tmp_path / run / "r.h5", "--workers", workers, "-q",
             "--per-frame", tmp_path / run, "--cell", "0.1")
    a, b = (frames_of(tmp_path / run / "r.h5") for run in "ab")
    for k in [k for k in a if k.endswith("@outputs")]:  # the per-frame paths: a/ and b/
        assert a.pop(k).replace("/a/", "/b/") == b.pop(k)
    assert_same(a, b)
    for p in (tmp_path / "a").iterdir():
        if p.suffix in (".ply", ".npy", ".json") or p.name.endswith(".map.png"):
            assert p.read_bytes() == (tmp_path / "b" / p.name).read_bytes(), p.name
        elif p.name.endswith(".csv"):  # the seconds column is a timing
            strip = [line.rsplit(",", 2)[0] for line in p.read_text().splitlines()]
            other = (tmp_path / "b" / p.name).read_text().splitlines()
            assert strip == [line.rsplit(",", 2)[0] for line in other]


@pytest.mark.parametrize("fmt", ["npz"])
def test_npz_members_are_dated_1980(tmp_path, fmt):
    import zipfile

    pts, _ = box_on_ground(300, 100, seed=0)
    np.save(tmp_path / "f.npy", pts)
    tt3d("score", tmp_path / "f.npy", "-o", tmp_path / "s.npz", "--no-map")
    with zipfile.ZipFile(tmp_path / "s.npz") as z:
        assert {i.date_time for i in z.infolist()} == {(1980, 1, 1, 0, 0, 0)}
