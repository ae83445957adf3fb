"""What the visible-ground rule (tt3d.engine.visible) costs: the step envelope of the demo
frame and of the RELLIS-3D OS1 scan with the sensor (the rule on) and without it (off),
alternated in one process, medians of ``--repeats`` warm runs; and how many returns it
drops. Needs ../shared/data for the scan (the demo frame alone without it).

    .venv/bin/python bench/visible_ab.py [--repeats 40] [--out bench/visible_ab.json]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tt3d import io  # noqa: E402
from tt3d.cloud import where_valid  # noqa: E402
from tt3d.engine import terrain, visible  # noqa: E402
from tt3d.engine.whole import WholeCloud, ground_rise  # noqa: E402
from tt3d.params import ScoreParams  # noqa: E402

CLOUDS = {"demo frame (204 x 204)": ROOT / "data" / "camcube_container.pcd",
          "RELLIS-3D OS1 scan": ROOT.parent / "shared" / "data" / "rellis3d_offroad"
          / "000104.bin"}


def case(path: Path, repeats: int) -> dict:
    cloud = io.load(path)
    pts = where_valid(cloud.xyz, cloud.valid)
    whole = WholeCloud.of(pts, cloud.origin, cloud.size, ScoreParams())
    centred = pts - whole.centre
    args = (centred, whole.up, terrain.CELL, terrain.REACH, ground_rise(), whole.anchor)
    dropped = {}
    real = visible.seen_through

    def counting(*a):
        out = real(*a)
        dropped["n"] = int(out.sum())
        return out

    visible.seen_through = counting
    times = {"off": [], "on": []}
    for _ in range(3):  # warm
        terrain.ground_envelope(*args, whole.sensor)
    for _ in range(repeats):
        for name, sensor in (("off", None), ("on", whole.sensor)):
            t0 = time.perf_counter()
            terrain.ground_envelope(*args, sensor)
            times[name].append(time.perf_counter() - t0)
    visible.seen_through = real
    off, on = (statistics.median(times[k]) * 1e3 for k in ("off", "on"))
    return {"points": int(len(pts)), "envelope_ms_off": off, "envelope_ms_on": on,
            "added_ms": on - off, "dropped": dropped.get("n", 0)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=40)
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    res = {name: case(p, args.repeats) for name, p in CLOUDS.items() if p.exists()}
    for name, r in res.items():
        print(f"{name}: {r['points']} points, envelope {r['envelope_ms_off']:.2f} ms -> "
              f"{r['envelope_ms_on']:.2f} ms (+{r['added_ms']:.2f} ms), "
              f"{r['dropped']} returns seen through the ground")
    if args.out:
        args.out.write_text(json.dumps(res, indent=1))


if __name__ == "__main__":
    np.seterr(all="ignore")
    main()
