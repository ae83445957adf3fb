"""The map's extent follows the bulk of the points (issue 40, item 1): one stray return
kilometres out neither fails the frame nor stretches its map; it is left out with one note;
``--map-extent`` sets the extent."""

import json

import numpy as np
import pytest

from tests.cli import tt3d
from tests.scenes import box_on_ground
from tt3d.cloud import Cloud
from tt3d.frame import process_frame
from tt3d.maps import map_extent
from tt3d.params import MapOptions, ScoreParams


def scan(stray=None):
    """A lidar-like scan: ground 40 x 40 m with a box, the sensor 1.7 m up at its middle;
    optionally one stray return."""
    pts, _ = box_on_ground(20000, 2000, size=40.0, box=2.0, seed=3)
    if stray is not None:
        pts = np.concatenate([pts, [stray]])
    return pts


@pytest.mark.parametrize("stray", [(3000.0, 3000.0, -1.7), (3000.0, 5.0, -1.7)])
def test_a_stray_return_far_out_leaves_the_map_as_it_was(stray):
    origin = [0.0, 0.0, 1.7]
    options = MapOptions()
    clean = process_frame(Cloud.from_xyz(scan(), origin=origin), ScoreParams(), options)
    strayed = process_frame(Cloud.from_xyz(scan(stray), origin=origin), ScoreParams(), options)
    assert strayed.topdown.left_out == 1 and clean.topdown.left_out == 0
    assert strayed.topdown.score.shape == clean.topdown.score.shape
    np.testing.assert_array_equal(strayed.topdown.label, clean.topdown.label)


def test_the_command_writes_the_cloud_and_the_map_and_says_what_it_left_out(tmp_path):
    np.save(tmp_path / "scan.npy", scan((3000.0, 3000.0, -1.7)))
    r = tt3d("score", tmp_path / "scan.npy", "-o", tmp_path / "s.npz", "--map",
             tmp_path / "m.png", "--json")
    assert r.returncode == 0, r.stderr
    notes = [line for line in r.stderr.splitlines() if "leaves out" in line]
    assert len(notes) == 1 and "1 points beyond the bulk" in notes[0]
    rec = json.loads(r.stdout)
    assert rec["map"]["left_out"] == 1 and max(rec["map"]["shape"]) < 500
    assert (tmp_path / "s.npz").is_file() and (tmp_path / "m.png").is_file()
    # every point asked for: the map stretches to the stray
    r = tt3d("score", tmp_path / "scan.npy", "-o", tmp_path / "t.npz", "--map",
             tmp_path / "n.png", "--map-extent", "all", "--json")
    assert r.returncode == 0 and "leaves out" not in r.stderr
    assert max(json.loads(r.stdout)["map"]["shape"]) > 10 * max(rec["map"]["shape"])
    # and a cell too fine for it: one line naming what to change
    r = tt3d("score", tmp_path / "scan.npy", "-o", tmp_path / "u.npz", "--map",
             tmp_path / "o.png", "--map-extent", "all", "--cell", "0.2")
    assert r.returncode == 2 and "--map-extent" in r.stderr and r.stderr.count("\n") == 1
    assert not (tmp_path / "u.npz").exists()


def test_map_extent_in_metres_covers_that_much_around_the_sensor(tmp_path):
    np.save(tmp_path / "scan.npy", scan())
    r = tt3d("score", tmp_path / "scan.npy", "-o", tmp_path / "s.npz", "--map",
             tmp_path / "m.png", "--map-extent", "5", "--cell", "0.5", "--json")
    assert r.returncode == 0, r.stderr
    rows, cols = json.loads(r.stdout)["map"]["shape"]
    assert rows <= 21 and cols <= 21
    bad = tt3d("score", tmp_path / "scan.npy", "-o", tmp_path / "t.npz", "--map-extent", "-1")
    assert bad.returncode == 2 and "--map-extent" in bad.stderr


def test_map_extent_keeps_a_survey_across_a_lake():
    """A gap narrower than half the bulk's span (a lake in a survey tile) is not a stray's."""
    x = np.r_[np.linspace(0, 200, 2000), np.linspace(300, 500, 2000)]
    assert map_extent(x, np.zeros_like(x), None, (0.0, 0.0)).all()
    assert map_extent(np.r_[x, 5000.0], np.zeros(4001), None, (0.0, 0.0)).sum() == 4000
