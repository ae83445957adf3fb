"""Every writer of every command and of the API, against targets that are not a plain new
file (issue 21): a character device and a FIFO are written into (as ``cp`` and ``tee``
do) and stay what they were, never replaced by a file; a link to an input is refused,
``--force`` or not, and the input keeps its bytes; a read-only folder is one line.

``WRITERS`` holds one case per output of every command; ``test_every_command_that_writes
_has_its_cases`` fails when a command is registered without them, so a new writer is
attacked the day it is added.
"""

from __future__ import annotations

import os
import stat
import threading
from pathlib import Path

import numpy as np
import pytest

from tests.cli import tt3d
from tests.test_faults import tmpfs

ROOT = os.geteuid() == 0


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    """Small inputs of every command: two NPY frames, a results file, a scene, a tile."""
    d = tmp_path_factory.mktemp("inputs")
    rng = np.random.default_rng(0)
    for k in range(2):
        np.save(d / f"f{k}.npy", np.c_[rng.uniform(-2, 2, (600, 2)),
                                       rng.normal(0, 0.01, 600) - 1.0])
    tt3d("batch", d / "f0.npy", d / "f1.npy", "-o", d / "run.h5", "--workers", "1", "-q",
         check=True)
    (d / "tiny.yaml").write_text("name: tiny\nartefacts: false\n"
                                 "camera: {width: 24, height: 16}\n")
    tile = np.c_[rng.uniform(0, 30, (3000, 2)), rng.normal(0, 0.02, 3000)]
    np.save(d / "tile.npy", tile)
    return d


#: command -> (the output's file name, the arguments that write it; {out} is the folder of
#: outputs, {target} the output, {in} the inputs' folder). ``regular``: the output must be a
#: regular file (reopened later), so a device or FIFO there is refused.
WRITERS = {
    "score -o": ("s.ply", "score {in}/f0.npy -o {target} --no-map", False),
    "score --map": ("m.png", "score {in}/f0.npy -o {out}/s.ply --map {target}", False),
    "convert": ("c.pcd", "convert {in}/f0.npy {target}", False),
    "sweep": ("w.png", "sweep {in}/f0.npy -o {target} --scales 5,7", False),
    "view": ("v.png", "view {in}/f0.npy -o {target}", False),
    "batch -o": ("b.h5", "batch {in}/f0.npy -o {target} --workers 1", True),
    "batch --csv": ("b.csv", "batch {in}/f0.npy -o {out}/b.h5 --csv {target} --workers 1",
                    False),
    "report --csv": ("r.csv", "report {in}/run.h5 --csv {target}", False),
    "report --plot": ("r.png", "report {in}/run.h5 --plot {target}", False),
    "simulate": ("tiny.npz", "simulate {in}/tiny.yaml -o {out}", False),
    "simulate-survey": ("tile_000_000.las", "simulate-survey {out} --tiles 1x1 "
                        "--tile-m 20 --density 2 --to las", False),
    "tiles": ("tile.tt3d.ply", "tiles {in}/tile.npy -o {out} --workers 1", False),
    "tiles --map": ("t.png", "tiles {in}/tile.npy -o {out} --workers 1 --map {target}",
                    False),
}
#: commands that write nothing but stdout
READERS = {"info", "formats", "eval"}


def _run(case: str, out: Path, target: Path, inputs: Path, *extra):
    args = WRITERS[case][1].format(out=out, target=target, **{"in": inputs}).split()
    return tt3d(*args, "-q", *extra)


def test_every_command_that_writes_has_its_cases():
    from tt3d.cli import app

    commands = {c.name or c.callback.__name__.replace("_", "-")
                for c in app.registered_commands}
    covered = {case.split()[0] for case in WRITERS}
    assert commands - READERS == covered, commands - READERS ^ covered


def _one_line(run, code=1):
    assert run.returncode == code, (run.returncode, run.stderr)
    assert "Traceback" not in run.stderr and run.stderr.count("\n") == 1, run.stderr
    assert run.stderr.startswith("tt3d: error: "), run.stderr


@pytest.mark.skipif(not ROOT, reason="making a device node needs root")
@pytest.mark.parametrize("case", list(WRITERS))
def test_a_character_device_is_written_into_never_replaced(inputs, tmp_path, case):
    name, _, regular = WRITERS[case]
    target = tmp_path / name
    os.mknod(target, stat.S_IFCHR | 0o666, os.makedev(1, 3))  # a /dev/null
    run = _run(case, tmp_path, target, inputs, "--force")
    assert stat.S_ISCHR(os.stat(target).st_mode), "the device was replaced"
    if regular:
        _one_line(run)
        assert "not a regular file" in run.stderr
    else:
        assert run.returncode == 0, run.stderr
    assert not [p for p in tmp_path.iterdir() if ".part" in p.name]


@pytest.mark.parametrize("case", list(WRITERS))
def test_a_fifo_gets_the_whole_file_and_stays_a_fifo(inputs, tmp_path, case):
    name, _, regular = WRITERS[case]
    target = tmp_path / name
    os.mkfifo(target)
    got = []
    reader = threading.Thread(target=lambda: got.append(target.read_bytes()), daemon=True)
    reader.start()
    try:
        run = _run(case, tmp_path, target, inputs)
    finally:
        try:  # a writer that refused never opened the FIFO: end the reader's wait
            os.close(os.open(target, os.O_WRONLY | os.O_NONBLOCK))
        except OSError:
            pass
        reader.join(10)
    assert stat.S_ISFIFO(os.stat(target).st_mode), "the FIFO was replaced"
    if regular:
        _one_line(run)
    else:
        assert run.returncode == 0, run.stderr
        assert got and len(got[0]) > 0
        if name.endswith(".ply"):
            assert got[0].startswith(b"ply\n")


def _input_of(case: str, inputs: Path) -> Path | None:
    """The file a case reads (None: it reads none)."""
    args = WRITERS[case][1].format(out="OUT", target="T", **{"in": inputs}).split()
    files = [Path(a) for a in args if a.startswith(str(inputs))]
    return files[0] if files else None


@pytest.mark.parametrize("case", [c for c in WRITERS if not c.startswith("simulate-survey")])
@pytest.mark.parametrize("force", [False, True])
def test_a_link_to_an_input_is_never_a_target(inputs, tmp_path, case, force):
    name = WRITERS[case][0]
    source = _input_of(case, inputs)
    if case == "simulate":  # its outputs are named after the scene: aim one at the scene
        name = "tiny.scene.yaml"
    before = source.read_bytes()
    target = tmp_path / name
    target.symlink_to(source)
    run = _run(case, tmp_path, target, inputs, *(["--force"] if force else []))
    _one_line(run)
    assert source.read_bytes() == before
    assert target.is_symlink() and target.resolve() == source.resolve()


@pytest.mark.parametrize("case", list(WRITERS))
def test_a_read_only_folder_is_one_line(inputs, case):
    with tmpfs("1m", readonly=True) as disk:
        run = _run(case, disk, disk / WRITERS[case][0], inputs)
        _one_line(run)
        assert str(disk) in run.stderr
        assert not list(disk.iterdir())


def test_a_link_to_a_regular_file_stays_a_link_and_its_file_is_replaced(inputs, tmp_path):
    real = tmp_path / "real.ply"
    real.write_bytes(b"old")
    link = tmp_path / "link.ply"
    link.symlink_to(real)
    run = tt3d("score", inputs / "f0.npy", "-o", link, "--no-map", "-q", "--force")
    assert run.returncode == 0, run.stderr
    assert link.is_symlink() and real.read_bytes().startswith(b"ply\n")


@pytest.mark.skipif(not ROOT, reason="making a device node needs root")
def test_a_device_that_refuses_the_bytes_is_one_line(inputs, tmp_path):
    full = tmp_path / "full.npy"
    os.mknod(full, stat.S_IFCHR | 0o666, os.makedev(1, 7))  # a /dev/full
    run = tt3d("convert", inputs / "f0.npy", full, "--force", "-q")
    _one_line(run)
    assert "No space left on device" in run.stderr
    assert stat.S_ISCHR(os.stat(full).st_mode)


@pytest.mark.skipif(not ROOT, reason="making a device node needs root")
def test_a_block_device_is_refused(inputs, tmp_path):
    block = tmp_path / "disk.ply"
    os.mknod(block, stat.S_IFBLK | 0o600, os.makedev(7, 200))
    run = tt3d("score", inputs / "f0.npy", "-o", block, "--no-map", "-q", "--force")
    _one_line(run)
    assert "not a regular file" in run.stderr and stat.S_ISBLK(os.stat(block).st_mode)


# --- the API: the same rules ------------------------------------------------------------
@pytest.mark.skipif(not ROOT, reason="making a device node needs root")
def test_api_write_into_a_device_keeps_the_device(tmp_path):
    import tt3d as api

    dev = tmp_path / "sink.npy"
    os.mknod(dev, stat.S_IFCHR | 0o666, os.makedev(1, 7))
    pts = np.random.default_rng(0).uniform(0, 1, (50, 3))
    with pytest.raises(api.OutputError, match="No space left"):
        api.write(dev, pts, force=True)
    assert stat.S_ISCHR(os.stat(dev).st_mode)


def test_api_write_never_replaces_the_file_the_cloud_came_from(inputs, tmp_path):
    import tt3d as api

    src = tmp_path / "src.npy"
    src.write_bytes((inputs / "f0.npy").read_bytes())
    os.link(src, tmp_path / "hard.npy")
    (tmp_path / "soft.npy").symlink_to(src)
    cloud = api.read(src)
    result = api.score(cloud)
    before = src.read_bytes()
    for spelling in (src, tmp_path / "." / "src.npy", tmp_path / "hard.npy",
                     tmp_path / "soft.npy"):
        with pytest.raises(api.OutputError, match="input"):
            api.write(spelling, cloud, result, force=True)
    assert src.read_bytes() == before


def test_api_write_into_a_missing_folder_is_refused(tmp_path):
    import tt3d as api

    with pytest.raises(api.OutputError, match="does not exist"):
        api.write(tmp_path / "missing" / "x.ply", np.zeros((5, 3)) + [[0, 0, 1]])
    assert not (tmp_path / "missing").exists()
