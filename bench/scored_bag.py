"""A recorded bag scored end to end into scored bags (issue 23): throughput, and the bags
read back with rosbags equal to the run's own results.

    .venv/bin/python bench/scored_bag.py --out bench/scored_bag.json   # also in `make bench`

The input: a ROS 1 bag of ``--frames`` PointCloud2 messages (x y z intensity float32) at
10 Hz, cycling through the KITTI and RELLIS-3D scans of ``../shared/data`` (skipped without
it), plus a tf-like chatter topic. Each run is ``tt3d batch BAG:/points -o OUT`` with
``--workers 2`` (ROS 1 ``.bag`` with ``--copy-topics``; ROS 2 MCAP without), timed on the
wall clock of the whole command; frames/s counts the frames over that time, bag writing
included. The check: every scored message's ``tt3d_score`` and ``tt3d_label`` equal the
results file's arrays for that frame, and each frame has its grid.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tt3d import io  # noqa: E402

SHARED = ROOT.parent / "shared" / "data"
SCANS = ("kitti/kitti_seq00_000000_patchworkpp.bin", "rellis3d_offroad/000104.bin",
         "kitti/kitti_000008_mmdet3d.bin", "rellis3d_offroad/vel000104.bin")


def write_input(path: Path, frames: int) -> None:
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC)
    t = ts.types
    clouds = []
    for rel in SCANS:
        c = io.load(SHARED / rel)
        xyz = c.xyz.reshape(-1, 3)[c.valid.reshape(-1)]
        inten = np.asarray(c.fields.get("intensity", np.zeros(c.shape)), np.float32)
        clouds.append(np.c_[xyz, inten.reshape(-1)[c.valid.reshape(-1)]].astype("<f4"))
    pf = t["sensor_msgs/msg/PointField"]
    fields = [pf(name=n, offset=4 * k, datatype=7, count=1)
              for k, n in enumerate(("x", "y", "z", "intensity"))]
    with Writer(path) as w:
        points = w.add_connection("/points", "sensor_msgs/msg/PointCloud2", typestore=ts)
        chatter = w.add_connection("/chatter", "std_msgs/msg/String", typestore=ts)
        for k in range(frames):
            a = clouds[k % len(clouds)]
            ns = 1_600_000_000 * 10**9 + k * 100_000_000
            head = t["std_msgs/msg/Header"](
                seq=k, stamp=t["builtin_interfaces/msg/Time"](sec=ns // 10**9,
                                                              nanosec=ns % 10**9),
                frame_id="lidar")
            msg = t["sensor_msgs/msg/PointCloud2"](
                header=head, height=1, width=len(a), fields=fields, is_bigendian=False,
                point_step=16, row_step=16 * len(a), data=np.frombuffer(a.tobytes(), np.uint8),
                is_dense=True)
            w.write(points, ns, ts.serialize_ros1(msg, "sensor_msgs/msg/PointCloud2"))
            w.write(chatter, ns + 1, ts.serialize_ros1(t["std_msgs/msg/String"](data=str(k)),
                                                       "std_msgs/msg/String"))


def check(bag: Path, results: Path, frames: int) -> dict:
    import h5py
    from rosbags.highlevel import AnyReader

    clouds = grids = 0
    mismatched = 0
    with h5py.File(results, "r") as f, AnyReader([bag]) as r:
        groups = {int(g.attrs["index"]): g for g in f["results"].values()}
        for conn, _, raw in r.messages():
            if conn.topic == "/points/tt3d/grid":
                grids += 1
            if conn.topic != "/points/tt3d":
                continue
            m = r.deserialize(raw, conn.msgtype)
            names = [x.name for x in m.fields]
            offs = {x.name: x.offset for x in m.fields}
            data = np.asarray(m.data, np.uint8).reshape(-1, m.point_step)
            score = data[:, offs["tt3d_score"]:offs["tt3d_score"] + 4].copy().view("<f4")[:, 0]
            label = data[:, offs["tt3d_label"]].view(np.int8)
            g = groups[clouds]
            ok = np.array_equal(score, g["score"][()].reshape(-1), equal_nan=True) and \
                np.array_equal(label, g["label"][()].reshape(-1))
            mismatched += not ok or "tt3d_step_m" not in names
            clouds += 1
    return {"clouds": clouds, "grids": grids, "frames": frames, "mismatched": mismatched}


def run(frames: int) -> dict:
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        bag = tmp / "run.bag"
        write_input(bag, frames)
        out["input_bytes"] = bag.stat().st_size
        for name, target, extra in (("ROS 1 (.bag, --copy-topics)", tmp / "scored.bag",
                                     ["--copy-topics"]),
                                    ("ROS 2 (MCAP)", tmp / "scored", ["--bag-storage", "mcap"])):
            cmd = [str(ROOT / ".venv" / "bin" / "tt3d"), "batch", f"{bag}:/points", "-o",
                   str(target), "--workers", "2", "-q", *extra]
            t0 = time.perf_counter()
            p = subprocess.run(cmd, capture_output=True, text=True)
            wall = time.perf_counter() - t0
            if p.returncode:
                raise SystemExit(f"{name}: {p.stderr}")
            results = target.with_name(target.name + ".tt3d.h5")
            out[name] = {"seconds": wall, "frames_per_second": frames / wall,
                         **check(target, results, frames)}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "scored_bag.json")
    ap.add_argument("--frames", type=int, default=100)
    args = ap.parse_args()
    if not all((SHARED / s).exists() for s in SCANS):
        print("no ../shared/data scans: skipped")
        return
    res = {"frames": args.frames, **run(args.frames)}
    args.out.write_text(json.dumps(res, indent=2) + "\n")
    print("| bag | frames | seconds | frames/s | scored clouds / grids | mismatched |")
    print("|---|---|---|---|---|---|")
    for name, m in res.items():
        if isinstance(m, dict):
            print(f"| {name} | {m['frames']} | {m['seconds']:.1f} | "
                  f"{m['frames_per_second']:.2f} | {m['clouds']} / {m['grids']} | "
                  f"{m['mismatched']} |")


if __name__ == "__main__":
    main()
