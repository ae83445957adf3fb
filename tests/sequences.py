"""Small frame sequences for the batch tests: analytic, fast, deterministic."""

from pathlib import Path

import numpy as np

from tt3d.camera import CameraModel, camera_yaml
from tt3d.io import h5seq

CAMERA = CameraModel(24, 20, 20.0, 20.0, 11.5, 9.5, (), "radial", 0.001, 7.5, "test")


def frame(k: int, camera: CameraModel = CAMERA) -> np.ndarray:
    """(H, W) radial distances: a ground plane 1 m below a camera pitched 30 degrees down,
    a box-shaped bump in the middle that moves a pixel per frame, noise seeded by ``k``."""
    rays = camera.rays()
    pitch = np.radians(30)
    down = rays[..., 1] * np.cos(pitch) + rays[..., 2] * np.sin(pitch)
    d = np.where(down > 0.05, 1.0 / np.maximum(down, 1e-9), 0.0)
    col = 4 + k % 12
    d[6:12, col:col + 5] *= 0.8  # something standing 20 % nearer
    rng = np.random.default_rng(k)
    d = np.where(d > 0, d + rng.normal(0, 0.003, d.shape), 0.0)
    return np.minimum(d, 7.0).astype(np.float32)


def write(path: Path, frames: int, timestamps: bool = True) -> Path:
    """An HDF5 sequence of ``frames`` frames (10 Hz stamps) at ``path``."""
    dist = np.stack([frame(k) for k in range(frames)])
    h5seq.write_sequence(path, distance=dist, camera_text=camera_yaml(CAMERA),
                         timestamp=0.1 * np.arange(frames) if timestamps else None)
    return path


def tum(path: Path, frames: int, step: float = 0.05) -> Path:
    """A TUM trajectory: the camera drives ``step`` m per frame along world x, looking
    along +x (camera z), y down (world -z)."""
    from tt3d.batch.poses import tum_text

    poses = np.repeat(POSE[None], frames, axis=0)
    poses[:, 0, 3] = step * np.arange(frames)
    path.write_text(tum_text(0.1 * np.arange(frames), poses))
    return path


#: world from camera at frame 0: camera x = -world y, camera y = -world z, z = world x; 1 m up
POSE = np.array([[0, 0, 1, 0], [-1, 0, 0, 0], [0, -1, 0, 1], [0, 0, 0, 1]], float)
