"""Sequence throughput of tt3d batch, its memory, and kill + resume at scale.

    .venv/bin/python bench/sequence.py --out bench/sequence.json [--frames 1000] [--long 2000]

Frames: 10 distinct simulated CamCube frames (204 x 204, container_rocks scene, ToF
artefacts, the camera driving 5 cm a frame) repeated to the sequence length; every frame is
scored from scratch. Measured, each as one `tt3d batch` process:

- frames/s with --workers 1 and --workers 2 over ``--frames`` frames (wall time of the
  scoring loop, as batch reports it, and of the whole command with start-up);
- peak memory (the sum of RSS over the client and its workers, sampled every 20 ms) for 100
  and for ``--long`` frames: bounded memory means about the same;
- the ``--long`` run again with SIGKILLs at random moments, each followed by --resume, and
  one deliberately corrupted frame among the inputs; the final file must equal the
  uninterrupted run's (every dataset and every attribute but timings);
- the 100-frame run through a Dask LocalCluster (2 workers x 1 thread): results equal.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
TT3D = [sys.executable, "-m", "tt3d"]


def make_sequence(path: Path, frames: int, distinct: int = 10) -> Path:
    from tt3d import sim
    from tt3d.camera import camera_yaml
    from tt3d.io import h5seq

    spec = sim.load_spec(ROOT / "data" / "scenes" / "container_rocks.yaml")
    base = [f.distance for f, _ in sim.simulate_sequence(spec, distinct, 0.05)]
    dist = np.stack([np.nan_to_num(base[k % distinct]) for k in range(frames)]).astype("f4")
    h5seq.write_sequence(path, distance=dist, camera_text=camera_yaml(spec.camera.model()),
                         timestamp=0.1 * np.arange(frames), force=True)
    return path


def run(cmd: list[str], kill_after: float | None = None) -> dict:
    """Run a tt3d command, sampling the RSS of its process tree; optionally SIGKILL the
    tree after ``kill_after`` seconds."""
    import psutil

    t0 = time.perf_counter()
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         start_new_session=True)
    proc = psutil.Process(p.pid)
    peak = peak_client = 0
    while p.poll() is None:
        try:
            client = proc.memory_info().rss
            total = client + sum(c.memory_info().rss for c in proc.children(recursive=True))
            peak, peak_client = max(peak, total), max(peak_client, client)
        except psutil.Error:
            pass
        if kill_after is not None and time.perf_counter() - t0 > kill_after:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
            break
        time.sleep(0.02)
    out, err = p.communicate()
    rec = {"returncode": p.returncode, "wall_s": time.perf_counter() - t0,
           "peak_rss_mb": peak / 2**20, "peak_client_rss_mb": peak_client / 2**20}
    if out.strip().startswith("{"):
        rec["record"] = json.loads(out)
    elif p.returncode not in (0, 1, -9):
        sys.exit(f"bench: {' '.join(cmd)} failed:\n{err}")
    return rec


def batch(seq, out, workers, extra=()):
    return run(TT3D + ["batch", *map(str, seq), "-o", str(out), "--workers", str(workers),
                       "--json", "-q", "--force", *extra])


def same(a: Path, b: Path) -> bool:
    from tests.test_batch import assert_same, frames_of

    try:
        assert_same(frames_of(a), frames_of(b))
        return True
    except AssertionError as e:
        print(f"# differ: {e}", file=sys.stderr)
        return False


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "bench" / "sequence.json"))
    ap.add_argument("--frames", type=int, default=1000)
    ap.add_argument("--long", type=int, default=2000)
    ap.add_argument("--kills", type=int, default=3)
    args = ap.parse_args()
    res: dict = {"frames": args.frames, "long": args.long}
    with tempfile.TemporaryDirectory(prefix="tt3d-bench-") as tmp:
        tmp = Path(tmp)
        t0 = time.time()
        seqs = {n: make_sequence(tmp / f"seq{n}.h5", n) for n in {100, args.frames, args.long}}
        print(f"# sequences made in {time.time() - t0:.0f} s", file=sys.stderr)
        for w in (1, 2):
            r = batch([seqs[args.frames]], tmp / f"w{w}.h5", w)
            rec = r.pop("record")
            r |= {"frames_per_second": rec["frames_per_second"], "loop_s": rec["seconds"],
                  "frames_per_second_with_startup": args.frames / r["wall_s"]}
            res[f"workers_{w}"] = r
            print(f"# workers {w}: {r['frames_per_second']:.1f} frames/s, peak "
                  f"{r['peak_rss_mb']:.0f} MB", file=sys.stderr)
        res["results_equal_workers_1_2"] = same(tmp / "w1.h5", tmp / "w2.h5")
        res["ratio_workers_2_over_1"] = (res["workers_2"]["frames_per_second"]
                                         / res["workers_1"]["frames_per_second"])

        corrupt = tmp / "corrupt.npy"
        corrupt.write_bytes(b"\x93NUMPY this frame was damaged on the way")
        for n in (100, args.long):
            r = batch([seqs[n], corrupt], tmp / f"m{n}.h5", 2)
            rec = r.pop("record")
            r |= {"failed": rec["failed"], "scored": rec["scored"],
                  "frames_per_second": rec["frames_per_second"]}
            res[f"memory_{n}"] = r
            print(f"# {n}+1 frames: peak {r['peak_rss_mb']:.0f} MB (client "
                  f"{r['peak_client_rss_mb']:.0f} MB), exit {r['returncode']}, "
                  f"{r['failed']} failed", file=sys.stderr)

        # kill + resume on the long run
        rng = np.random.default_rng(1)
        out = tmp / "killed.h5"
        cmd = TT3D + ["batch", str(seqs[args.long]), str(corrupt), "-o", str(out),
                      "--workers", "2", "--json", "-q"]
        expected = res[f"memory_{args.long}"]["wall_s"]
        kills = []
        for k in range(args.kills):
            at = float(rng.uniform(0.15, 0.85) * expected / args.kills) + 2.0
            r = run(cmd + (["--resume"] if k else ["--force"]), kill_after=at)
            import h5py

            with h5py.File(out, "r") as f:
                held = len(f["results"])
            kills.append({"killed_after_s": at, "returncode": r["returncode"],
                          "frames_in_file": held})
            print(f"# kill {k}: after {at:.1f} s, the file opens with {held} frames",
                  file=sys.stderr)
        r = run(cmd + ["--resume"])
        rec = r.get("record", {})
        res["kill_resume"] = {"kills": kills, "final_returncode": r["returncode"],
                              "resumed_skipped": rec.get("skipped"),
                              "equal_to_uninterrupted": same(out, tmp / f"m{args.long}.h5")}
        print(f"# kill+resume equal: {res['kill_resume']['equal_to_uninterrupted']}",
              file=sys.stderr)

        # Dask
        try:
            from distributed import LocalCluster
        except ImportError:
            LocalCluster = None
        if LocalCluster is not None:
            with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                              dashboard_address=None) as cluster:
                r = batch([seqs[100], corrupt], tmp / "dask.h5", 0,
                          ["--scheduler", cluster.scheduler_address])
            rec = r.pop("record")
            r |= {"frames_per_second": rec["frames_per_second"],
                  "equal_to_local": same(tmp / "dask.h5", tmp / "m100.h5")}
            res["dask_local_cluster_100"] = r
            print(f"# dask: {r['frames_per_second']:.1f} frames/s, equal "
                  f"{r['equal_to_local']}", file=sys.stderr)
    Path(args.out).write_text(json.dumps(res, indent=1) + "\n")
    print(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
