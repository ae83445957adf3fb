"""What each ToF cleaning step does to false obstacles at shadow edges and at long range:
simulated CamCube frames with every artefact on (tt3d.sim, artefacts=True: mixed pixels at
depth steps, amplitude-dependent noise, dropouts, range wrap-around), read back through
tt3d's own ToF loader (an NPZ frame + camera file) with each cleaning step, then scored with
the default method.

    .venv/bin/python bench/cleaning.py

Rates are over the pixels of the raw frame: a pixel that cleaning removes is no longer a
false obstacle (it becomes unknown). Prints a markdown table (docs/formats.md quotes it).
"""

import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tt3d import io  # noqa: E402
from tt3d.camera import camera_yaml  # noqa: E402
from tt3d.engine.score import score_cloud  # noqa: E402
from tt3d.evaluate import shadow_edges  # noqa: E402
from tt3d.io.options import ReadOptions  # noqa: E402
from tt3d.params import ScoreParams  # noqa: E402
from tt3d.sim import GROUND, simulate  # noqa: E402
from tt3d.tof import ToFCleaning  # noqa: E402

STEPS = {
    "none": ToFCleaning(flying=0),
    "flying pixels (--flying 0.05, the default)": ToFCleaning(flying=0.05),
    "--min-amplitude 20": ToFCleaning(flying=0, min_amplitude=20),
    "--min-amplitude 30": ToFCleaning(flying=0, min_amplitude=30),
    "--max-range 6": ToFCleaning(flying=0, max_range=6.0),
    "flying + --min-amplitude 20": ToFCleaning(flying=0.05, min_amplitude=20),
    "flying + --min-amplitude 20 + --max-range 6": ToFCleaning(flying=0.05, min_amplitude=20,
                                                              max_range=6.0),
}


def regions(frame):
    """Masks of the raw frame: shadow-edge ground, far ground, obstacles."""
    valid = np.isfinite(frame.distance)
    near_step = shadow_edges(frame.true_distance)
    ground = frame.label == GROUND
    return {
        "shadow edges": valid & near_step & (ground | frame.mixed) & (frame.label != 1),
        "beyond 6 m": valid & ground & (frame.true_distance > 6.0),
        "obstacles": valid & (frame.label > 0) & ~frame.mixed,
    }


def main():
    rows = {name: [] for name in STEPS}
    with tempfile.TemporaryDirectory() as tmp:
        for seed in (0, 1, 2):
            f = simulate(seed=seed, artefacts=True)
            path = Path(tmp) / f"frame{seed}.npz"
            np.savez(path, distance=np.nan_to_num(f.distance), amplitude=f.amplitude)
            (Path(tmp) / f"frame{seed}.camera.yaml").write_text(camera_yaml(f.camera.model()))
            masks = regions(f)
            for name, cleaning in STEPS.items():
                cloud = io.load(path, opts=ReadOptions(cleaning=cleaning))
                r = score_cloud(cloud, ScoreParams())
                obstacle = r.label == 1
                removed = int(sum(cloud.meta["cleaning"].values()))
                rows[name].append([removed] + [float(obstacle[m].mean()) for m in
                                               masks.values()])
    print("| cleaning | pixels removed | false obstacles: shadow edges | beyond 6 m | "
          "obstacle pixels found |")
    print("|---|---|---|---|---|")
    for name, vals in rows.items():
        m = np.mean(vals, axis=0)
        print(f"| {name} | {m[0]:.0f} | {100 * m[1]:.1f} % | {100 * m[2]:.1f} % | "
              f"{100 * m[3]:.1f} % |")
    print("\nmeans over seeds 0, 1, 2 (204 x 204 frames, the container scene); default score "
          "(--method slope)")


if __name__ == "__main__":
    main()
