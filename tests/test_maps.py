"""Top-down maps: orientation, cell values, unknown cells, sidecar geometry."""

import json

import numpy as np
import pytest

from tt3d.errors import ParameterError
from tt3d.io.mapfiles import write_map
from tt3d.maps import fit_ground_up, parse_up, top_down_map


def _ground(n=4000, seed=0):
    rng = np.random.default_rng(seed)
    # world: x forward 1..6 m, y left -2..2 m, z up; sensor 1 m above the ground at x = 0
    pts = np.c_[rng.uniform(1, 6, n), rng.uniform(-2, 2, n), 0.005 * rng.normal(size=n)]
    return pts, np.array([0.0, 0.0, 1.0])


def test_fitted_up_points_to_the_sensor_side():
    pts, origin = _ground()
    up = fit_ground_up(pts, origin)
    assert up @ [0, 0, 1] > 0.999
    assert fit_ground_up(pts, -origin) @ [0, 0, 1] < -0.999


def test_orientation_row0_is_ahead_col0_is_left():
    pts, origin = _ground()
    score = np.zeros(len(pts))
    far_left = np.argmax(pts[:, 0] - pts[:, 1] * 0)  # the farthest point ahead
    score[far_left] = 5.0
    m = top_down_map(pts, score, np.ones(len(pts), bool), origin, 1.0, cell=0.25)
    r, c = np.argwhere(m.label == 1)[0]
    assert r == 0  # farthest ahead is the top row
    left = np.argmax(pts[:, 1])  # largest y = leftmost
    score2 = np.zeros(len(pts))
    score2[left] = 5.0
    m2 = top_down_map(pts, score2, np.ones(len(pts), bool), origin, 1.0, cell=0.25)
    assert np.argwhere(m2.label == 1)[0][1] == 0


def test_cells_hold_max_scores_and_empty_cells_are_unknown():
    pts, origin = _ground()
    pts = pts[(pts[:, 0] < 3) | (pts[:, 0] > 4)]  # a gap with no points
    rng = np.random.default_rng(1)
    score = rng.uniform(0, 1, len(pts))
    score[::50] = np.nan  # unscored points do not make a cell known
    valid = np.ones(len(pts), bool)
    m = top_down_map(pts, score, valid, origin, 0.5, cell=0.2, up=np.array([0, 0, 1.0]))
    side = m.sidecar()
    corner, col, row = (np.array(side[k]) for k in ("corner", "col_axis", "row_axis"))
    rel = pts - corner
    c = np.floor(rel @ col / m.cell).astype(int)
    r = np.floor(rel @ row / m.cell).astype(int)
    want = np.full(m.score.shape, -np.inf)
    ok = np.isfinite(score)
    np.maximum.at(want, (r[ok], c[ok]), score[ok])
    want[np.isinf(want)] = np.nan
    np.testing.assert_array_equal(m.score, want)
    assert (m.label[np.isnan(m.score)] == -1).all()
    gap_row = r[pts[:, 0] > 4].max() + 2  # rows grow toward the sensor; x in 3..4 is empty
    assert r[pts[:, 0] < 3].min() > gap_row
    assert (m.label[gap_row] == -1).all()
    assert set(np.unique(m.label)) == {-1, 0, 1}


def test_parse_up_and_bad_values():
    assert parse_up("-y").tolist() == [0, -1, 0]
    np.testing.assert_allclose(parse_up("0,0,2"), [0, 0, 1])
    for bad in ("w", "1,2", "0,0,0", "a,b,c"):
        with pytest.raises(ParameterError, match="up must be"):
            parse_up(bad)


def test_too_many_cells_is_refused():
    pts, origin = _ground()
    with pytest.raises(ParameterError, match="use a larger cell"):
        top_down_map(pts * 1000, np.zeros(len(pts)), np.ones(len(pts), bool), origin * 1000,
                     1.0, cell=0.05)


def test_map_files_png_npy_json(tmp_path):
    from PIL import Image

    pts, origin = _ground()
    score = (pts[:, 1] > 1.5).astype(float)
    m = top_down_map(pts, score, np.ones(len(pts), bool), origin, 0.5, cell=0.1)
    paths = write_map(tmp_path / "m.png", m)
    assert [p.name for p in paths] == ["m.png", "m.npy", "m.json"]
    grid = np.load(tmp_path / "m.npy")
    np.testing.assert_array_equal(grid, m.score.astype(np.float32))
    side = json.loads((tmp_path / "m.json").read_text())
    assert side["shape"] == list(grid.shape) and side["cell_m"] == 0.1
    img = np.asarray(Image.open(tmp_path / "m.png").convert("RGB"))
    rows, cols = grid.shape
    assert max(rows, cols) <= 80
    k = 8  # a map up to 80 cells wide is drawn with 8 x 8 pixels a cell (docs/formats.md)
    colour = {1: (180, 4, 38), 0: (59, 76, 192), -1: (235, 235, 235)}
    # label from the grid file itself: obstacle where the max score > the threshold
    label = np.where(np.isnan(grid), -1, (grid > 0.5).astype(int))
    want = np.array([colour[v] for v in label.ravel()], np.uint8).reshape(rows, cols, 3)
    np.testing.assert_array_equal(img[: rows * k, : cols * k],
                                  np.kron(want, np.ones((k, k, 1), np.uint8)))
    # the obstacle strip (y > 1.5 m: the left of a sensor looking along +x) is on the left
    strip = label[:, : cols // 10]
    assert (strip[strip >= 0] == 1).all() and (strip >= 0).mean() > 0.5
    assert (label[:, cols // 2:] == 1).sum() == 0
