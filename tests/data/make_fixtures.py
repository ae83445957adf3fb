"""Make the tiny fixtures of the formats added with issue 4 (run from the repository root):

    .venv/bin/python tests/data/make_fixtures.py
"""

from pathlib import Path

import numpy as np
from PIL import Image

D = Path(__file__).parent


def main() -> None:
    """Write every fixture into this folder."""
    pts = np.array([[1.0, 2.0, 3.0, 0.5], [1.5, 2.5, 3.5, 0.25], [0.0, 0.0, 0.0, 0.0],
                    [-1.0, 0.5, 2.0, 1.0], [2.0, -1.0, 4.0, 0.75]], dtype=np.float32)
    pts.tofile(D / "tiny_kitti.bin")  # x y z intensity; row 2 is a "no return"
    (D / "tiny_kitti_truncated.bin").write_bytes((D / "tiny_kitti.bin").read_bytes()[:-6])
    (D / "tiny_header.csv").write_text(
        "x,y,z,intensity\n" + "".join(",".join(map(repr, map(float, p))) + "\n" for p in pts))
    (D / "tiny_plain.xyz").write_text(
        "# x y z intensity, no header\n" + "".join(" ".join(map(repr, map(float, p))) + "\n"
                                                   for p in pts))
    (D / "bad_text.xyz").write_text("1 2 3\n4 five 6\n")

    # an 8 x 6 ToF frame: a fronto-parallel plane 2 m away, one step, one mixed pixel
    camera = {"width": 8, "height": 6, "fx": 10.0, "fy": 10.0, "cx": 3.5, "cy": 2.5,
              "depth": "z", "depth_scale": 0.001}
    (D / "tiny_camera.yaml").write_text("".join(f"{k}: {v}\n" for k, v in camera.items()))
    z = np.full((6, 8), 2.0)
    z[:, 5:] = 3.0  # a step between columns 4 and 5 ...
    z[:, 4] = 2.5  # ... with a mixed pixel column on it
    z[0, 0] = 0.0  # no return
    Image.fromarray(np.round(z * 1000).astype(np.uint16)).save(D / "tiny_depth.png")
    amplitude = np.full((6, 8), 100.0)
    amplitude[5, :] = 5.0  # a dim bottom row
    flags = np.zeros((6, 8), np.uint8)
    flags[2, 1] = 1
    np.savez(D / "tiny_tof.npz", distance=z, amplitude=amplitude, flags=flags)
    z.astype("<f4").tofile(D / "tiny_frame.raw")
    print("wrote fixtures to", D)


if __name__ == "__main__":  # not on import: pytest collects this file for doctests
    main()
