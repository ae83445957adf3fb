"""tt3d benchmark: medians of the full score and its stages, with the peers measured in the
same run (Open3D's normals on the frame, Patchwork++ on the lidar scan). Each cloud runs in a
child process so its peak memory is its own.

    .venv/bin/python bench/run.py --out bench/results.json [--profile] [--no-sweeps]

Writes JSON (cloud, stage, median, min, max seconds, repeats, peak memory, workers, machine)
and prints a table, the ratios to the peers, and issue 26's goals as a markdown table (each
case's median, its goal, met or not, the peer in this run). ``--profile`` prints each case's
stage shares. The lidar scan (RELLIS-3D OS1 000104) needs ../shared/data; without it the row
is skipped. The 60-frame sequence row is ``tt3d batch --workers 2`` over bench/sequence.py's
sequence (its frames/s as batch reports it: the scoring loop, the workers' start-up inside);
bench/sequence.py measures long sequences, memory and resume. The first-run row is one run of
bench/compile_times.py's child (empty numba cache). Speed is measured here, never asserted in
tests.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
SCAN = ROOT.parent / "shared" / "data" / "rellis3d_offroad" / "000104.bin"

CLOUDS = {
    "camcube_204x204": "simulated CamCube frame, organized 204 x 204 (default scene, seed 0)",
    "rellis_os1_scan": "RELLIS-3D OS1-64 scan 000104, 64 x 2048 (131,072 points; "
                       "../shared/data)",
    "vga_640x480": "simulated 640 x 480 organized frame, same scene and pose",
    "terrain_1M": "1,000,000 unorganized points, random 20 x 20 m terrain patch with obstacles",
}
FULL = "full score (default: --method terrain)"
PAPER = "full score, --method paper"
PATCHWORK = "Patchwork++ estimateGround (default parameters)"
PROCESS = "process: tt3d score frame.npy -o out.npz --no-map"
BATCH_FRAMES = 60
BATCH = f"batch: {BATCH_FRAMES} frames, tt3d batch --workers 2 (seconds of its loop)"
FIRST_RUN = "first run: score of the demo frame, empty numba cache (compile helper on)"
#: issue 26's goals: (case, cloud, stage, goal seconds, the peer's stage in this run)
GOALS = (
    ("204 x 204 CamCube frame", "camcube_204x204", FULL, 0.040, "Open3D estimate_normals "
     "radius"),
    ("131,072-point lidar scan (RELLIS OS1)", "rellis_os1_scan", FULL, 0.100, PATCHWORK),
    ("10^6 unorganized points", "terrain_1M", FULL, 1.5, None),
    ("`--method paper`, 10^6 points", "terrain_1M", PAPER, 4.0, None),
    ("`tt3d score f.npy -o o.npz` whole process", "camcube_204x204", PROCESS, 0.6, None),
    (f"a {BATCH_FRAMES}-frame 204 x 204 sequence, `tt3d batch --workers 2` (25 frames/s)",
     "camcube_sequence", BATCH, BATCH_FRAMES / 25, None),
    ("first run after `pip install`", "camcube_204x204", FIRST_RUN, 10.0, None),
)


def make_cloud(name: str):
    import numpy as np

    from tt3d.cloud import Cloud
    from tt3d.sim import Camera, simulate

    if name == "camcube_204x204":
        return Cloud.from_xyz(simulate(seed=0).xyz)
    if name == "vga_640x480":
        return Cloud.from_xyz(simulate(camera=Camera(width=640, height=480), seed=0).xyz)
    if name == "rellis_os1_scan":
        from tt3d import io

        return io.load(SCAN)
    if name == "terrain_1M":
        rng = np.random.default_rng(0)
        n = 1_000_000
        xy = rng.uniform(-10, 10, (n, 2))
        z = 0.1 * np.sin(0.5 * xy[:, 0]) * np.cos(0.4 * xy[:, 1]) + 0.01 * rng.normal(size=n)
        for cx, cy, r, h in rng.uniform([-8, -8, 0.3, 0.3], [8, 8, 1.2, 1.5], (12, 4)):
            inside = (xy[:, 0] - cx) ** 2 + (xy[:, 1] - cy) ** 2 < r * r
            z[inside] += h * np.sqrt(1 - ((xy[inside, 0] - cx) ** 2 + (xy[inside, 1] - cy) ** 2)
                                     / (r * r))
        return Cloud.from_xyz(np.c_[xy, z], origin=[0.0, 0.0, 2.0])
    raise KeyError(name)


def _time(fn, repeats):
    fn()  # warm-up: compiled kernels load, caches fill
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out


def run_cloud(name: str, repeats: int, workers: int) -> list[dict]:
    import numpy as np

    from tt3d.engine.score import score_cloud
    from tt3d.params import ScoreParams

    cloud = make_cloud(name)
    rows = []

    def row(stage, times, **extra):
        rows.append({"cloud": name, "stage": stage, "median_s": statistics.median(times),
                     "min_s": min(times), "max_s": max(times), "repeats": len(times),
                     "workers": workers, **extra})

    configs = {"default": ScoreParams(threads=workers),
               "paper": ScoreParams(method="paper", threads=workers),
               "paper-base": ScoreParams(method="paper", normals="base", threads=workers)}
    if name == "rellis_os1_scan":  # the paper's radius rule gives one-ring balls on lidar
        configs = {"default": configs["default"]}
    labels = {"default": "full score (default: --method terrain)",
              "paper": "full score, --method paper",
              "paper-base": "full score, --method paper --normals base"}
    for mode, params in configs.items():
        stages: dict[str, list[float]] = {}

        def once(params=params, stages=stages):
            r = score_cloud(cloud, params)
            for k, v in r.timings.items():
                stages.setdefault(k, []).append(v)

        times = _time(once, repeats)
        row(labels[mode], times, points=cloud.size)
        for k, v in stages.items():
            row(f"  {mode}: {k}", v[1:])
    if name == "camcube_204x204":
        import open3d as o3d

        pts = cloud.xyz[cloud.valid]
        r6 = ScoreParams(method="paper").radii_for(cloud.size)[0]
        pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.ascontiguousarray(pts)))
        for stage, param in ((f"Open3D estimate_normals radius r_6 = {r6:.3f} m",
                              o3d.geometry.KDTreeSearchParamRadius(r6)),
                             ("Open3D estimate_normals KNN-30",
                              o3d.geometry.KDTreeSearchParamKNN(30))):
            row(stage, _time(lambda p=param: pc.estimate_normals(p),
                             max(3, repeats // 3) if "radius" in stage else repeats))
    if name == "rellis_os1_scan":
        peer = patchworkpp_times(cloud.xyz[cloud.valid], repeats)
        if peer is not None:
            row(PATCHWORK, peer)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    for r in rows:
        r["peak_mb"] = round(peak, 1)
    return rows


def patchworkpp_times(xyz: np.ndarray, repeats: int) -> list[float] | None:
    """Seconds of Patchwork++'s ground segmentation of (N, 3) points, ``repeats`` warm runs
    (None without pypatchworkpp). Its console lines go to stderr: stdout carries the JSON."""
    try:
        import pypatchworkpp
    except ImportError:
        print("pypatchworkpp not installed (pip install '.[bench]'): Patchwork++ skipped",
              file=sys.stderr)
        return None
    pts = np.c_[xyz, np.zeros(len(xyz))].astype(np.float64)
    sys.stdout.flush()
    saved = os.dup(1)
    os.dup2(2, 1)  # the C++ library prints to the process's stdout
    try:
        pp = pypatchworkpp.patchworkpp(pypatchworkpp.Parameters())
        return _time(lambda: pp.estimateGround(pts), repeats)
    finally:
        os.dup2(saved, 1)
        os.close(saved)


def run_startup(repeats: int) -> list[dict]:
    """Whole processes, as a shell loop calling tt3d once per frame would see them."""
    import tempfile

    import numpy as np

    from tt3d.sim import simulate

    tt3d = str(Path(sys.executable).with_name("tt3d"))
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        frame = Path(tmp) / "frame.npy"
        np.save(frame, simulate(seed=0).xyz)
        cases = {
            "tt3d --help": [tt3d, "--help"],
            "tt3d score frame.npy -o out.npz --no-map": [
                tt3d, "score", str(frame), "-o", str(Path(tmp) / "o.npz"), "--no-map",
                "--force", "-q"],
            "tt3d score frame.npy (PLY + map, the defaults)": [
                tt3d, "score", str(frame), "--force", "-q"],
        }
        for stage, cmd in cases.items():
            subprocess.run(cmd, capture_output=True, check=True)  # warm the file cache
            times = []
            for _ in range(repeats):
                t0 = time.perf_counter()
                subprocess.run(cmd, capture_output=True, check=True)
                times.append(time.perf_counter() - t0)
            rows.append({"cloud": "camcube_204x204", "stage": f"process: {stage}",
                         "median_s": statistics.median(times), "min_s": min(times),
                         "max_s": max(times), "repeats": repeats, "workers": 0,
                         "peak_mb": None})
    return rows


def run_batch(repeats: int) -> list[dict]:
    """``tt3d batch --workers 2`` over a BATCH_FRAMES-frame sequence (bench/sequence.py's):
    the seconds of its scoring loop as it reports them, and its frames/s."""
    import tempfile

    from sequence import TT3D, make_sequence

    with tempfile.TemporaryDirectory() as tmp:
        seq = make_sequence(Path(tmp) / "seq.h5", BATCH_FRAMES)
        cmd = TT3D + ["batch", str(seq), "-o", str(Path(tmp) / "o.h5"), "--workers", "2",
                      "--json", "-q", "--force"]
        seconds = []
        for _ in range(repeats):
            run = subprocess.run(cmd, capture_output=True, text=True, check=True)
            seconds.append(json.loads(run.stdout)["seconds"])
    med = statistics.median(seconds)
    return [{"cloud": "camcube_sequence", "stage": BATCH, "median_s": med,
             "min_s": min(seconds), "max_s": max(seconds), "repeats": repeats, "workers": 2,
             "frames_per_second": BATCH_FRAMES / med, "peak_mb": None}]


def run_first() -> list[dict]:
    """One first run with an empty numba cache (bench/compile_times.py's child)."""
    from compile_times import first_run

    run = first_run(True)
    s = run["first_run_s"]
    return [{"cloud": "camcube_204x204", "stage": FIRST_RUN, "median_s": s, "min_s": s,
             "max_s": s, "repeats": 1, "workers": 0, "told": bool(run["told"]),
             "peak_mb": None}]


def run_sweeps(workers: int) -> dict:
    """Time against N (same scene, finer frames) and against the radius (one frame)."""
    import numpy as np

    from tt3d.cloud import Cloud
    from tt3d.engine import kdtree
    from tt3d.engine.score import ball_std, score_cloud
    from tt3d.engine.threads import engine_threads
    from tt3d.params import ScoreParams
    from tt3d.sim import Camera, simulate

    by_n = []
    for side in (102, 144, 204, 288, 408, 576):
        cloud = Cloud.from_xyz(simulate(camera=Camera(width=side, height=side), seed=0).xyz)
        for mode in ("slope", "paper"):
            def once(cloud=cloud, mode=mode):
                score_cloud(cloud, ScoreParams(method=mode, threads=workers))

            times = _time(once, 3)
            by_n.append({"side": side, "points": int(cloud.valid.sum()), "method": mode,
                         "median_s": statistics.median(times)})
    cloud = Cloud.from_xyz(simulate(seed=0).xyz)
    pts = cloud.xyz[cloud.valid]
    pts = pts - pts.mean(axis=0)
    tree = kdtree.build_tree(pts)
    normals = np.tile([0.0, -1.0, 0.0], (len(pts), 1))
    normals += 0.05 * np.random.default_rng(0).normal(size=normals.shape)
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    by_r = []
    for r in np.geomspace(0.02, 30.0, 16):
        with engine_threads(workers or os.cpu_count()):
            times = _time(lambda r=r: ball_std(tree, normals, r, 3), 3)
        counts = kdtree.ball_moments(tree, pts, np.ones(len(pts)), r).count
        by_r.append({"radius_m": float(r), "median_s": statistics.median(times),
                     "mean_ball_fraction": float(counts.mean() / len(pts))})
    return {"time_vs_n": by_n, "time_vs_radius": by_r}


def plot_sweeps(sweeps: dict, folder: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder.mkdir(parents=True, exist_ok=True)
    out = []
    fig, ax = plt.subplots(figsize=(6, 4))
    for mode, marker in (("slope", "o"), ("paper", "s")):
        rows = [r for r in sweeps["time_vs_n"] if r["method"] == mode]
        ax.loglog([r["points"] for r in rows], [r["median_s"] for r in rows], marker + "-",
                  label=f"full score, --method {mode}" + (" (default)" if mode == "slope"
                                                          else ""))
    rows = [r for r in sweeps["time_vs_n"] if r["method"] == "slope"]
    n0, t0 = rows[0]["points"], rows[0]["median_s"]
    ns = np.array([r["points"] for r in rows])
    ax.loglog(ns, t0 * ns / n0, "k:", label="linear in N")
    ax.set_xlabel("valid points (simulated CamCube scene, finer frames)")
    ax.set_ylabel("seconds (median)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    out.append(folder / "perf_vs_n.png")
    fig.savefig(out[-1], dpi=110)
    fig, ax = plt.subplots(figsize=(6, 4))
    rows = sweeps["time_vs_radius"]
    ax.semilogx([r["radius_m"] for r in rows], [1e3 * r["median_s"] for r in rows], "o-",
                label="eq. 3 at one radius (ms)")
    ax.set_xlabel("radius, m (204 x 204 frame)")
    ax.set_ylabel("milliseconds (median)")
    ax2 = ax.twinx()
    ax2.semilogx([r["radius_m"] for r in rows], [100 * r["mean_ball_fraction"] for r in rows],
                 "r--", label="mean ball / cloud (%)")
    ax2.set_ylabel("mean ball size, % of the cloud", color="r")
    for c in (6, 12):
        ax.axvline(2 ** c / 204, color="grey", lw=0.8)
        ax.text(2 ** c / 204, ax.get_ylim()[1] * 0.95, f" r_{c}", color="grey")
    ax.grid(True, which="both", alpha=0.3)
    fig.legend(loc="upper left", bbox_to_anchor=(0.12, 0.88))
    fig.tight_layout()
    out.append(folder / "perf_vs_radius.png")
    fig.savefig(out[-1], dpi=110)
    return out


def ratios(rows: list[dict]) -> list[str]:
    """The issue's ratios, from medians measured in this run."""
    med = {(r["cloud"], r["stage"]): r["median_s"] for r in rows}
    cam = "camcube_204x204"
    full = med.get((cam, "full score (default: --method terrain)"))
    paper = med.get((cam, "full score, --method paper"))
    base = med.get((cam, "full score, --method paper --normals base"))
    o3d_r = next((v for (c, s), v in med.items() if c == cam and "radius r_6" in s), None)
    o3d_k = med.get((cam, "Open3D estimate_normals KNN-30"))
    out = []
    if full and o3d_r:
        out.append(f"ratio: Open3D radius-r_6 normals / tt3d full default score = "
                   f"{o3d_r / full:.1f} (target >= 30)")
    if full and o3d_k:
        out.append(f"ratio: tt3d full default score / Open3D KNN-30 normals = "
                   f"{full / o3d_k:.2f} (target <= 1)")
    if paper and base:
        out.append(f"ratio: paper --normals scale / --normals base = {paper / base:.2f}")
    if full and o3d_r and paper:
        out.append(f"ratio: Open3D radius-r_6 normals / tt3d --method paper = "
                   f"{o3d_r / paper:.1f}")
    return out


def goals_table(rows: list[dict]) -> list[str]:
    """Issue 26's goals against this run's medians: markdown lines."""
    med = {(r["cloud"], r["stage"]): r["median_s"] for r in rows}
    out = ["| case | tt3d (median s) | goal (s) | met | peer, same run (median s) | "
           "tt3d / peer |", "|---|---|---|---|---|---|"]
    for case, cloud, stage, goal, peer in GOALS:
        mine = med.get((cloud, stage))
        if mine is None:
            continue
        theirs = next(((s, v) for (c, s), v in med.items()
                       if peer and c == cloud and s.startswith(peer)), None)
        peer_cell = f"{theirs[0]}: {theirs[1]:.4f}" if theirs else "-"
        ratio = f"{mine / theirs[1]:.2f}" if theirs else "-"
        out.append(f"| {case} | {mine:.4f} | {goal:g} | {'yes' if mine <= goal else 'no'} | "
                   f"{peer_cell} | {ratio} |")
    return out


def stage_profile(rows: list[dict]) -> list[str]:
    """Each case's stages as shares of its full score's median."""
    out = []
    full = {(r["cloud"], r["stage"]): r["median_s"] for r in rows
            if r["stage"].startswith("full score")}
    modes = {"default": FULL, "paper": PAPER,
             "paper-base": "full score, --method paper --normals base"}
    for r in rows:
        stage = r["stage"].strip()
        mode, _, part = stage.partition(": ")
        total = full.get((r["cloud"], modes.get(mode, "")))
        if part and total and r["stage"].startswith("  "):
            out.append(f"profile: {r['cloud']:16} {mode:10} {part:10} "
                       f"{100 * r['median_s'] / total:5.1f} %")
    return out


def machine() -> dict:
    model = platform.processor()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"cpu": model, "cores": os.cpu_count(), "python": platform.python_version(),
            "platform": platform.platform()}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "bench" / "results.json"))
    ap.add_argument("--clouds", default=",".join(CLOUDS))
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--workers", type=int, default=0)
    ap.add_argument("--no-sweeps", action="store_true", help="skip time against N and radius")
    ap.add_argument("--profile", action="store_true",
                    help="print each case's stage shares of its full score")
    ap.add_argument("--plots", default=str(ROOT / "docs" / "images"),
                    help="folder for the sweep plots")
    ap.add_argument("--child", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        if args.child == "sweeps":
            print(json.dumps(run_sweeps(args.workers)))
        elif args.child == "startup":
            print(json.dumps(run_startup(args.repeats)))
        elif args.child == "batch":
            print(json.dumps(run_batch(args.repeats)))
        elif args.child == "first":
            print(json.dumps(run_first()))
        else:
            print(json.dumps(run_cloud(args.child, args.repeats, args.workers)))
        return
    def child(name, reps):
        t0 = time.time()
        run = subprocess.run([sys.executable, __file__, "--child", name, "--repeats",
                              str(reps), "--workers", str(args.workers)],
                             capture_output=True, text=True)
        if run.returncode:
            sys.exit(f"bench: {name} failed:\n{run.stderr}")
        print(f"# {name}: {time.time() - t0:.0f} s", file=sys.stderr)
        return json.loads(run.stdout)

    rows = []
    for name in args.clouds.split(","):
        if name == "rellis_os1_scan" and not SCAN.exists():
            print(f"# {name}: skipped ({SCAN} not found)", file=sys.stderr)
            continue
        rows += child(name, args.repeats if name != "terrain_1M" else max(3, args.repeats // 5))
    rows += child("startup", max(3, args.repeats // 3))
    rows += child("batch", 3)
    rows += child("first", 1)
    result = {"machine": machine(), "clouds": CLOUDS, "rows": rows}
    if not args.no_sweeps:
        result["sweeps"] = child("sweeps", 3)
        for p in plot_sweeps(result["sweeps"], Path(args.plots)):
            print(f"# wrote {p}", file=sys.stderr)
    Path(args.out).write_text(json.dumps(result, indent=1) + "\n")
    print(f"{'cloud':17} {'stage':52} {'median s':>9} {'min':>8} {'max':>8} {'peak MB':>8}")
    for r in rows:
        peak = "" if r["peak_mb"] is None else f"{r['peak_mb']:.0f}"
        print(f"{r['cloud']:17} {r['stage']:52} {r['median_s']:9.4f} {r['min_s']:8.4f} "
              f"{r['max_s']:8.4f} {peak:>8}")
    for line in ratios(rows):
        print(line)
    if args.profile:
        for line in stage_profile(rows):
            print(line)
    print("\nissue 26's goals, this run:")
    for line in goals_table(rows):
        print(line)
    print(f"machine: {result['machine']['cpu']}, {result['machine']['cores']} cores; "
          f"wrote {args.out}")


if __name__ == "__main__":
    main()
