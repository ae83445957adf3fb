"""tt3d simulate (scene files) and tt3d eval (metrics against truth)."""

import json
from pathlib import Path

import numpy as np
import pytest

from tt3d import io
from tt3d.errors import ParameterError
from tt3d.evaluate import (
    LIDAR_BINS,
    RANGE_BINS,
    classification,
    evaluate,
    range_bins,
    roc_auc,
    shadow_edges,
)
from tt3d.sim import (
    BORDER,
    CONTAINER,
    DITCH,
    GROUND,
    IGNORE,
    POLE,
    ROCK,
    STEP,
    Robot,
    Scene,
    load_spec,
    simulate,
    spec_from_dict,
)

SCENES = Path(__file__).resolve().parents[1] / "data" / "scenes"


def test_metrics_against_hand_counts():
    pred = np.array([1, 1, 0, 0, 1, 0], bool)
    truth = np.array([1, 0, 1, 0, 1, 0], bool)
    m = classification(pred, truth)
    assert (m["tp"], m["fp"], m["fn"]) == (2, 1, 1)
    assert m["precision"] == pytest.approx(2 / 3) and m["recall"] == pytest.approx(2 / 3)
    assert m["f1"] == pytest.approx(2 / 3) and m["iou"] == pytest.approx(0.5)
    rng = np.random.default_rng(0)
    s, y = rng.normal(size=200), rng.uniform(size=200) > 0.6
    pairs = [(a > b) + 0.5 * (a == b) for a in s[y] for b in s[~y]]  # the definition
    assert roc_auc(s, y) == pytest.approx(np.mean(pairs))
    assert roc_auc(s, np.zeros(200, bool)) is None


def test_evaluate_bins_and_failure_rates():
    d = np.tile(np.linspace(1, 7, 12), (6, 1))
    d[:, 6:] += 1.0  # a depth step between columns 5 and 6
    truth = np.zeros((6, 12), int)
    truth[2, 3] = 1
    label = np.zeros((6, 12), np.int8)
    label[:, 6] = 1  # obstacles claimed right behind the step
    label[0, 11] = 1  # one far false obstacle
    label[2, 3] = 1
    r = evaluate(label.astype(float), label, truth, d, bins=RANGE_BINS)
    assert r["tp"] == 1 and r["fp"] == 7
    assert r["false_obstacles_shadow_edges"]["points"] == (shadow_edges(d) & (truth == 0)).sum()
    assert r["false_obstacles_beyond_6m"]["rate"] == pytest.approx(
        label[(d > 6) & (truth == 0)].mean())
    assert sum(b["points"] for b in r["by_range"].values()) == (d < 7.5).sum()
    assert range_bins(d) == LIDAR_BINS and range_bins(d * 0.9) == RANGE_BINS


def test_scene_files_make_their_obstacles():
    spec = load_spec(SCENES / "ditch_curb_poles.yaml")
    f = simulate(spec.scene, spec.camera, spec.seed, spec.noise, spec.artefacts, spec.robot)
    for kind in (DITCH, STEP, POLE):
        assert (f.kind == kind).sum() > 100
    for kind in (DITCH, POLE):  # 0.4 m deep, 1.2-1.5 m tall: obstacles for the robot
        assert (f.label == kind).sum() > 100
    # the curb is 0.15 m high, under the step limit of 0.2 m: rough ground, not an obstacle
    assert not (f.label == STEP).any() and (f.label[f.kind == STEP] == GROUND).mean() > 0.9
    assert f.amplitude is not None and f.mixed.any()
    with pytest.raises(ParameterError, match=r"unknown scene key\(s\) \['rockz'\]"):
        spec_from_dict({"rockz": []})
    with pytest.raises(ParameterError, match="unknown camera key"):
        spec_from_dict({"camera": {"fov": 40}})


def test_simulate_score_eval_end_to_end(tmp_path):
    from tests.cli import tt3d as cli

    def tt3d(*args):
        return cli(*args, cwd=tmp_path, check=True)

    rec = json.loads(tt3d("simulate", SCENES / "container_rocks.yaml", "-o", tmp_path,
                          "--json").stdout)
    assert rec["labels"]["box"] > 1000 and len(rec["outputs"]) == 4
    frame = io.load(tmp_path / "container_rocks.npz")  # the camera file is found beside it
    assert frame.shape == (204, 204) and frame.meta["camera"]["depth"] == "radial"
    tt3d("score", "container_rocks.npz", "-o", "s.npz", "--no-map", "-q")
    m = json.loads(tt3d("eval", "s.npz", "container_rocks.npz", "--json").stdout)
    assert m["obstacles"] > 5000 and 0 < m["f1"] < 1 and 0.5 < m["roc_auc"] < 1
    assert set(m["by_range"]) == {"0-2 m", "2-4 m", "4-6 m", "6-7.5 m"}
    again = cli("simulate", SCENES / "container_rocks.yaml", "-o", tmp_path)
    assert again.returncode == 1 and "exists; use --force" in again.stderr


def _rock_scene(radii):
    """Rocks of the given radii (heights) in a row on flat ground, no container."""
    rocks = tuple((2.0 + 0.9 * k, 0.0, r) for k, r in enumerate(radii))
    return Scene(undulation=0.0, roughness=0.0, container_size=None, rocks=rocks)


def test_the_truth_follows_the_robots_step_limit():
    """A rock is an obstacle where it stands higher than the robot's step limit; lower
    rocks are ground the robot drives over (annotators of real scans switch there too)."""
    scene = _rock_scene((0.12, 0.18, 0.26, 0.35))
    default = simulate(scene, seed=1, noise=False)
    rock_px = default.kind == ROCK
    assert rock_px.sum() > 300
    x = _hits_x(default)
    for k, r in enumerate((0.12, 0.18, 0.26, 0.35)):
        on = rock_px & (np.abs(x - (2.0 + 0.9 * k)) < 0.45)
        assert on.sum() > 20
        want = ROCK if r > Robot().step_limit else GROUND
        assert (default.label[on] == want).mean() > 0.95, r
    low = simulate(scene, seed=1, noise=False, robot=Robot(step_limit=0.1))
    assert (low.label[rock_px] == ROCK).mean() > 0.95  # every rock is taller than 0.1 m


def _hits_x(f):
    """World x of each pixel's hit (the default camera)."""
    rot, t = f.camera.camera_to_world()
    return (f.xyz @ rot.T + t)[..., 0]


def test_the_ground_beside_an_obstacles_foot_is_ignored_and_eval_leaves_it_out():
    scene = Scene(undulation=0.0, roughness=0.0, rocks=())
    f = simulate(scene, seed=0, noise=False)
    ignore = f.label == IGNORE
    assert ignore.sum() > 20 and (f.kind[ignore] == GROUND).all()
    rot, t = f.camera.camera_to_world()
    world = f.xyz @ rot.T + t
    from tt3d.sim import _box_footprint
    away = _box_footprint(*scene.container_center, *scene.container_size,
                          scene.container_yaw_deg)(world[..., 0], world[..., 1])
    assert (away[ignore] <= BORDER + 1e-6).all()
    assert (f.label[(f.kind == GROUND) & (away > BORDER + 0.01)] == GROUND).all()
    assert (f.label[f.kind == CONTAINER] == CONTAINER).mean() > 0.99
    score = np.where(ignore, 5.0, 0.0)  # obstacle claimed on every ignored pixel only
    r = evaluate(score, (score > 1).astype(np.int8), f.label.astype(np.int64),
                 np.nan_to_num(f.distance, nan=-1.0))
    assert r["fp"] == 0 and r["points"] == int((f.label >= 0).sum())


def test_scene_files_take_a_robot():
    spec = spec_from_dict({"robot": {"step_limit": 0.3, "slope_limit": 25}})
    assert spec.robot == Robot(0.3, 25.0)
    assert spec_from_dict({}).robot == Robot()
    for bad in ({"step": 0.3}, {"step_limit": -1}, {"step_limit": "high"}):
        with pytest.raises(ParameterError, match="robot"):
            spec_from_dict({"robot": bad})


def test_a_class_map_sends_ids_to_traversable_obstacle_or_left_out():
    from tt3d.evaluate import ClassMap

    cm = ClassMap.from_dict({"name": "x", "classes": {0: ["void", "ignore"],
                                                      40: ["road", "traversable"],
                                                      10: ["car", "obstacle"]}})
    np.testing.assert_array_equal(cm.truth(np.array([0, 40, 10, 99, 10])), [-1, 0, 1, -1, 1])
    for bad in ({"classes": {1: ["a", "wall"]}}, {"classes": {"1": ["a", "obstacle"]}},
                {"classes": [1, 2]}, {}):
        with pytest.raises(ParameterError, match="class"):
            ClassMap.from_dict(bad)


def test_the_shipped_class_files_load():
    from tt3d.tools.evaluate import load_classes, shipped_classes

    assert shipped_classes() == ["rellis3d", "semantickitti"]
    rellis, kitti = load_classes("rellis3d"), load_classes("semantickitti")
    assert rellis.classes[3] == ("grass", "traversable") and rellis.classes[19][1] == "obstacle"
    assert kitti.classes[40] == ("road", "traversable") and kitti.classes[10][1] == "obstacle"


def test_eval_takes_a_label_file_and_classes(tmp_path):
    """A lidar-like cloud with a SemanticKITTI .label file: --classes maps its ids; unscored
    points count as not obstacle; the range bins are a lidar's; by class."""
    from tests.cli import tt3d
    from tests.scenes import box_on_ground

    pts, is_box = box_on_ground(3000, 600, size=30.0, box=3.0, seed=2)
    np.save(tmp_path / "scan.npy", pts)
    ids = np.where(is_box, 10, 40).astype("<u4") | (7 << 16)  # instance ids above 16 bits
    ids[:50] = 0  # unlabeled: left out
    ids.tofile(tmp_path / "scan.label")
    tt3d("score", tmp_path / "scan.npy", "-o", tmp_path / "s.npz", "--no-map", "-q",
         check=True)
    r = tt3d("eval", tmp_path / "s.npz", tmp_path / "scan.label", "--classes",
             "semantickitti", "--json")
    assert r.returncode == 0, r.stderr
    m = json.loads(r.stdout)
    assert m["points"] == len(pts) - 50 and m["obstacles"] == int(is_box[50:].sum())
    assert m["classes"] == "SemanticKITTI"
    assert set(m["by_class"]) == {"car", "road", "unlabeled"}  # left out, but shown
    assert "> 40 m" in m["by_range"] and m["f1"] > 0.5
    plain = json.loads(tt3d("eval", tmp_path / "s.npz", tmp_path / "scan.label",
                            "--json").stdout)
    assert plain["obstacles"] == len(pts) - 50  # without classes every id > 0 is obstacle
    ids[:-1].tofile(tmp_path / "short.label")
    bad = tt3d("eval", tmp_path / "s.npz", tmp_path / "short.label")
    assert bad.returncode == 1 and f"holds {len(pts) - 1} labels" in bad.stderr
    nope = tt3d("eval", tmp_path / "s.npz", tmp_path / "scan.label", "--classes", "nope")
    assert nope.returncode == 2 and nope.stderr.count("\n") == 1
