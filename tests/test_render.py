"""tt3d sweep and tt3d view: pictures of the paper's figures, headless."""

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from tests.scenes import box_on_ground
from tt3d.cloud import Cloud
from tt3d.errors import ParameterError
from tt3d.maps import grid_of
from tt3d.render import sweep_taus, view
from tt3d.tools.figures import parse_scales

DEMO = Path(__file__).resolve().parents[1] / "data" / "camcube_container.pcd"


def test_sweep_taus_are_eq3_at_each_radius():
    from tests import bruteforce as bf

    pts, _ = box_on_ground(300, 100, seed=4)
    cloud = Cloud.from_xyz(pts, origin=[0.3, -0.2, 1.5])
    for c, r, tau in sweep_taus(cloud, [2, 4]):
        assert r == pytest.approx(2.0 ** c / np.sqrt(len(pts)))
        want = bf.ball_std(pts, bf.radius_normals(pts, r, cloud.origin), r)
        np.testing.assert_allclose(tau, want, rtol=0, atol=1e-9)


def test_view_draws_nearest_points_in_score_colours():
    pts, is_box = box_on_ground(800, 300, seed=5)
    cloud = Cloud.from_xyz(pts, origin=[0.0, -3.0, 1.5])
    score = is_box.astype(float)
    img = view(cloud, score, 0.5, "oblique", width=320, height=240)
    colours = {tuple(c) for c in img.reshape(-1, 3)}
    assert (180, 4, 38) in colours and (59, 76, 192) in colours  # obstacle and ground drawn
    assert img.shape == (240, 320, 3)


def test_parse_scales():
    assert parse_scales("1..12") == list(range(1, 13))
    for bad in ("x", "3..", "1..40", ""):
        with pytest.raises(ParameterError, match="scales must be"):
            parse_scales(bad)


def test_sweep_and_view_commands(tmp_path):
    from tests.cli import tt3d

    run = tt3d("sweep", DEMO, "--scales", "4..7", "-o", tmp_path / "s.png")
    assert run.returncode == 0, run.stderr
    with Image.open(tmp_path / "s.png") as im:
        assert im.size[0] > 300 and im.size[1] > 150  # 4 panels in a row, with titles
    run = tt3d("view", DEMO, "--view", "sensor", "-o", tmp_path / "v.png")
    assert run.returncode == 0, run.stderr
    with Image.open(tmp_path / "v.png") as im:
        assert im.size == (800, 600)
    bad = tt3d("view", DEMO, "--view", "top", "-o", tmp_path / "w.png")
    assert bad.returncode == 2 and "--view must be one of ['sensor', 'oblique']" in bad.stderr
    again = tt3d("sweep", DEMO, "--scales", "5", "-o", tmp_path / "s.png")
    assert again.returncode == 1 and "exists; use --force" in again.stderr


RED, BLUE, WHITE = (180, 4, 38), (59, 76, 192), (255, 255, 255)


def _walls(seed=0):
    """Ground ahead of a sensor 1 m up, a near wall (score 5) in front of a far wall
    (score 0): (points, scores, near-wall mask)."""
    rng = np.random.default_rng(seed)
    ground = np.c_[rng.uniform(1, 6, 3000), rng.uniform(-3, 3, 3000), np.zeros(3000)]
    near = np.c_[np.full(800, 2.0), rng.uniform(-0.5, 0.5, 800), rng.uniform(0, 1.0, 800)]
    far = np.c_[np.full(2000, 4.0), rng.uniform(-1.5, 1.5, 2000), rng.uniform(0, 2.0, 2000)]
    pts = np.r_[ground, near, far]
    score = np.r_[np.zeros(3000), np.full(800, 5.0), np.zeros(2000)]
    is_near = np.r_[np.zeros(3000, bool), np.ones(800, bool), np.zeros(2000, bool)]
    return pts, score, is_near


def test_zbuffer_draws_the_nearest_splat_of_every_pixel_exactly():
    from tt3d.render import zbuffer

    red, blue, green = np.array([RED, BLUE, (0, 200, 0)], np.uint8)
    u = np.array([2, 3, 0, 6])  # a far blue splat, a near red one overlapping it by a pixel
    v = np.array([1, 1, 4, 5])  # column, then a green one alone and one cut by the border
    depth = np.array([5.0, 2.0, 1.0, 3.0])
    colours = np.array([blue, red, green, green])
    want = np.full((6, 7, 3), 255, np.uint8)
    want[1:3, 2] = blue
    want[1:3, 3:5] = red  # the red splat covers the blue one's right column
    want[4:6, 0:2] = green
    want[5, 6] = green  # of that splat only the pixel inside the image
    for order in ([0, 1, 2, 3], [3, 2, 1, 0], [1, 3, 0, 2]):
        got = zbuffer(u[order], v[order], depth[order], colours[order], 7, 6)
        np.testing.assert_array_equal(got, want)


def test_view_of_a_scene_is_independent_of_point_order_and_near_walls_win():
    """The near wall (red) stands in front of a larger far wall and the ground (blue): a
    renderer that kept the farthest (or last) point would hide it."""
    pts, score, is_near = _walls()
    origin = np.array([0.0, 0.0, 1.0])
    up = np.array([0.0, 0.0, 1.0])

    def draw(order):
        c = Cloud.from_xyz(pts[order], origin=origin)
        return view(c, score[order], 1.0, "sensor", width=240, height=180, up=up)[:160]

    n = len(pts)
    forward = draw(np.arange(n))
    np.testing.assert_array_equal(forward, draw(np.arange(n)[::-1]))
    np.testing.assert_array_equal(forward, draw(np.random.default_rng(1).permutation(n)))
    red = (forward == RED).all(axis=-1)
    blue = (forward == BLUE).all(axis=-1)
    assert red.sum() > 1500 and blue.sum() > 1500
    rows, cols = np.nonzero(red)  # the near wall is in the middle, in front
    assert abs(cols.mean() - 120) < 10


def test_sweep_panels_are_black_where_the_ground_is_flat_and_coloured_where_rough():
    """A flat left half (tau 0 exactly) and a rough right half: panel pixels left of the
    seam are black or unknown grey, coloured pixels lie right of it (less two radii)."""
    from tt3d.render import sweep

    rng = np.random.default_rng(2)
    xy = rng.uniform(-2, 2, (4000, 2))
    z = np.where(xy[:, 0] > 0, 0.08 * rng.normal(size=4000), 0.0)
    cloud = Cloud.from_xyz(np.c_[xy, z], origin=[0.0, -4.0, 1.5])
    up = np.array([0.0, 0.0, 1.0])
    img = sweep(cloud, [3], cell=0.1, up=up)
    radius = 2.0 ** 3 / np.sqrt(4000)
    g = grid_of(cloud.xyz, cloud.valid, cloud.origin, 0.1, up)  # the panel's geometry
    k = max(1, min(6, 240 // max(g.rows, g.cols)))  # the sweep's upscale
    x0 = 10  # the first panel's left edge
    # normals see r around them, and tau the normals r around: flat points within 2 r of
    # the rough half get a tau; one cell more for where the seam falls in a cell
    seam_col = int(((np.array([-2 * radius, 0.0, 0.0]) - g.corner) @ g.frame.right) / 0.1)
    seam = x0 + (seam_col - 1) * k
    cols = g.cols
    coloured = (img[:, :, 0] != img[:, :, 1]) | (img[:, :, 1] != img[:, :, 2])
    ys, xs = np.nonzero(coloured)
    assert len(xs) > 1000 and xs.min() >= seam
    left = img[22:22 + cols * k, x0:seam]
    assert {tuple(p) for p in left.reshape(-1, 3)} <= {(0, 0, 0), (235, 235, 235)}
    assert (left == 0).all(axis=-1).mean() > 0.9  # the flat half is drawn, black


def _room(seed=7):
    """A depth camera's frame (camera axes: y down, z ahead) seeing a floor 1 m below it and
    a wall 2 m ahead that holds most of the points: the dominant plane is the wall."""
    rng = np.random.default_rng(seed)
    floor = np.c_[rng.uniform(-1.5, 1.5, 4000), np.full(4000, 1.0), rng.uniform(0.5, 2.0, 4000)]
    wall = np.c_[rng.uniform(-1.5, 1.5, 9000), rng.uniform(-1.5, 1.0, 9000), np.full(9000, 2.0)]
    box = np.c_[rng.uniform(-0.2, 0.2, 800), rng.uniform(0.5, 1.0, 800), np.full(800, 1.2)]
    return np.concatenate([floor, wall, box])


def test_the_sensor_view_of_a_scored_file_takes_the_scores_up_not_the_dominant_plane(
        tmp_path):
    """Issue 40, item 4: 'tt3d view --view sensor' was blank on the Azure frame: it fitted
    its own dominant plane (the wall) for up. A scored file's view takes the ground's up as
    the score finds it."""
    from tests.cli import tt3d

    np.save(tmp_path / "room.npy", _room())
    assert tt3d("score", tmp_path / "room.npy", "-o", tmp_path / "room.ply", "--no-map",
                "-q").returncode == 0
    def drawn(*up):
        out = tmp_path / f"v{len(up)}.png"
        r = tt3d("view", tmp_path / "room.ply", "--view", "sensor", "-o", out, *up)
        assert r.returncode == 0, r.stderr
        return int((np.asarray(Image.open(out))[:-20].min(axis=2) < 250).sum())

    # the wall's normal as up (what the dominant plane gave): the camera looks past the room
    default, wall = drawn(), drawn("--up", "0,0,1")
    assert default > 5 * wall and default > 5000


def test_an_obstacle_just_over_the_threshold_is_red_and_a_scored_files_labels_decide():
    """Issue 40, item 6: the ramp put the threshold at light grey, so obstacles just over it
    came out near-white although the caption said red."""
    from tt3d.colors import score_colors

    just_over, just_under = score_colors(np.array([1.02, 0.98]), 1.0)
    assert just_over[0] > just_over[2] + 80  # red-ish
    assert just_under[2] > just_under[0] + 20  # blue-ish
    by_label = score_colors(np.array([0.5, 3.0]), 1.0, np.array([True, False]))
    assert by_label[0][0] > by_label[0][2] and by_label[1][2] > by_label[1][0]
