"""Seeds for the fuzzers: one valid file of every format tt3d reads, as bytes."""

from __future__ import annotations

import tempfile
from pathlib import Path

FORMATS = ["pcd", "ply", "npy", "npz", "las", "bin", "xyz", "depth", "raw", "hdf5", "rosbag",
           "pcd_ascii", "pcd_compressed", "ply_ascii"]


def seeds() -> dict[str, bytes]:
    """format -> a small valid file (tests/hostile.py makes them with tt3d's own writers)."""
    from tests.hostile import SUFFIX, _valid

    out = {}
    with tempfile.TemporaryDirectory() as d:
        for fmt in SUFFIX:
            p = Path(d) / f"seed{SUFFIX[fmt]}"
            _valid(fmt, p)
            out[fmt] = p.read_bytes()
    root = Path(__file__).resolve().parents[1] / "tests" / "data"
    out["pcd_ascii"] = (root / "organized_ascii.pcd").read_bytes()
    out["pcd_compressed"] = (root / "rgb_compressed.pcd").read_bytes()
    out["ply_ascii"] = (root / "tiny_ascii.ply").read_bytes()
    return out


SUFFIX = {"pcd": ".pcd", "pcd_ascii": ".pcd", "pcd_compressed": ".pcd", "ply": ".ply",
          "ply_ascii": ".ply", "npy": ".npy", "npz": ".npz", "las": ".las", "bin": ".bin",
          "xyz": ".xyz", "depth": ".png", "raw": ".raw", "hdf5": ".h5", "rosbag": ".bag"}
CAMERA = "width: 12\nheight: 10\nfx: 10\nfy: 10\ncx: 5.5\ncy: 4.5\ndepth: z\n"


def load(folder: Path, fmt: str, data: bytes):
    """Write ``data`` as a ``fmt`` file in ``folder`` and read it with tt3d: a Cloud, or an
    InputError. Anything else escaping is a bug the fuzzers report."""
    from tt3d import io
    from tt3d.io.options import ReadOptions

    p = folder / f"fuzz{SUFFIX[fmt]}"
    p.write_bytes(data)
    if fmt in ("depth", "raw"):
        (folder / "fuzz.camera.yaml").write_text(CAMERA)
    return io.load(p, None, ReadOptions(shape=(10, 12) if fmt == "raw" else None))
