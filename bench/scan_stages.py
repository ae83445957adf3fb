"""Where the default score of the RELLIS-3D OS1 scan spends its time: wall and CPU seconds
on one and two engine threads, and the milliseconds of the support's pieces (each function
timed by a wrapper around it; medians of ``--repeats`` warm runs). Needs ../shared/data.

    .venv/bin/python bench/scan_stages.py [--repeats 15]
"""

from __future__ import annotations

import argparse
import resource
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tt3d import io  # noqa: E402
from tt3d.engine import cells, support, terrain  # noqa: E402
from tt3d.engine.score import score_cloud  # noqa: E402
from tt3d.params import ScoreParams  # noqa: E402

SCAN = ROOT.parent / "shared" / "data" / "rellis3d_offroad" / "000104.bin"
#: (module, function) timed inside the score
PIECES = ((cells, "cube_order"), (support, "finest_cubes"), (support, "coarser_cubes"),
          (support, "neighbour_cubes"), (support, "blended_moments"),
          (terrain, "grown_support"), (terrain, "normals_and_slope"),
          (terrain, "ground_envelope"))


def timed(spent: dict, module, name: str) -> None:
    """Replace ``module.name`` by a wrapper adding its seconds to ``spent[name]``."""
    fn = getattr(module, name)

    def wrapper(*args, **kwargs):
        t0 = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            spent[name] = spent.get(name, 0.0) + time.perf_counter() - t0

    setattr(module, name, wrapper)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=15)
    args = parser.parse_args()
    if not SCAN.exists():
        sys.exit(f"{SCAN} not found (../shared/data)")
    cloud = io.load(SCAN)
    for threads in (1, 2):
        params = ScoreParams(threads=threads)
        score_cloud(cloud, params)  # warm: kernels loaded
        wall, cpu = [], []
        for _ in range(args.repeats):
            r0, t0 = resource.getrusage(resource.RUSAGE_SELF), time.perf_counter()
            score_cloud(cloud, params)
            wall.append(time.perf_counter() - t0)
            r1 = resource.getrusage(resource.RUSAGE_SELF)
            cpu.append(r1.ru_utime + r1.ru_stime - r0.ru_utime - r0.ru_stime)
        print(f"{threads} engine thread(s): wall {1e3 * statistics.median(wall):.1f} ms, "
              f"CPU {1e3 * statistics.median(cpu):.1f} ms (medians of {args.repeats})")
    spent: dict = {}
    spent_per_run = []
    for module, name in PIECES:
        timed(spent, module, name)
    params = ScoreParams(threads=2)
    for _ in range(args.repeats):
        spent.clear()
        score_cloud(cloud, params)
        spent_per_run.append(dict(spent))
    print("two threads, ms a run (medians; the support's pieces nest: grown_support holds "
          "the cubes and blended moments, blended_moments the neighbour lookups):")
    for _, name in PIECES:
        print(f"  {name:18} {1e3 * statistics.median(r[name] for r in spent_per_run):6.1f}")


if __name__ == "__main__":
    main()
