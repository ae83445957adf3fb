"""Milliseconds of a frame's top-down map with free space from rays (``frame.draw_map``),
as a ``tt3d batch`` worker draws it (one engine thread), on the 10 distinct simulated
CamCube frames of bench/sequence.py's sequence. The tt3d measured is this checkout's: run
it from two checkouts, alternated, to compare revisions.

    .venv/bin/python bench/map_times.py [--repeats 3]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from sequence import make_sequence  # noqa: E402

from tt3d import io  # noqa: E402
from tt3d.frame import draw_map, process_frame  # noqa: E402
from tt3d.io.options import ReadOptions  # noqa: E402
from tt3d.params import MapOptions, ScoreParams  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    params, options = ScoreParams(threads=1), MapOptions()
    with tempfile.TemporaryDirectory() as tmp:
        seq = make_sequence(Path(tmp) / "seq.h5", 10)
        clouds = [io.load(seq, "hdf5", replace(ReadOptions(), index=k)) for k in range(10)]
    results = [process_frame(c, params).result for c in clouds]
    for c, r in zip(clouds, results):  # warm: kernels loaded
        draw_map(c, r, options)
    times = []
    for _ in range(args.repeats):
        for c, r in zip(clouds, results):
            t0 = time.perf_counter()
            draw_map(c, r, options)
            times.append(time.perf_counter() - t0)
    print(f"{ROOT}: draw_map median {1e3 * statistics.median(times):.2f} ms, fastest "
          f"{1e3 * min(times):.2f} ms ({len(times)} maps)")


if __name__ == "__main__":
    main()
