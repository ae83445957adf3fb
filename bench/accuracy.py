"""The accuracy table of docs/accuracy.md: every score on the simulated scene set (and its
ROC AUC on the labelled RELLIS-3D scan when ../shared/data is present).

    .venv/bin/python bench/accuracy.py

Simulated set: data/scenes/*.yaml, seeds 0, 1, 2, every ToF artefact on, read through tt3d's
ToF loader raw (no cleaning) and cleaned as recommended for a CamCube (--flying 0.05
--min-amplitude 20 --max-range 6). F1 and false-obstacle rates are over the pixels of the raw
frame (a pixel that cleaning removes counts as not an obstacle); F1 within 5 m.
"""

import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tt3d import io  # noqa: E402
from tt3d.camera import camera_yaml  # noqa: E402
from tt3d.engine.score import score_cloud  # noqa: E402
from tt3d.evaluate import classification, roc_auc, shadow_edges  # noqa: E402
from tt3d.io.options import ReadOptions  # noqa: E402
from tt3d.params import ScoreParams  # noqa: E402
from tt3d.sim import load_spec, simulate  # noqa: E402
from tt3d.tof import ToFCleaning  # noqa: E402

METHODS = {  # name: (params, polarity: +1 high score = obstacle, -1 inverted)
    "paper, scale normals": (ScoreParams(method="paper"), 1),
    "paper, scale normals, polarity flipped": (ScoreParams(method="paper"), -1),
    "paper, base normals": (ScoreParams(method="paper", normals="base"), 1),
    "paper, base normals, polarity flipped": (ScoreParams(method="paper", normals="base"), -1),
    "DoN r_6 / r_12 (PCL's difference of normals)": (ScoreParams(method="don",
                                                                  scales=(6, 12)), 1),
    "unevenness r_6 (1 - length of mean normal)": (ScoreParams(method="unevenness",
                                                                scales=(6, 12)), 1),
    "DoN r_5 / r_12": (ScoreParams(method="don", scales=(5, 12)), 1),
    "slope r_5 / r_12, threshold 20 degrees (tt3d's default)": (ScoreParams(), 1),
}
CLEAN = {"raw": ToFCleaning(flying=0),
         "cleaned": ToFCleaning(flying=0.05, min_amplitude=20, max_range=6.0)}
# RELLIS-3D classes (utils rellis.yaml ids): obstacle, traversable; the rest is ignored
RELLIS_OBSTACLE = {4, 5, 8, 9, 12, 15, 17, 18, 19, 27, 34}  # tree pole vehicle object building
RELLIS_GROUND = {1, 3, 10, 23, 31, 33}  # log person fence bush barrier rubble | dirt grass
# asphalt concrete puddle mud; ignored: 0 void, 6 water, 7 sky


def score_of(cloud, params, sign):
    r = score_cloud(cloud, params)
    if sign > 0:
        return r.score, r.label
    label = np.where(r.label >= 0, (r.label == 0).astype(np.int8), -1)  # flipped sides
    return -r.score, np.where(np.isfinite(r.score), label, -1)


def simulated(tmp):
    rows = {}
    for spec_path in sorted((ROOT / "data" / "scenes").glob("*.yaml")):
        spec = load_spec(spec_path)
        for seed in (0, 1, 2):
            f = simulate(spec.scene, spec.camera, seed, True, True)
            path = Path(tmp) / f"{spec.name}{seed}.npz"
            np.savez(path, distance=np.nan_to_num(f.distance), amplitude=f.amplitude)
            Path(tmp, f"{spec.name}{seed}.camera.yaml").write_text(
                camera_yaml(spec.camera.model()))
            truth = np.where(np.isfinite(f.distance), f.label, -1)
            ok = truth >= 0
            near = ok & (f.true_distance < 5)
            edges = ok & shadow_edges(f.true_distance) & (truth == 0)
            far = ok & (f.true_distance > 6) & (truth == 0)
            for clean_name, cleaning in CLEAN.items():
                cloud = io.load(path, opts=ReadOptions(cleaning=cleaning))
                for name, (params, sign) in METHODS.items():
                    score, label = score_of(cloud, params, sign)
                    pred = label == 1
                    m = classification(pred[near], (truth > 0)[near])
                    s = np.where(np.isfinite(score), score, -np.inf)
                    auc = roc_auc(s[ok], (truth > 0)[ok])
                    rows.setdefault((clean_name, name), []).append(
                        (auc, m["f1"] or 0.0, pred[edges].mean(),
                         pred[far].mean() if far.any() else np.nan))
    return rows


def rellis():
    scan = ROOT.parent / "shared" / "data" / "rellis3d_offroad"
    if not (scan / "000104.bin").exists():
        return None
    cloud = io.load(scan / "000104.bin")
    labels = np.fromfile(scan / "000104.label", dtype="<u4") & 0xFFFF
    keep = np.isin(labels, list(RELLIS_OBSTACLE | RELLIS_GROUND)) & cloud.valid
    import dataclasses

    obstacle = np.isin(labels, list(RELLIS_OBSTACLE))
    out = {}
    for name, (params, sign) in METHODS.items():
        row = []
        for radii in (None, (0.5, 30.0)):  # the frame-size rule; radii suited to the scan
            p = params if radii is None else dataclasses.replace(params, radii=radii)
            score, _ = score_of(cloud, p, sign)
            scored = np.isfinite(score)
            s = np.where(scored, score, -np.inf)  # unscored ranks lowest
            row += [scored[keep].mean(), roc_auc(s[keep], obstacle[keep]),
                    roc_auc(score[keep & scored], obstacle[keep & scored])]
        out[name] = row
    return out, int(keep.sum()), int(obstacle[keep].sum())


def main():
    with tempfile.TemporaryDirectory() as tmp:
        rows = simulated(tmp)
    print("| frames | score | ROC AUC | F1 within 5 m | false obstacles, shadow edges | "
          "false obstacles, beyond 6 m |")
    print("|---|---|---|---|---|---|")
    for (clean, name), vals in rows.items():
        a = np.array(vals, dtype=float)
        print(f"| {clean} | {name} | {np.nanmean(a[:, 0]):.3f} | {a[:, 1].mean():.3f} | "
              f"{100 * np.nanmean(a[:, 2]):.1f} % | {100 * np.nanmean(a[:, 3]):.1f} % |")
    res = rellis()
    if res is None:
        print("\nRELLIS-3D scan not present: skipped")
        return
    aucs, n, n_obst = res
    print(f"\nRELLIS-3D 000104 (Ouster OS1-64, off-road), {n} labelled points, {n_obst} "
          "obstacles. Radius rule (r_5 = 0.088 m, r_6 = 0.177 m, r_12 = 11.3 m) and "
          "--radii 0.5,30:\n\n| score | scored | ROC AUC (unscored lowest) | ROC AUC of scored "
          "| scored, --radii 0.5,30 | ROC AUC | ROC AUC of scored |\n|---|---|---|---|---|---|---|")
    for name, r in aucs.items():
        print(f"| {name} | {100 * r[0]:.0f} % | {r[1]:.3f} | {r[2]:.3f} | {100 * r[3]:.0f} % | "
              f"{r[4]:.3f} | {r[5]:.3f} |")


if __name__ == "__main__":
    main()
