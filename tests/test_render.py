"""tt3d sweep and tt3d view: pictures of the paper's figures, headless."""

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from tests.scenes import box_on_ground
from tt3d.cloud import Cloud
from tt3d.errors import ParameterError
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
