"""tt3d simulate (scene files) and tt3d eval (metrics against truth)."""

import json
from pathlib import Path

import numpy as np
import pytest

from tt3d import io
from tt3d.errors import ParameterError
from tt3d.evaluate import classification, evaluate, roc_auc, shadow_edges
from tt3d.sim import DITCH, POLE, STEP, load_spec, simulate, spec_from_dict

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
    r = evaluate(label.astype(float), label, truth, d)
    assert r["tp"] == 1 and r["fp"] == 7
    assert r["false_obstacles_shadow_edges"]["points"] == (shadow_edges(d) & (truth == 0)).sum()
    assert r["false_obstacles_beyond_6m"]["rate"] == pytest.approx(
        label[(d > 6) & (truth == 0)].mean())
    assert sum(b["points"] for b in r["by_range"].values()) == (d < 7.5).sum()


def test_scene_files_make_their_obstacles():
    spec = load_spec(SCENES / "ditch_curb_poles.yaml")
    f = simulate(spec.scene, spec.camera, spec.seed, spec.noise, spec.artefacts)
    for kind in (DITCH, STEP, POLE):
        assert (f.label == kind).sum() > 100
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
