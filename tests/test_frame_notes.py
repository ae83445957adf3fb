"""Say when the frame is wrong (tt3d.engine.frame_notes): a given up far from the ground the
points show, and a cloud in millimetres, each one ``tt3d: note:`` line; right frames none."""

import logging

import numpy as np
import pytest

from tests.cli import tt3d
from tests.scenes import box_on_ground
from tt3d.cloud import Cloud
from tt3d.engine.frame_notes import frame_notes
from tt3d.engine.score import score_cloud
from tt3d.params import ScoreParams


def scan():
    """Ground 8 x 8 m with a box, seen from 1.7 m above its middle (metres)."""
    pts, _ = box_on_ground(3000, 600, size=8.0, box=0.8, seed=1)
    return pts, np.array([0.0, 0.0, 1.7])


@pytest.mark.parametrize("up,noted", [((1.0, 0.0, 0.0), True), ((0.0, 1.0, 0.3), True),
                                      ((0.0, 0.0, 1.0), False), ((0.0, 0.34, 0.94), False)])
def test_a_given_up_far_from_the_ground_plane_is_noted(up, noted):
    """90 and 73 degrees off: noted; the true up and 20 degrees off: not."""
    pts, sensor = scan()
    up = np.asarray(up) / np.linalg.norm(up)
    notes = frame_notes(pts, sensor, up, True)
    assert any("degrees from the ground plane" in n for n in notes) == noted
    assert not frame_notes(pts, sensor, up, False)  # an up the fit found is not checked


def test_millimetres_are_noted_and_metres_are_not():
    pts, sensor = scan()
    assert any("millimetres" in n for n in frame_notes(pts * 1000, sensor * 1000,
                                                       np.r_[0, 0, 1.0], False))
    assert not frame_notes(pts, sensor, np.r_[0, 0, 1.0], False)
    assert not frame_notes(pts * 1000, None, np.r_[0, 0, 1.0], False)  # no sensor: a survey


def test_the_score_tells_its_notes_on_the_tt3d_logger(caplog):
    pts, sensor = scan()
    with caplog.at_level(logging.WARNING, logger="tt3d"):
        score_cloud(Cloud.from_xyz(pts, origin=sensor), ScoreParams(up=(1.0, 0.0, 0.0)))
    assert sum("degrees from the ground plane" in r.getMessage() for r in caplog.records) == 1
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="tt3d"):
        score_cloud(Cloud.from_xyz(pts, origin=sensor), ScoreParams(up=(0.0, 0.0, 1.0)))
    assert not caplog.records


def test_the_command_says_it_in_one_line(tmp_path):
    pts, sensor = scan()
    np.save(tmp_path / "mm.npy", pts * 1000)
    r = tt3d("score", tmp_path / "mm.npy", "-o", tmp_path / "s.npz", "--no-map")
    assert r.returncode == 0
    notes = [line for line in r.stderr.splitlines() if line.startswith("tt3d: note:")]
    assert len(notes) == 1 and "millimetres" in notes[0]
