"""Scored bags (issue 23): ``tt3d batch BAG:TOPIC -o scored.bag`` (ROS 1) or ``-o scored
--bag-storage mcap|sqlite3`` (ROS 2), read back with rosbags: every PointCloud2 equals the
frame's NPZ field by field, every OccupancyGrid the frame's map; the bag is complete or not
there; bad requests are refused before any work."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

rosbags = pytest.importorskip("rosbags")

from rosbags.highlevel import AnyReader  # noqa: E402

from tests.cli import tt3d  # noqa: E402
from tests.rosbags_util import T, cloud_msg, depth_msgs, write_bag  # noqa: E402
from tests.test_freespace import _lidar_with_a_wall  # noqa: E402
from tt3d.batch import bagout  # noqa: E402
from tt3d.batch.runner import BatchConfig, run_batch  # noqa: E402

PARTS = ("tt3d_overhead", "tt3d_slope_deg", "tt3d_step_m", "tt3d_support_m")


def _stamped(msg, sec):
    head = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=sec,
                                                                         nanosec=250),
                                    frame_id="os_sensor")
    return dataclasses.replace(msg, header=head)


def _scan_messages(frames=3):
    cloud, _ = _lidar_with_a_wall()
    xyz = cloud.xyz - cloud.origin
    n = len(xyz) // 40 * 40
    xyzi = np.c_[xyz[:n], np.arange(n) % 7].astype(np.float32).reshape(40, -1, 4)
    xyzi[3, 5, :3] = np.nan  # an invalid point keeps its place
    msgs = [("/points", _stamped(cloud_msg(xyzi + np.float32([0.02 * k, 0, 0, 0])), 10 + k))
            for k in range(frames)]
    msgs.insert(1, ("/chatter", T["std_msgs/msg/String"](data="hello")))
    return msgs


@pytest.fixture(scope="module")
def recordings(tmp_path_factory):
    """ROS version -> a recorded bag of three scans and a chatter message."""
    folder = tmp_path_factory.mktemp("rec")
    return {1: write_bag(folder / "run.bag", 1, _scan_messages()),
            2: write_bag(folder / "run", 2, _scan_messages())}


def _read(bag):
    """{topic: [(bag timestamp, message, raw bytes)]} of a bag."""
    out = {}
    with AnyReader([Path(bag)]) as r:
        for c, t, raw in r.messages():
            out.setdefault(c.topic, []).append((t, r.deserialize(raw, c.msgtype), bytes(raw)))
    return out


def _table(msg):
    """The points of a PointCloud2 as {field: (height * width,) array}."""
    codes = {1: "i1", 7: "f4"}
    order = ">" if msg.is_bigendian else "<"
    dtype = np.dtype({"names": [f.name for f in msg.fields],
                      "formats": [order + codes[f.datatype] for f in msg.fields],
                      "offsets": [f.offset for f in msg.fields], "itemsize": msg.point_step})
    data = np.asarray(msg.data, np.uint8).reshape(msg.height, msg.row_step)
    rows = np.ascontiguousarray(data[:, : msg.width * msg.point_step])
    table = np.frombuffer(rows.tobytes(), dtype).reshape(-1)
    return {f.name: table[f.name] for f in msg.fields}


def _nan_equal(a, b):
    np.testing.assert_array_equal(np.asarray(a, np.float64), np.asarray(b, np.float64))


@pytest.mark.parametrize("version, storage", [(1, None), (2, "mcap"), (2, "sqlite3")])
def test_a_scored_bag_equals_the_frames_own_outputs(recordings, version, storage, tmp_path):
    bag = recordings[version]
    out = tmp_path / ("scored.bag" if storage is None else "scored")
    extra = [] if storage is None else ["--bag-storage", storage]
    r = tt3d("batch", f"{bag}:/points", "-o", out, *extra, "--copy-topics", "--per-frame",
             tmp_path / "frames", "--per-frame-format", "npz", "--map-format", "npz",
             "--cell", "0.25", "-q")
    assert r.returncode == 0, r.stderr
    assert (tmp_path / f"{out.name}.tt3d.h5").is_file()  # the run's results, for --resume
    got, given = _read(out), _read(bag)
    assert sorted(got) == ["/chatter", "/points/tt3d", "/points/tt3d/grid"]
    assert [raw for _, _, raw in got["/chatter"]] == [raw for _, _, raw in given["/chatter"]]
    clouds, grids = got["/points/tt3d"], got["/points/tt3d/grid"]
    assert len(clouds) == len(grids) == len(given["/points"]) == 3
    stem = Path(bag).stem if version == 1 else Path(bag).name
    for k, ((t, msg, _), (t_in, msg_in, _)) in enumerate(zip(clouds, given["/points"])):
        assert t == t_in and grids[k][0] == t_in
        assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (10 + k, 250)
        assert msg.header.frame_id == "os_sensor" and (msg.height, msg.width) == (
            msg_in.height, msg_in.width)
        fields = _table(msg)
        assert list(fields) == ["x", "y", "z", "intensity", "tt3d_score", *PARTS,
                                "tt3d_label"]
        with np.load(tmp_path / "frames" / f"{stem}_points_{k:06d}.tt3d.npz") as z:
            xyz = z["xyz"].reshape(-1, 3)
            for axis in range(3):
                _nan_equal(fields["xyz"[axis]], xyz[:, axis])
            _nan_equal(fields["intensity"], z["intensity"].reshape(-1))
            for name in ("tt3d_score", *PARTS):
                _nan_equal(fields[name], z[name].reshape(-1).astype(np.float32))
            np.testing.assert_array_equal(fields["tt3d_label"], z["tt3d_label"].reshape(-1))
        grid = grids[k][1]
        with np.load(tmp_path / "frames" / f"{stem}_points_{k:06d}.tt3d.map.npz") as m:
            label = m["label"]
            rows, cols = label.shape
            assert (grid.info.height, grid.info.width) == (rows, cols)
            assert grid.info.resolution == pytest.approx(float(m["cell_m"]))
            want = np.where(label == 1, 100, np.where(label == 0, 0, -1))[::-1]
            np.testing.assert_array_equal(np.asarray(grid.data).reshape(rows, cols), want)
            assert (m["known_by"] == 2).any()  # free space by ray is in the grid too
            _check_origin(grid, m)


def _rotation(x, y, z, w):
    """The (3, 3) rotation of a unit quaternion (x, y, z, w)."""
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def _check_origin(grid, m):
    """Cell (i, j) of the grid, at origin + R ((i + 0.5) res, (j + 0.5) res, 0), is the
    map's cell (rows - 1 - j, i), up to a shift along up (the grid sits at the ground)."""
    q = grid.info.origin.orientation
    rot = _rotation(q.x, q.y, q.z, q.w)
    p = grid.info.origin.position
    origin, res = np.array([p.x, p.y, p.z]), grid.info.resolution
    rows, cols = m["label"].shape
    cell, corner = float(m["cell_m"]), m["corner"]
    right, row_axis = m["col_axis"], m["row_axis"]
    up = rot[:, 2]  # the grid lies at the ground's height, the map's corner at the lowest
    for i, j in ((0, 0), (cols - 1, 0), (3, rows - 2)):  # point's: the same cells, along up
        at = origin + rot @ np.array([(i + 0.5) * res, (j + 0.5) * res, 0.0])
        want = corner + (i + 0.5) * cell * right + (rows - 1 - j + 0.5) * cell * row_axis
        off = at - want
        np.testing.assert_allclose(off - (off @ up) * up, 0.0, atol=1e-6)


@pytest.mark.parametrize("version", [1, 2])
def test_a_ros1_bag_scores_into_a_ros2_bag_and_back(recordings, version, tmp_path):
    bag = recordings[version]
    out = tmp_path / ("x.bag" if version == 2 else "x")
    extra = [] if version == 2 else ["--bag-storage", "mcap"]
    r = tt3d("batch", f"{bag}:/points", "-o", out, *extra, "-q")
    assert r.returncode == 0, r.stderr
    got = _read(out)
    assert sorted(got) == ["/points/tt3d", "/points/tt3d/grid"]  # no --copy-topics
    assert [m.header.stamp.sec for _, m, _ in got["/points/tt3d"]] == [10, 11, 12]


def test_a_depth_image_bag_gives_its_points(tmp_path):
    z = np.full((6, 8), 2000, np.uint16)
    z[0, 0] = 0
    img, info = depth_msgs(z)
    bag = write_bag(tmp_path / "cam.bag", 1, [("/cam/depth/image_raw", img),
                                              ("/cam/depth/camera_info", info)])
    r = tt3d("batch", f"{bag}:/cam/depth/image_raw", "-o", tmp_path / "s.bag", "--per-frame",
             tmp_path / "f", "--per-frame-format", "npz", "-q")
    assert r.returncode == 0, r.stderr
    (_, msg, _), = _read(tmp_path / "s.bag")["/cam/depth/image_raw/tt3d"]
    assert (msg.height, msg.width) == (6, 8)
    fields = _table(msg)
    with np.load(tmp_path / "f" / "cam_cam_depth_image_raw_000000.tt3d.npz") as f:
        xyz = f["xyz"].reshape(-1, 3)
        for axis in range(3):
            _nan_equal(fields["xyz"[axis]], xyz[:, axis].astype(np.float32))
        np.testing.assert_array_equal(fields["tt3d_label"], f["tt3d_label"].reshape(-1))
    assert np.isnan(fields["x"][0]) and fields["tt3d_label"][0] == -1


def test_a_failed_frame_is_sent_unscored(tmp_path):
    msgs = _scan_messages(2)
    bad = msgs[2][1]
    msgs[2] = ("/points", dataclasses.replace(bad, data=bad.data[:100]))  # truncated
    bag = write_bag(tmp_path / "b.bag", 1, msgs)
    r = tt3d("batch", f"{bag}:/points", "-o", tmp_path / "s.bag", "-q")
    assert r.returncode == 1  # a frame failed, and is in the results file
    clouds = _read(tmp_path / "s.bag")["/points/tt3d"]
    # the truncated message has no points to send: only the good frame is there, said
    assert len(clouds) == 1 and "1 failed frames not sent (no points)" in r.stderr


@pytest.mark.parametrize("args, words", [
    (["-o", "{t}/x.h5", "--bag-storage", "mcap"], "--bag-storage makes a ROS 2 bag folder"),
    (["-o", "{t}/x", "--bag-storage", "zip"], "--bag-storage must be one of"),
    (["-o", "{t}/x.h5", "--copy-topics"], "--copy-topics copies bag topics"),
    (["-o", "{t}/x", "--bag-storage", "mcap", "--copy-topics"], "is a ROS 1 bag"),
])
def test_bad_requests_are_refused_before_any_work(tmp_path, args, words):
    bag = write_bag(tmp_path / "in.bag", 1, _scan_messages(1))
    r = tt3d("batch", f"{bag}:/points", *[a.format(t=tmp_path) for a in args])
    assert r.returncode == 2 and words in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.bag"]


def test_a_bag_of_files_is_refused(tmp_path):
    np.save(tmp_path / "f.npy", np.random.default_rng(0).random((50, 3)))
    r = tt3d("batch", tmp_path / "f.npy", "-o", tmp_path / "s.bag")
    assert r.returncode == 2 and "a scored bag needs bag inputs" in r.stderr
    assert not (tmp_path / "s.bag").exists() and not (tmp_path / "s.bag.tt3d.h5").exists()


def test_nothing_is_replaced_without_force_and_no_folder_that_is_not_a_bag(tmp_path):
    bag = write_bag(tmp_path / "in.bag", 1, _scan_messages(1))
    (tmp_path / "s.bag").write_text("mine")
    r = tt3d("batch", f"{bag}:/points", "-o", tmp_path / "s.bag", "-q")
    assert r.returncode == 1 and "s.bag: exists; use --force" in r.stderr
    assert (tmp_path / "s.bag").read_text() == "mine"
    notes = tmp_path / "notes"
    notes.mkdir()
    (notes / "metadata.yaml").write_text("x")
    (notes / "thesis.tex").write_text("keep")
    r = tt3d("batch", f"{bag}:/points", "-o", notes, "--bag-storage", "mcap", "--force", "-q")
    assert r.returncode == 1 and "is not a ROS 2 bag folder" in r.stderr
    assert (notes / "thesis.tex").read_text() == "keep"
    r = tt3d("batch", f"{bag}:/points", "-o", tmp_path / "s.bag", "--force", "-q")
    assert r.returncode == 0, r.stderr
    assert len(_read(tmp_path / "s.bag")["/points/tt3d"]) == 1


def test_the_bag_is_complete_or_not_there_and_resume_finishes_it(tmp_path, monkeypatch):
    bag = write_bag(tmp_path / "in.bag", 1, _scan_messages(3))
    calls = []
    real = bagout.scored_cloud

    def dies(*a, **k):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt  # as a Ctrl-C in the middle of the bag
        return real(*a, **k)

    monkeypatch.setattr(bagout, "scored_cloud", dies)
    cfg = BatchConfig(inputs=(f"{bag}:/points",), output=tmp_path / "s.bag", workers=1)
    with pytest.raises(KeyboardInterrupt):
        run_batch(cfg)
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "in.bag", "s.bag.tt3d.frames.csv", "s.bag.tt3d.frames.png", "s.bag.tt3d.h5"]
    monkeypatch.setattr(bagout, "scored_cloud", real)
    rec = run_batch(dataclasses.replace(cfg, resume=True))
    assert rec["skipped"] == 3 and rec["bag"]["messages"]["/points/tt3d"] == 3
    assert len(_read(tmp_path / "s.bag")["/points/tt3d"]) == 3


def test_quaternion_round_trips():
    rng = np.random.default_rng(1)
    for _ in range(50):
        q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        q *= np.sign(np.linalg.det(q))
        back = _rotation(*bagout.quaternion(q))
        np.testing.assert_allclose(back, q, atol=1e-12)


def test_an_output_folder_holding_an_input_is_refused_even_with_force(tmp_path):
    """``-o in2 --bag-storage mcap --force`` where the input is ``in2/in2.mcap``: the ROS 2
    output folder would replace the input bag's own folder (red team, round 4: the input
    was replaced, exit 0). Refused before any work; the input byte-identical."""
    bag = write_bag(tmp_path / "in2", 2, _scan_messages(1))
    storage = next(p for p in bag.iterdir() if p.suffix in (".mcap", ".db3"))
    before = storage.read_bytes()
    r = tt3d("batch", f"{storage}:/points", "-o", bag, "--bag-storage", "mcap", "--force",
             "-q")
    assert r.returncode == 1 and "holds the input" in r.stderr and r.stderr.count("\n") == 1
    assert storage.read_bytes() == before and sorted(p.name for p in bag.iterdir()) == sorted(
        ["metadata.yaml", storage.name])


def test_a_copied_topic_never_collides_with_a_written_one(tmp_path):
    """--copy-topics on a bag that holds an earlier run's /points/tt3d: the old messages are
    not copied (one note), so the output's /points/tt3d holds this run's only."""
    msgs = _scan_messages(3)
    old = [(t, m) for t, m in msgs if t == "/points"]
    bag = write_bag(tmp_path / "scored_before.bag", 1,
                    msgs + [("/points/tt3d", m) for _, m in old])  # an earlier run's
    again = tmp_path / "again.bag"
    r = tt3d("batch", f"{bag}:/points", "-o", again, "--copy-topics")
    assert r.returncode == 0, r.stderr
    assert sum("not copied" in line for line in r.stderr.splitlines()) == 1
    got = _read(again)
    assert len(got["/points/tt3d"]) == len(got["/points/tt3d/grid"]) == 3
    assert all("tt3d_score" in [f.name for f in m.fields] for _, m, _ in got["/points/tt3d"])
    assert [raw for _, _, raw in got["/chatter"]] == [raw for _, _, raw in _read(bag)["/chatter"]]


def test_an_empty_topic_names_the_bag_and_the_topic(tmp_path):
    """Red team, round 4: an empty topic said 'no frames: give files, folders, ...' without
    naming the bag or the topic."""
    from rosbags.rosbag1 import Writer

    from tests.rosbags_util import TS

    bag = tmp_path / "empty.bag"
    with Writer(bag) as w:
        w.add_connection("/points", TS.types["sensor_msgs/msg/PointCloud2"].__msgtype__,
                         typestore=TS)
        chat = w.add_connection("/chatter", "std_msgs/msg/String", typestore=TS)
        w.write(chat, 1000, TS.serialize_ros1(T["std_msgs/msg/String"](data="hi"),
                                              "std_msgs/msg/String"))
    r = tt3d("batch", f"{bag}:/points", "-o", tmp_path / "r.h5", "-q")
    assert r.returncode == 1 and "empty.bag: topic /points holds no messages" in r.stderr
    assert not (tmp_path / "r.h5").exists()


def test_the_occupancy_grid_sits_at_the_ground_not_under_a_stray_return():
    """Issue 40, item 5: one KITTI return 11.56 m under the sensor put the grid's origin at
    the lowest point, about 10 m under the road. It sits at the ground now."""
    from tests.scenes import box_on_ground
    from tt3d.batch.bagout import _typestore, occupancy_grid
    from tt3d.cloud import Cloud
    from tt3d.frame import process_frame
    from tt3d.params import MapOptions, ScoreParams

    pts, _ = box_on_ground(8000, 800, size=20.0, box=1.0, seed=5)
    pts = np.concatenate([pts - [0.0, 0.0, 1.7], [[3.0, 2.0, -11.56]]])  # ground at -1.7
    topdown = process_frame(Cloud.from_xyz(pts), ScoreParams(up=(0.0, 0.0, 1.0)),
                            MapOptions(cell=0.5)).topdown
    assert topdown.corner[2] == pytest.approx(-11.56, abs=1e-6)
    ts = _typestore(False)
    head = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=1, nanosec=0),
                                    frame_id="velo")
    grid = occupancy_grid(ts.types, head, topdown, False)
    assert grid.info.origin.position.z == pytest.approx(-1.7, abs=0.05)
