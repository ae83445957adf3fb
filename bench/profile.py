"""Where the time of a score goes: the 204 x 204 simulated CamCube frame, each engine step
timed alone (medians of 15 runs, all cores), for the radius methods (the former default
``--method slope`` and the paper's) and the whole default score (``terrain``, whose stages
``bench/run.py --profile`` lists).

    .venv/bin/python bench/profile.py
"""

import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tt3d.cloud import Cloud  # noqa: E402
from tt3d.engine import kdtree  # noqa: E402
from tt3d.engine.normals import radius_normals  # noqa: E402
from tt3d.engine.score import ball_std, score_cloud  # noqa: E402
from tt3d.params import ScoreParams  # noqa: E402
from tt3d.sim import simulate  # noqa: E402


def median_ms(fn, repeats=15):
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(times)


def main():
    cloud = Cloud.from_xyz(simulate(seed=0).xyz)
    r5 = ScoreParams(method="slope").radii_for(cloud.size)[0]
    r6, r12 = ScoreParams(method="paper").radii_for(cloud.size)
    pts = cloud.xyz[cloud.valid]
    pts = pts - pts.mean(axis=0)
    origin = -pts.mean(axis=0)
    tree = kdtree.build_tree(pts)
    ones = np.ones(len(pts))
    n6 = radius_normals(tree, origin, r6, 3)
    n12 = radius_normals(tree, origin, r12, 3)
    steps = {
        "k-d tree build": lambda: kdtree.build_tree(pts),
        "slope: c=5 PCA normals incl. ball sums": lambda: radius_normals(tree, origin, r5, 3),
        "slope: c=12 PCA normals incl. ball sums": lambda: radius_normals(tree, origin, r12,
                                                                          3),
        "whole slope score": lambda: score_cloud(cloud, ScoreParams(method="slope")),
        "whole default score (terrain)": lambda: score_cloud(cloud, ScoreParams()),
        "paper: c=6 ball sums of positions (10 sums)": lambda: kdtree.ball_moments(
            tree, tree.points, ones, r6),
        "paper: c=6 PCA normals incl. ball sums": lambda: radius_normals(tree, origin, r6, 3),
        "paper: c=6 ball std of normals (eq. 3, 7 sums)": lambda: ball_std(tree, n6, r6, 3),
        "paper: c=12 ball std of normals": lambda: ball_std(tree, n12, r12, 3),
        "whole paper score": lambda: score_cloud(cloud, ScoreParams(method="paper")),
    }
    print("| step | median ms |\n|---|---|")
    for name, fn in steps.items():
        print(f"| {name} | {median_ms(fn):.1f} |")
    counts = kdtree.ball_moments(tree, tree.points, ones, r6).count
    print(f"\n{len(pts)} valid points; r_6 = {r6:.3f} m holds {counts.mean():.0f} points on "
          f"average (max {counts.max():.0f})")


if __name__ == "__main__":
    main()
