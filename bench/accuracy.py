"""The accuracy tables of docs/accuracy.md, every score side by side with Patchwork++.

    .venv/bin/python bench/accuracy.py [--out bench/accuracy.json]

1. Simulated CamCube frames, every ToF artefact on, read through tt3d's ToF loader with its
   default cleaning only (flying pixels; no amplitude or range cut): the tuning scenes
   (data/scenes) and the held-out ones (bench/heldout), per scene: obstacle F1 within 5 m,
   false obstacles on ground per true-range band, ground beyond 6 m left unscored.
2. RELLIS-3D OS1 000104 with its labels (when ../shared/data is present): obstacle F1, false
   obstacles on traversable ground, ROC AUC, for each score and Patchwork++ (pypatchworkpp,
   default parameters, ground = traversable), and the time of each in the same run.
3. Invariance of the default on the demo frame and on RELLIS: dropping NaN points, shuffling,
   a 1 cm voxel downsample: the share of labels that change.

Unscored points count as not obstacle (a tool that leaves a point unknown has not called it
an obstacle); the unscored share is reported beside.
"""

import argparse
import dataclasses
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tt3d import io  # noqa: E402
from tt3d.camera import camera_yaml  # noqa: E402
from tt3d.cloud import Cloud  # noqa: E402
from tt3d.engine.score import score_cloud  # noqa: E402
from tt3d.evaluate import classification, roc_auc  # noqa: E402
from tt3d.params import ScoreParams  # noqa: E402
from tt3d.sim import load_spec, simulate  # noqa: E402

SHARED = ROOT.parent / "shared" / "data"
METHODS = {
    "terrain (tt3d default)": ScoreParams(),
    "slope r_5 / r_12 (previous default)": ScoreParams(method="slope"),
    "paper, eqs. 1-5": ScoreParams(method="paper"),
    "DoN r_6 / r_12": ScoreParams(method="don", scales=(6, 12)),
}
LIDAR_EXTRA = {"slope --radii 0.5,30": ScoreParams(method="slope", radii=(0.5, 30.0))}
BANDS = ((0, 3), (3, 5), (5, 6), (6, np.inf))
# RELLIS-3D classes (utils rellis.yaml ids): obstacle, traversable; the rest is ignored
RELLIS_OBSTACLE = {4, 5, 8, 9, 12, 15, 17, 18, 19, 27, 34}  # tree pole vehicle object
RELLIS_GROUND = {1, 3, 10, 23, 31, 33}  # building log person fence bush barrier rubble |
# dirt grass asphalt concrete puddle mud; ignored: 0 void, 6 water, 7 sky


def _rate(pred, mask):
    return float(pred[mask].mean()) if mask.any() else float("nan")


def _median_time(fn, repeats=5):
    fn()  # warm: compiled kernels, caches
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return out, float(np.median(times))


def simulated(tmp):
    rows = []
    specs = [(p, "tuning") for p in sorted((ROOT / "data" / "scenes").glob("*.yaml"))]
    specs += [(p, "held out") for p in sorted((ROOT / "bench" / "heldout").glob("*.yaml"))]
    for spec_path, group in specs:
        spec = load_spec(spec_path)
        f = simulate(spec.scene, spec.camera, spec.seed, True, True)
        path = Path(tmp) / f"{spec.name}.npz"
        np.savez(path, distance=np.nan_to_num(f.distance), amplitude=f.amplitude)
        Path(tmp, f"{spec.name}.camera.yaml").write_text(camera_yaml(spec.camera.model()))
        cloud = io.load(path)  # default cleaning: flying pixels only
        truth = np.where(np.isfinite(f.distance), f.label, -1)
        ok = truth >= 0
        td = f.true_distance
        ground = ok & (truth == 0)
        for name, params in METHODS.items():
            r = score_cloud(cloud, params)
            pred = r.label == 1
            near = ok & (td < 5)
            m = classification(pred[near], (truth > 0)[near])
            fp = [_rate(pred, ground & (td >= a) & (td < b)) for a, b in BANDS]
            far = ground & (td > 6)
            unscored = float((r.label[far] < 0).mean()) if far.any() else float("nan")
            rows.append({"scene": spec.name, "group": group, "score": name,
                         "f1_within_5m": m["f1"] or 0.0, "false_obstacles_by_band": fp,
                         "ground_beyond_6m_unscored": unscored,
                         "ground_beyond_6m_pixels": int(far.sum())})
    return rows


def patchworkpp_ground(xyz):
    """Patchwork++ (default parameters) ground mask over (N, 3) points, and its seconds."""
    import pypatchworkpp

    pp = pypatchworkpp.patchworkpp(pypatchworkpp.Parameters())
    pts = np.c_[xyz, np.zeros(len(xyz))].astype(np.float64)

    def run():
        pp.estimateGround(pts)
        return np.asarray(pp.getGroundIndices())

    idx, seconds = _median_time(run)
    mask = np.zeros(len(xyz), bool)
    mask[idx] = True
    return mask, seconds


def rellis():
    scan = SHARED / "rellis3d_offroad"
    if not (scan / "000104.bin").exists():
        return None
    cloud = io.load(scan / "000104.bin")
    labels = np.fromfile(scan / "000104.label", dtype="<u4") & 0xFFFF
    keep = np.isin(labels, list(RELLIS_OBSTACLE | RELLIS_GROUND)) & cloud.valid
    obstacle = np.isin(labels, list(RELLIS_OBSTACLE))
    rows = []

    def row(name, pred, score, seconds, scored):
        m = classification(pred[keep], obstacle[keep])
        s = np.where(np.isfinite(score), score, -np.inf)
        rows.append({"score": name, "f1": m["f1"], "precision": m["precision"],
                     "recall": m["recall"],
                     "false_obstacles": float(pred[keep & ~obstacle].mean()),
                     "roc_auc": roc_auc(s[keep], obstacle[keep]),
                     "scored": float(scored[keep].mean()), "seconds": seconds})

    for name, params in {**METHODS, **LIDAR_EXTRA}.items():
        p = dataclasses.replace(params, threads=2)
        r, seconds = _median_time(lambda p=p: score_cloud(cloud, p), 3)
        row(name, r.label == 1, r.score, seconds, r.label >= 0)
    try:
        ground, seconds = patchworkpp_ground(cloud.xyz[cloud.valid])
    except ImportError:
        print("pypatchworkpp not installed (pip install '.[bench]'): Patchwork++ skipped")
    else:
        pred = np.zeros(cloud.shape, bool)
        pred[cloud.valid] = ~ground
        row("Patchwork++ (pypatchworkpp, defaults; non-ground = obstacle)", pred,
            pred.astype(float), seconds, cloud.valid)
    return {"points": int(cloud.valid.sum()), "labelled": int(keep.sum()),
            "obstacles": int((keep & obstacle).sum()), "rows": rows}


def invariance():
    """Share of labels that change: NaN points dropped, shuffled, 1 cm voxel downsample."""
    clouds = {"demo CamCube frame": io.load(ROOT / "data" / "camcube_container.pcd")}
    if (SHARED / "rellis3d_offroad" / "000104.bin").exists():
        clouds["RELLIS-3D 000104"] = io.load(SHARED / "rellis3d_offroad" / "000104.bin")
    out = {}
    for name, cloud in clouds.items():
        base = score_cloud(cloud).label[cloud.valid]
        pts = cloud.xyz[cloud.valid]
        flat = score_cloud(Cloud.from_xyz(pts, origin=cloud.origin)).label
        perm = np.random.default_rng(0).permutation(len(pts))
        shuf = score_cloud(Cloud.from_xyz(pts[perm], origin=cloud.origin)).label
        _, first = np.unique(np.floor(pts / 0.01).astype(np.int64), axis=0,
                             return_index=True)
        thin = score_cloud(Cloud.from_xyz(pts[first], origin=cloud.origin)).label
        out[name] = {"nan_dropped": float((flat != base).mean()),
                     "shuffled": float((shuf != base[perm]).mean()),
                     "voxel_1cm": float((thin != base[first]).mean()),
                     "voxel_1cm_kept": float(len(first) / len(pts))}
    return out


def speed():
    """Median seconds of the default on the demo frame and a RELLIS-size lidar scan (2
    threads, warm), and Patchwork++'s on the same scan."""
    demo = io.load(ROOT / "data" / "camcube_container.pcd")
    p = ScoreParams(threads=2)
    out = {"demo_204x204_s": _median_time(lambda: score_cloud(demo, p), 7)[1]}
    scan = SHARED / "rellis3d_offroad" / "000104.bin"
    if scan.exists():
        lidar = io.load(scan)
        out["rellis_131072_s"] = _median_time(lambda: score_cloud(lidar, p), 7)[1]
        out["rellis_stages_s"] = score_cloud(lidar, p).timings
        try:
            out["patchworkpp_s"] = patchworkpp_ground(lidar.xyz[lidar.valid])[1]
            out["ratio_to_patchworkpp"] = out["rellis_131072_s"] / out["patchworkpp_s"]
        except ImportError:
            pass
    return out


def _pct(x):
    return "n/a" if x is None or not np.isfinite(x) else f"{100 * x:.1f} %"


def print_tables(res):
    print("## Simulated CamCube scenes (all ToF artefacts, no range cut)\n")
    print("| scene | set | score | F1 within 5 m | false obstacles 0-3 m | 3-5 m | 5-6 m | "
          "> 6 m | ground > 6 m unscored |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in res["simulated"]:
        fp = r["false_obstacles_by_band"]
        print(f"| {r['scene']} | {r['group']} | {r['score']} | {r['f1_within_5m']:.3f} | "
              + " | ".join(_pct(x) for x in fp)
              + f" | {_pct(r['ground_beyond_6m_unscored'])} ({r['ground_beyond_6m_pixels']} px) |")
    if res["rellis"]:
        rl = res["rellis"]
        print(f"\n## RELLIS-3D 000104 ({rl['labelled']} labelled points, {rl['obstacles']} "
              "obstacles)\n")
        print("| score | F1 | precision | recall | false obstacles | ROC AUC | scored | "
              "seconds (median) |")
        print("|---|---|---|---|---|---|---|---|")
        for r in rl["rows"]:
            auc = "n/a" if r["roc_auc"] is None else f"{r['roc_auc']:.3f}"
            print(f"| {r['score']} | {r['f1']:.3f} | {r['precision']:.3f} | {r['recall']:.3f} "
                  f"| {_pct(r['false_obstacles'])} | {auc} | {_pct(r['scored'])} | "
                  f"{r['seconds']:.3f} |")
    print("\n## Invariance (share of labels changed)\n")
    print("| cloud | NaN points dropped | shuffled | 1 cm voxel downsample (points kept) |")
    print("|---|---|---|---|")
    for name, v in res["invariance"].items():
        print(f"| {name} | {_pct(v['nan_dropped'])} | {_pct(v['shuffled'])} | "
              f"{_pct(v['voxel_1cm'])} ({_pct(v['voxel_1cm_kept'])}) |")
    print("\n## Speed (2 threads, warm, median)\n")
    print(json.dumps(res["speed"], indent=1))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=None, help="write the results as JSON")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        res = {"simulated": simulated(tmp)}
    res["rellis"] = rellis()
    res["invariance"] = invariance()
    res["speed"] = speed()
    print_tables(res)
    if args.out:
        args.out.write_text(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
