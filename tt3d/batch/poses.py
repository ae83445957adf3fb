"""Sensor poses along a sequence, for ``tt3d batch --fuse``.

Two text formats, told apart by their column count (commas or spaces; ``#`` comments and a
header line are skipped):

- TUM trajectory (8 columns): ``key tx ty tz qx qy qz qw``;
- 3 x 4 matrix rows (13 columns): ``key T00 T01 T02 T03 T10 ... T23`` (the monoforce
  ``lidar_poses.csv``).

Each pose maps sensor coordinates to world coordinates: p_world = R p_sensor + t. The key is a
timestamp in seconds or a frame index (``--pose-key``). Between two poses the pose is
interpolated (linear position, spherical-linear rotation); outside the trajectory a frame has
no pose unless within ``tolerance`` seconds (or frames) of an end.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tt3d.errors import InputError


@dataclass(frozen=True)
class Poses:
    """keys : (P,) increasing. quats : (P, 4) unit quaternions x y z w. t : (P, 3) metres."""

    keys: np.ndarray
    quats: np.ndarray
    t: np.ndarray
    source: str = ""

    def at(self, key: float, tolerance: float) -> np.ndarray | None:
        """The (4, 4) world-from-sensor transform at ``key``, or None outside the trajectory."""
        k = self.keys
        if not np.isfinite(key) or key < k[0] - tolerance or key > k[-1] + tolerance:
            return None
        j = int(np.searchsorted(k, key))
        if j == 0 or key >= k[-1]:
            i = 0 if j == 0 else len(k) - 1
            return _matrix(self.quats[i], self.t[i])
        a = (key - k[j - 1]) / (k[j] - k[j - 1])
        q = _slerp(self.quats[j - 1], self.quats[j], a)
        return _matrix(q, (1 - a) * self.t[j - 1] + a * self.t[j])


def read_poses(path) -> Poses:
    """Read a TUM or 3 x 4 matrix pose file; an InputError names the file and the line."""
    path = Path(path)
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(path, f"cannot read the pose file: {getattr(e, 'strerror', e)}") \
            from None
    rows = []
    for n, line in enumerate(text.splitlines(), 1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        parts = [p for p in re.split(r"[,\s]+", line) if p]
        try:
            rows.append([float(p) for p in parts])
        except ValueError:
            if rows:
                raise InputError(path, f"line {n}: not numbers: {line[:60]!r}") from None
            continue  # a header line
        if len(rows[-1]) not in (8, 13) or len(rows[-1]) != len(rows[0]):
            raise InputError(path, f"line {n}: {len(rows[-1])} columns; a pose line has 8 "
                                   "(TUM: key tx ty tz qx qy qz qw) or 13 (key + 3x4 matrix)")
    if not rows:
        raise InputError(path, "the pose file holds no pose")
    a = np.array(rows, np.float64)
    if not np.isfinite(a).all():
        raise InputError(path, "the pose file holds NaN or Inf")
    order = np.argsort(a[:, 0], kind="stable")
    a = a[order]
    if np.any(np.diff(a[:, 0]) <= 0):
        raise InputError(path, "two poses share a key")
    if a.shape[1] == 8:
        t, q = a[:, 1:4], a[:, 4:8]
        norm = np.linalg.norm(q, axis=1)
        if np.any(norm < 1e-6):
            raise InputError(path, "a quaternion is zero")
        q = q / norm[:, None]
    else:
        m = a[:, 1:].reshape(-1, 3, 4)
        t = m[:, :, 3]
        for key, r in zip(a[:, 0], m[:, :, :3]):
            sv = np.linalg.svd(r, compute_uv=False)
            if not np.all(np.abs(sv - 1.0) < 0.05):  # files round to a few digits, no more
                raise InputError(path, f"the pose of key {key:g} is not a rotation (its "
                                       f"singular values are {np.round(sv, 3).tolist()})")
        q = np.array([_quat(_orthonormal(r)) for r in m[:, :, :3]])
    return Poses(a[:, 0], q, t, str(path))


def tum_text(keys, poses) -> str:
    """TUM trajectory lines ``key tx ty tz qx qy qz qw`` for (P,) keys and (P, 4, 4) poses."""
    lines = ["# key tx ty tz qx qy qz qw (world from sensor)"]
    for k, m in zip(keys, poses):
        q = _quat(_orthonormal(np.asarray(m)[:3, :3]))
        lines.append(" ".join(f"{v:.9f}" for v in (k, *np.asarray(m)[:3, 3], *q)))
    return "\n".join(lines) + "\n"


def _orthonormal(r: np.ndarray) -> np.ndarray:
    """The rotation nearest to ``r`` (files round matrices to a few digits)."""
    u, _, vt = np.linalg.svd(r)
    rot = u @ vt
    if np.linalg.det(rot) < 0:
        u[:, -1] *= -1
        rot = u @ vt
    return rot


def _quat(r: np.ndarray) -> np.ndarray:
    """Rotation matrix -> unit quaternion x y z w (w >= 0)."""
    w = np.sqrt(max(0.0, 1 + r[0, 0] + r[1, 1] + r[2, 2])) / 2
    x = np.sqrt(max(0.0, 1 + r[0, 0] - r[1, 1] - r[2, 2])) / 2
    y = np.sqrt(max(0.0, 1 - r[0, 0] + r[1, 1] - r[2, 2])) / 2
    z = np.sqrt(max(0.0, 1 - r[0, 0] - r[1, 1] + r[2, 2])) / 2
    x = np.copysign(x, r[2, 1] - r[1, 2])
    y = np.copysign(y, r[0, 2] - r[2, 0])
    z = np.copysign(z, r[1, 0] - r[0, 1])
    q = np.array([x, y, z, w])
    return q / np.linalg.norm(q)


def _matrix(q: np.ndarray, t: np.ndarray) -> np.ndarray:
    x, y, z, w = q
    m = np.eye(4)
    m[:3, :3] = [[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                 [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                 [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]]
    m[:3, 3] = t
    return m


def _slerp(q0: np.ndarray, q1: np.ndarray, a: float) -> np.ndarray:
    d = float(q0 @ q1)
    if d < 0:
        q1, d = -q1, -d
    if d > 0.9995:
        q = q0 + a * (q1 - q0)
        return q / np.linalg.norm(q)
    theta = np.arccos(d)
    return (np.sin((1 - a) * theta) * q0 + np.sin(a * theta) * q1) / np.sin(theta)
