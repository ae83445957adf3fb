"""tt3d benchmark: medians of the full score and its stages, with Open3D references measured
in the same run. Each cloud runs in a child process so its peak memory is its own.

    .venv/bin/python bench/run.py --out bench/results.json [--quick]

Writes JSON (cloud, stage, median, min, max seconds, repeats, peak memory, workers, machine)
and prints a table. Speed is measured here, never asserted in tests.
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

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

CLOUDS = {
    "camcube_204x204": "simulated CamCube frame, organized 204 x 204 (default scene, seed 0)",
    "vga_640x480": "simulated 640 x 480 organized frame, same scene and pose",
    "terrain_1M": "1,000,000 unorganized points, random 20 x 20 m terrain patch with obstacles",
}


def make_cloud(name: str):
    import numpy as np

    from tt3d.cloud import Cloud
    from tt3d.sim import Camera, simulate

    if name == "camcube_204x204":
        return Cloud.from_xyz(simulate(seed=0).xyz)
    if name == "vga_640x480":
        return Cloud.from_xyz(simulate(camera=Camera(width=640, height=480), seed=0).xyz)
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

    for mode in ("scale", "base"):
        params = ScoreParams(normals=mode, workers=workers)
        stages: dict[str, list[float]] = {}

        def once(params=params, stages=stages):
            r = score_cloud(cloud, params)
            for k, v in r.timings.items():
                stages.setdefault(k, []).append(v)

        times = _time(once, repeats)
        label = "full score" + (" (default)" if mode == "scale" else "")
        row(f"{label}, --normals {mode}", times, points=cloud.size)
        for k, v in stages.items():
            row(f"  {mode}: {k}", v[1:])
    if name == "camcube_204x204":
        import open3d as o3d

        pts = cloud.xyz[cloud.valid]
        r6 = ScoreParams().radii_for(cloud.size)[0]
        pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.ascontiguousarray(pts)))
        for stage, param in ((f"Open3D estimate_normals radius r_6 = {r6:.3f} m",
                              o3d.geometry.KDTreeSearchParamRadius(r6)),
                             ("Open3D estimate_normals KNN-30",
                              o3d.geometry.KDTreeSearchParamKNN(30))):
            row(stage, _time(lambda p=param: pc.estimate_normals(p),
                             max(3, repeats // 3) if "radius" in stage else repeats))
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    for r in rows:
        r["peak_mb"] = round(peak, 1)
    return rows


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
    ap.add_argument("--child", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        print(json.dumps(run_cloud(args.child, args.repeats, args.workers)))
        return
    rows = []
    for name in args.clouds.split(","):
        reps = args.repeats if name != "terrain_1M" else max(3, args.repeats // 5)
        t0 = time.time()
        child = subprocess.run([sys.executable, __file__, "--child", name, "--repeats",
                                str(reps), "--workers", str(args.workers)],
                               capture_output=True, text=True)
        if child.returncode:
            sys.exit(f"bench: {name} failed:\n{child.stderr}")
        rows += json.loads(child.stdout)
        print(f"# {name}: {time.time() - t0:.0f} s", file=sys.stderr)
    result = {"machine": machine(), "clouds": CLOUDS, "rows": rows}
    Path(args.out).write_text(json.dumps(result, indent=1) + "\n")
    print(f"{'cloud':17} {'stage':52} {'median s':>9} {'min':>8} {'max':>8} {'peak MB':>8}")
    for r in rows:
        print(f"{r['cloud']:17} {r['stage']:52} {r['median_s']:9.4f} {r['min_s']:8.4f} "
              f"{r['max_s']:8.4f} {r['peak_mb']:8.0f}")
    print(f"machine: {result['machine']['cpu']}, {result['machine']['cores']} cores; "
          f"wrote {args.out}")


if __name__ == "__main__":
    main()
