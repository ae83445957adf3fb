"""The ground fit beside the support, against the same score with the fit first (issue 26):
one process, the two alternated run by run, so that the machine's drift falls on both.

    .venv/bin/python bench/beside_ab.py [--clouds camcube_204x204,rellis_os1_scan] [--runs 40]

"beside" is the default score as it runs (``tt3d.engine.threads.beside``: the ground fit on
a thread of its own while the support is computed); "first" patches ``beside`` so that the
fit runs to its end before the support starts, as the score did before. Prints the median
and fastest milliseconds of each. The clouds are bench/run.py's.
"""

from __future__ import annotations

import argparse
import contextlib
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

import run  # noqa: E402

import tt3d.engine.score as engine_score  # noqa: E402
from tt3d.params import ScoreParams  # noqa: E402


@contextlib.contextmanager
def first(fn, *args):
    """``threads.beside`` as the score was before: ``fn`` runs to its end first."""
    value = fn(*args)
    yield lambda: value


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--clouds", default="camcube_204x204,rellis_os1_scan")
    parser.add_argument("--runs", type=int, default=40)
    args = parser.parse_args()
    beside = engine_score.beside
    for name in args.clouds.split(","):
        cloud, params = run.make_cloud(name), ScoreParams()
        engine_score.score_cloud(cloud, params)  # warm: kernels loaded
        times = {"first": [], "beside": []}
        for i in range(args.runs):
            mode = "first" if i % 2 else "beside"
            engine_score.beside = first if mode == "first" else beside
            t0 = time.perf_counter()
            engine_score.score_cloud(cloud, params)
            times[mode].append(time.perf_counter() - t0)
        engine_score.beside = beside
        print(name, " ".join(f"{mode}: median {1e3 * statistics.median(v):.1f} ms, fastest "
                             f"{1e3 * min(v):.1f} ms" for mode, v in times.items()))


if __name__ == "__main__":
    main()
