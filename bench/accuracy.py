"""The accuracy tables of docs/accuracy.md: tt3d's default beside its peers, in one run.

    .venv/bin/python bench/accuracy.py [--out bench/accuracy.json]

1. Simulated CamCube frames, every ToF artefact on, read through tt3d's ToF loader with its
   default cleaning only (flying pixels; no amplitude or range cut), in three sets: the
   tuning scenes (data/scenes), the held-out ones (bench/heldout: written after the first
   defaults, looked at while this round's rules were measured) and the unseen ones
   (bench/unseen: written after them, never used to choose anything). Per scene: obstacle
   F1 within 5 m, false obstacles on ground per true-range band (0-3, 3-5, 5-6, > 6 m, with
   the ground pixels in each), ground beyond 6 m left unscored, seconds; and the F1 of
   tt3d's other scores.
2. Labelled lidar scans (when ../shared/data is present): the RELLIS-3D OS1-64 scan 000104
   with its labels, and the VLP-32C scan of the same instant with labels carried from the
   OS1 (``vel2os1.yaml``; the nearest OS1 point within 0.15 m, unlabelled beyond). For
   tt3d's default, Patchwork++ (pypatchworkpp, default parameters; its ground points
   traversable, the rest obstacles) and one RANSAC plane (obstacle = more than 0.3 m above
   it), side by side: F1, precision, recall, false obstacles, unscored, seconds (median of
   5, warm), false obstacles per range band (0-10, 10-20, 20-40, > 40 m) and per class;
   and ground precision / recall / F1 in Patchwork++'s protocol (the ground classes
   against the rest, vegetation, RELLIS's bush, left out; a point called traversable is
   called ground).
3. The Azure Kinect frame (a mug on a table between walls, no floor): the share of the
   table top called traversable, of the walls called obstacle, and of the mug called what
   the robot's truth says (traversable for the default 0.2 m step limit, being 0.12 m tall;
   an obstacle with --step-limit 0.1, scored again), the table
   taken as the points within 1.5 cm of the plane a 1 cm RANSAC fits within 20 degrees of
   the camera's -y whose own (Open3D, 30 neighbours) normal is within 20 degrees of it.
4. Invariance of the default on the demo frame and on RELLIS: dropping NaN points,
   shuffling, a 1 cm voxel downsample: the share of labels that change.
5. Airborne clouds (bench/airborne.py): the ISPRS filter-test samples against their
   reference ground, beside CSF; simulated survey tiles against their truth.

Unscored points count as not obstacle (a tool that leaves a point unknown has not called it
an obstacle); the unscored share is reported beside.
"""

import argparse
import json
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from airborne import airborne, print_airborne  # noqa: E402

from tt3d import io  # noqa: E402
from tt3d.batch.poses import Poses  # noqa: E402
from tt3d.camera import camera_yaml  # noqa: E402
from tt3d.cloud import Cloud  # noqa: E402
from tt3d.engine.score import score_cloud  # noqa: E402
from tt3d.evaluate import classification  # noqa: E402
from tt3d.params import ScoreParams  # noqa: E402
from tt3d.sim import load_spec, simulate  # noqa: E402

SHARED = ROOT.parent / "shared" / "data"
DEFAULT = ScoreParams(threads=2)
OTHER_SCORES = {
    "slope r_5 / r_12 (previous default)": ScoreParams(method="slope", threads=2),
    "paper, eqs. 1-5": ScoreParams(method="paper", threads=2),
    "DoN r_6 / r_12": ScoreParams(method="don", scales=(6, 12), threads=2),
}
SCENE_SETS = (("tuning", ROOT / "data" / "scenes"), ("held out", ROOT / "bench" / "heldout"),
              ("unseen", ROOT / "bench" / "unseen"))
TOF_BANDS = ((0, 3), (3, 5), (5, 6), (6, np.inf))
LIDAR_BANDS = ((0, 10), (10, 20), (20, 40), (40, np.inf))
# RELLIS-3D classes (utils rellis.yaml ids): obstacle, traversable; the rest is ignored
RELLIS_OBSTACLE = {4: "tree", 5: "pole", 8: "vehicle", 9: "object", 12: "building", 15: "log",
                   17: "person", 18: "fence", 19: "bush", 27: "barrier", 34: "rubble"}
RELLIS_GROUND = {1: "dirt", 3: "grass", 10: "asphalt", 23: "concrete", 31: "puddle",
                 33: "mud"}  # ignored: 0 void, 6 water, 7 sky
#: Patchwork++'s ground protocol (its paper's Table I, SemanticKITTI 00-10: P 94.92, R 98.18,
#: F1 96.51): ground classes against the rest, vegetation left out; RELLIS's bush is its
#: vegetation, grass its terrain
RELLIS_VEGETATION = {19: "bush"}
PLANE_HEIGHT = 0.3  # metres: the one-plane baseline's obstacle height
MUG_TOP = 0.12  # metres: the Azure Kinect mug's points lie 0.02-0.12 m above the table
SMALL_ROBOT_STEP = 0.1  # metres: a robot for which the mug is an obstacle


def _rate(pred, mask):
    return float(pred[mask].mean()) if mask.any() else float("nan")


def _median_time(fn, repeats=5):
    out = fn()  # warm: compiled kernels, caches
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return out, float(np.median(times))


def simulated(tmp):
    rows = []
    for group, folder in SCENE_SETS:
        for spec_path in sorted(folder.glob("*.yaml")):
            rows.append(_scene(tmp, spec_path, group))
    return rows


def scene_frame(tmp, spec_path):
    """(spec, simulated frame, the cloud tt3d reads of it) for a scene file: the frame
    written as a ToF NPZ with its camera beside it in ``tmp`` and read back as a user's
    would be (default cleaning: flying pixels only)."""
    spec = load_spec(spec_path)
    f = simulate(spec.scene, spec.camera, spec.seed, True, True, spec.robot)
    path = Path(tmp) / f"{spec.name}.npz"
    np.savez(path, distance=np.nan_to_num(f.distance), amplitude=f.amplitude)
    Path(tmp, f"{spec.name}.camera.yaml").write_text(camera_yaml(spec.camera.model()))
    return spec, f, io.load(path)


def _scene(tmp, spec_path, group):
    spec, f, cloud = scene_frame(tmp, spec_path)
    truth = np.where(np.isfinite(f.distance), f.label, -1)
    ok = truth >= 0
    td = f.true_distance
    ground = ok & (truth == 0)
    near = ok & (td < 5)

    def f1(result):
        return classification((result.label == 1)[near], (truth > 0)[near])["f1"] or 0.0

    r, seconds = _median_time(lambda: score_cloud(cloud, DEFAULT), 3)
    pred = r.label == 1
    bands = [ground & (td >= a) & (td < b) for a, b in TOF_BANDS]
    far = ground & (td > 6)
    return {"scene": spec.name, "group": group, "f1_within_5m": f1(r),
            "false_obstacles_by_band": [_rate(pred, m) for m in bands],
            "ground_pixels_by_band": [int(m.sum()) for m in bands],
            "ground_beyond_6m_unscored": _rate(r.label < 0, far), "seconds": seconds,
            "other_scores_f1": {name: f1(score_cloud(cloud, p))
                                for name, p in OTHER_SCORES.items()}}


def labelled_scans():
    """{name: (cloud, class ids of the cloud's shape, set)} of the labelled lidar scans."""
    scan = SHARED / "rellis3d_offroad"
    if not (scan / "000104.bin").exists():
        return {}
    os1 = io.load(scan / "000104.bin")
    labels = (np.fromfile(scan / "000104.label", dtype="<u4") & 0xFFFF).reshape(os1.shape)
    out = {"RELLIS-3D OS1-64 000104": (os1, labels, "tuning")}
    if (scan / "vel000104.bin").exists() and (scan / "vel2os1.yaml").exists():
        import yaml
        from scipy.spatial import cKDTree

        vlp = io.load(scan / "vel000104.bin")
        tf = yaml.safe_load((scan / "vel2os1.yaml").read_text())["vel2os1"]
        q, t = tf["q"], tf["t"]
        pose = Poses(np.zeros(1), np.array([[q["x"], q["y"], q["z"], q["w"]]]),
                     np.array([[t["x"], t["y"], t["z"]]])).at(0.0, 0.0)
        in_os1 = vlp.xyz.reshape(-1, 3) @ pose[:3, :3].T + pose[:3, 3]
        ok = os1.valid.ravel()
        dist, idx = cKDTree(os1.xyz.reshape(-1, 3)[ok]).query(in_os1,
                                                              distance_upper_bound=0.15)
        carried = np.zeros(len(in_os1), np.int64)
        hit = np.isfinite(dist)
        carried[hit] = labels.ravel()[ok][idx[hit]]
        out["RELLIS-3D VLP-32C 000104 (labels carried from the OS1)"] = (
            vlp, carried.reshape(vlp.shape), "tuning")
    return out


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


def ransac_plane(xyz, axis, cone_deg, tol, hypotheses, seed=0):
    """The plane through (N, 3) ``xyz`` (normal within ``cone_deg`` of ``axis``, on its side)
    with the most of 20,000 sampled points within ``tol`` m: unit normal (3,), offset."""
    rng = np.random.default_rng(seed)
    probe = xyz[rng.choice(len(xyz), min(len(xyz), 20_000), replace=False)]
    a, b, c = (probe[rng.integers(0, len(probe), hypotheses)] for _ in range(3))
    n = np.cross(b - a, c - a)
    norm = np.linalg.norm(n, axis=1)
    good = norm > 0
    n, a = n[good] / norm[good, None], a[good]
    n *= np.where(n @ axis < 0, -1.0, 1.0)[:, None]
    keep = n @ axis >= np.cos(np.radians(cone_deg))
    n, a = n[keep], a[keep]
    offset = np.einsum("ij,ij->i", a, n)
    best = int(np.argmax((np.abs(probe @ n.T - offset) < tol).sum(axis=0)))
    return n[best], offset[best]


def plane_obstacles(xyz):
    """The one-plane baseline: the RANSAC plane within 30 degrees of +z (0.1 m inliers);
    obstacle = more than PLANE_HEIGHT above it. (N,) bool."""
    n, offset = ransac_plane(xyz, np.array([0.0, 0.0, 1.0]), 30.0, 0.1, 500)
    return xyz @ n - offset > PLANE_HEIGHT


def lidar_rows(cloud, labels):
    classes = {**RELLIS_OBSTACLE, **RELLIS_GROUND}
    keep = np.isin(labels, list(classes)) & cloud.valid
    obstacle = np.isin(labels, list(RELLIS_OBSTACLE))
    ground = keep & ~obstacle
    rng = np.linalg.norm(cloud.xyz - cloud.origin, axis=-1)
    rows = []

    in_class = {classes[c]: keep & (labels == c) for c in sorted(classes)
                if (keep & (labels == c)).any()}

    judged = keep & ~np.isin(labels, list(RELLIS_VEGETATION))  # Patchwork++'s protocol

    def row(name, pred, scored, seconds):
        m = classification(pred[keep], obstacle[keep])
        # ground = called traversable (an unscored point is not called ground)
        g = classification((scored & ~pred)[judged], ground[judged])
        bands = [ground & (rng >= a) & (rng < b) for a, b in LIDAR_BANDS]
        rows.append({
            "tool": name, "f1": m["f1"], "precision": m["precision"], "recall": m["recall"],
            "false_obstacles": _rate(pred, ground), "unscored": _rate(~scored, keep),
            "seconds": seconds,
            "false_obstacles_by_band": [_rate(pred, b) for b in bands],
            "ground_points_by_band": [int(b.sum()) for b in bands],
            "ground_precision": g["precision"], "ground_recall": g["recall"],
            "ground_f1": g["f1"],
            "obstacle_share_by_class": {c: _rate(pred, m) for c, m in in_class.items()},
            "points_by_class": {c: int(m.sum()) for c, m in in_class.items()}})

    r, seconds = _median_time(lambda: score_cloud(cloud, DEFAULT))
    row("tt3d terrain (default)", r.label == 1, r.label >= 0, seconds)
    xyz = cloud.xyz[cloud.valid]
    try:
        is_ground, seconds = patchworkpp_ground(xyz)
    except ImportError:
        print("pypatchworkpp not installed (pip install '.[bench]'): Patchwork++ skipped")
    else:
        pred = np.zeros(cloud.shape, bool)
        pred[cloud.valid] = ~is_ground
        row("Patchwork++ (defaults; non-ground = obstacle)", pred, cloud.valid, seconds)
    above, seconds = _median_time(lambda: plane_obstacles(xyz))
    pred = np.zeros(cloud.shape, bool)
    pred[cloud.valid] = above
    row(f"one RANSAC plane, obstacle > {PLANE_HEIGHT} m", pred, cloud.valid, seconds)
    others = []
    for name, params in OTHER_SCORES.items():
        o = score_cloud(cloud, params)
        m = classification((o.label == 1)[keep], obstacle[keep])
        others.append({"score": name, "f1": m["f1"],
                       "false_obstacles": _rate(o.label == 1, ground)})
    return {"points": int(cloud.valid.sum()), "labelled": int(keep.sum()),
            "obstacles": int((keep & obstacle).sum()), "rows": rows, "other_scores": others}


def lidar():
    return {name: {"group": group, **lidar_rows(cloud, labels)}
            for name, (cloud, labels, group) in labelled_scans().items()}


def azure_kinect():
    path = SHARED / "azure_kinect_pyk4a" / "DERIVED_organized_xyzi_640x576.pcd"
    if not path.exists():
        return None
    import open3d as o3d

    cloud = io.load(path)
    xyz = cloud.xyz[cloud.valid]
    n, offset = ransac_plane(xyz, np.array([0.0, -1.0, 0.0]), 20.0, 0.01, 2000)
    height = xyz @ n - offset  # the reference table plane: 1 cm RANSAC within 20 deg of -y
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz))
    pc.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(30))
    flat = np.abs(np.asarray(pc.normals) @ n) > np.cos(np.radians(20))
    near = np.linalg.norm(xyz, axis=1) < 0.8
    mug = (height > 0.02) & (height < 0.12) & near
    parts = {"table top": (np.abs(height) < 0.015) & flat, "mug": mug, "walls": height > 0.25}
    r = score_cloud(cloud, DEFAULT)
    label = r.label[cloud.valid]
    # the truth follows the robot: the mug stands at most 0.12 m above the table, lower than
    # the default step limit (0.2 m): rough ground for that robot, an obstacle for a robot
    # of a 0.1 m step limit (scored again with it)
    want = {"table top": 0, "mug": int(MUG_TOP > DEFAULT.step_limit), "walls": 1}
    small = replace(DEFAULT, step_limit=SMALL_ROBOT_STEP)
    small_label = score_cloud(cloud, small).label[cloud.valid]
    out = {k: {"points": int(m.sum()), "want": "obstacle" if want[k] else "traversable",
               "right": _rate(label == want[k], m)} for k, m in parts.items()}
    out[f"mug, --step-limit {SMALL_ROBOT_STEP}"] = {
        "points": int(mug.sum()), "want": "obstacle", "right": _rate(small_label == 1, mug)}
    return {"up": [float(v) for v in r.up], "up_from": r.up_from,
            "table_normal": [float(v) for v in n],
            "obstacle_share": r.obstacle_fraction, "parts": out}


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


def _pct(x):
    return "n/a" if x is None or not np.isfinite(x) else f"{100 * x:.1f} %"


def _f(x):
    return "n/a" if x is None else f"{x:.3f}"


def print_tables(res):
    print("## Simulated CamCube scenes, tt3d default (all ToF artefacts, no range cut)\n")
    print("| scene | set | F1 within 5 m | false obstacles 0-3 m | 3-5 m | 5-6 m | > 6 m | "
          "ground > 6 m unscored | seconds |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in res["simulated"]:
        cells = [f"{_pct(x)} ({n} px)" for x, n in zip(r["false_obstacles_by_band"],
                                                        r["ground_pixels_by_band"])]
        print(f"| {r['scene']} | {r['group']} | {r['f1_within_5m']:.3f} | "
              + " | ".join(cells) + f" | {_pct(r['ground_beyond_6m_unscored'])} | "
              f"{r['seconds']:.3f} |")
    print("\n### The other scores on the same frames (F1 within 5 m)\n")
    names = list(OTHER_SCORES)
    print("| scene | set | terrain (default) | " + " | ".join(names) + " |")
    print("|---|---|---|" + "---|" * len(names))
    for r in res["simulated"]:
        print(f"| {r['scene']} | {r['group']} | {r['f1_within_5m']:.3f} | "
              + " | ".join(f"{r['other_scores_f1'][n]:.3f}" for n in names) + " |")
    for name, scan in res["lidar"].items():
        print(f"\n## {name} ({scan['group']}; {scan['labelled']} labelled points, "
              f"{scan['obstacles']} obstacles)\n")
        print("| tool | F1 | precision | recall | false obstacles | unscored | seconds "
              "(median) | false obst. 0-10 m | 10-20 m | 20-40 m | > 40 m |")
        print("|---|---|---|---|---|---|---|---|---|---|---|")
        for r in scan["rows"]:
            print(f"| {r['tool']} | {_f(r['f1'])} | {_f(r['precision'])} | {_f(r['recall'])} "
                  f"| {_pct(r['false_obstacles'])} | {_pct(r['unscored'])} | "
                  f"{r['seconds']:.4f} | "
                  + " | ".join(_pct(x) for x in r["false_obstacles_by_band"]) + " |")
        counts = scan["rows"][0]["ground_points_by_band"]
        print(f"\nTraversable points per band: {', '.join(map(str, counts))}.\n")
        print("Ground in Patchwork++'s protocol (ground classes against the rest, bush left "
              "out; its paper, SemanticKITTI 00-10: P 94.92, R 98.18, F1 96.51):\n")
        print("| tool | ground precision | ground recall | ground F1 |")
        print("|---|---|---|---|")
        for r in scan["rows"]:
            print(f"| {r['tool']} | {_pct(r['ground_precision'])} | "
                  f"{_pct(r['ground_recall'])} | {_pct(r['ground_f1'])} |")
        print()
        classes = list(scan["rows"][0]["obstacle_share_by_class"])
        npts = scan["rows"][0]["points_by_class"]
        print("Share called obstacle, per class (obstacle classes: recall; traversable "
              "classes: false obstacles):\n")
        print("| tool | " + " | ".join(f"{c} ({npts[c]})" for c in classes) + " |")
        print("|---|" + "---|" * len(classes))
        for r in scan["rows"]:
            print(f"| {r['tool']} | "
                  + " | ".join(_pct(r["obstacle_share_by_class"][c]) for c in classes) + " |")
        print("\ntt3d's other scores: " + "; ".join(
            f"{o['score']} F1 {_f(o['f1'])}, false obstacles {_pct(o['false_obstacles'])}"
            for o in scan["other_scores"]) + ".")
    az = res["azure_kinect"]
    if az:
        print("\n## Azure Kinect frame, mug on a table between walls (tt3d default)\n")
        print(f"Up found: {np.round(az['up'], 3).tolist()} ({az['up_from']}); the table's "
              f"normal {np.round(az['table_normal'], 3).tolist()}; obstacle share "
              f"{_pct(az['obstacle_share'])}.\n")
        print("| part | points | right |")
        print("|---|---|---|")
        for k, v in az["parts"].items():
            what = v["want"]
            print(f"| {k} | {v['points']} | {_pct(v['right'])} {what} |")
    print("\n## Invariance (share of labels changed)\n")
    print("| cloud | NaN points dropped | shuffled | 1 cm voxel downsample (points kept) |")
    print("|---|---|---|---|")
    for name, v in res["invariance"].items():
        print(f"| {name} | {_pct(v['nan_dropped'])} | {_pct(v['shuffled'])} | "
              f"{_pct(v['voxel_1cm'])} ({_pct(v['voxel_1cm_kept'])}) |")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=None, help="write the results as JSON")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        res = {"simulated": simulated(tmp)}
    res["lidar"] = lidar()
    res["azure_kinect"] = azure_kinect()
    res["invariance"] = invariance()
    res["airborne"] = airborne()
    print_tables(res)
    print_airborne(res["airborne"])
    if args.out:
        args.out.write_text(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
