"""ROS 1 and ROS 2 bags written by rosbags' own writers, read back by tt3d."""

import json

import numpy as np
import pytest

from tests.cli import tt3d
from tests.rosbags_util import cloud_msg, depth_msgs, write_bag
from tt3d import io
from tt3d.errors import InputError
from tt3d.io.options import ReadOptions


def _frames():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(4, 5, 4)).astype(np.float32)
    a[1, 2, :3] = np.nan
    return a, a + 1


@pytest.fixture(params=[1, 2])
def bag(request, tmp_path):
    a, b = _frames()
    z = np.full((6, 8), 2000, np.uint16)
    z[0, 0] = 0
    img, info = depth_msgs(z)
    path = tmp_path / ("rec.bag" if request.param == 1 else "rec2")
    write_bag(path, request.param, [("/lidar/points", cloud_msg(a)),
                                    ("/lidar/points", cloud_msg(b)),
                                    ("/cam/depth/image_raw", img),
                                    ("/cam/depth/camera_info", info)])
    return path


def test_point_cloud2_organized_and_indexed(bag):
    a, b = _frames()
    c = io.load(bag)  # the first point-cloud topic, first message
    assert c.shape == (4, 5) and int((~c.valid).sum()) == 1
    np.testing.assert_array_equal(c.xyz[c.valid], a[..., :3].astype(float)[c.valid])
    np.testing.assert_array_equal(c.fields["intensity"], a[..., 3])
    second = io.load(f"{bag}:/lidar/points", opts=ReadOptions(index=1))
    np.testing.assert_array_equal(second.fields["intensity"], b[..., 3])
    with pytest.raises(InputError, match="has no message 5"):
        io.load(bag, opts=ReadOptions(index=5))
    with pytest.raises(InputError, match="no topic '/nope'"):
        io.load(f"{bag}:/nope")


def test_depth_image_with_camera_info(bag):
    c = io.load(f"{bag}:/cam/depth/image_raw")
    assert c.shape == (6, 8) and not c.valid[0, 0] and int(c.valid.sum()) == 47
    np.testing.assert_allclose(c.xyz[1, 1], [(1 - 3.5) * 0.2, (1 - 2.5) * 0.2, 2.0])
    assert c.meta["camera"]["depth"] == "z"


def test_info_lists_topics_and_score_works(bag, tmp_path):
    run = tt3d("info", bag, "--json")
    assert run.returncode == 0, run.stderr
    rec = json.loads(run.stdout)
    assert {t["topic"]: t["messages"] for t in rec["topics"]} == {
        "/cam/depth/camera_info": 1, "/cam/depth/image_raw": 1, "/lidar/points": 2}
    out = tmp_path / "s.npz"
    run = tt3d("score", bag, "--topic", "/lidar/points", "--index", "1", "--method", "slope",
               "--radii", "1,10", "-o", out, "--no-map", "--json")
    assert run.returncode == 0, run.stderr
    assert json.loads(run.stdout)["topic"] == "/lidar/points"
    with np.load(out) as z:
        assert z["tt3d_score"].shape == (4, 5)


def test_score_bag_topic_default_output_name(tmp_path):
    a, _ = _frames()
    bag = write_bag(tmp_path / "run.bag", 1, [("/lidar/points", cloud_msg(a))])
    run = tt3d("score", f"{bag}:/lidar/points", "--method", "slope", "--radii", "1,10",
               "--no-map", "--json")
    assert run.returncode == 0, run.stderr
    rec = json.loads(run.stdout)
    assert rec["format"] == "rosbag" and rec["outputs"] == [str(tmp_path /
                                                               "run_lidar_points.tt3d.ply")]


def test_not_a_bag(tmp_path):
    (tmp_path / "junk.bag").write_bytes(b"nothing here")
    with pytest.raises(InputError, match="not a readable ROS bag"):
        io.load(tmp_path / "junk.bag")
