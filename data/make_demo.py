"""Make the bundled demo frame: a simulated PMD CamCube frame with ground-truth labels.

    .venv/bin/python data/make_demo.py

writes data/camcube_container.pcd (organized 204 x 204, fields x y z label; label 0 ground,
1 container, 2 rock, -1 invalid; NaN where the camera has no return). Deterministic.
"""

from pathlib import Path

import numpy as np

from tt3d.io import pcd
from tt3d.sim import simulate

frame = simulate(seed=0)
n = frame.xyz.shape[0] * frame.xyz.shape[1]
xyz = frame.xyz.reshape(n, 3).astype(np.float32)
cols = {"x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2], "label": frame.label.reshape(n)}
out = Path(__file__).with_name("camcube_container.pcd")
pcd.write(out, cols, frame.xyz.shape[:2], (0.0, 0.0, 0.0))
print(f"wrote {out}: {int(np.isfinite(frame.distance).sum())} of {n} pixels valid")
