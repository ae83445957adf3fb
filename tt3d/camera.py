"""Depth-camera models: pinhole intrinsics, lens distortion, and back-projection of a depth
image to an organized cloud in the camera frame (x right, y down, z forward, metres).

Depth kinds: ``radial`` (the distance along the pixel's ray, what a time-of-flight camera
measures) or ``z`` (the distance along the optical axis, what Kinect-style and ROS depth
images store). Distortion is OpenCV's: k1 k2 p1 p2 k3 (plumb bob) or the rational model
k1 k2 p1 p2 k3 k4 k5 k6; back-projection undoes it by fixed-point iteration (as OpenCV's
``undistortPoints``) to a residual below 1e-12 in normalized coordinates.

Camera files (``--camera FILE``): a small YAML or JSON of this module's own keys

    width: 204
    height: 204
    fx: 279.9
    fy: 280.0
    cx: 99.8
    cy: 106.6
    distortion: [-0.44, 0, 0, 0, 0]   # k1 k2 p1 p2 k3 [k4 k5 k6]
    depth: radial                     # or z
    depth_scale: 0.001                # metres per unit of integer depth images
    max_range: 7.5                    # optional, metres

a ROS ``camera_info`` YAML (``camera_matrix``, ``distortion_coefficients``), or an Azure
Kinect factory calibration JSON (``CalibrationInformation``, depth camera).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, replace
from functools import lru_cache
from pathlib import Path

import numpy as np

from tt3d.errors import InputError, ParameterError

DEPTH_KINDS = ("radial", "z")


@dataclass(frozen=True)
class CameraModel:
    """Pinhole intrinsics in pixels (pixel centres at integer coordinates), distortion
    (OpenCV order), the depth kind and, for integer images, metres per unit."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    distortion: tuple = ()
    depth: str = "radial"
    depth_scale: float = 0.001
    max_range: float | None = None
    name: str = "custom"
    source: str = ""
    extra: dict = field(default_factory=dict)

    def validate(self) -> CameraModel:
        if self.depth not in DEPTH_KINDS:
            raise ParameterError(f"camera depth must be one of {list(DEPTH_KINDS)}, "
                                 f"got {self.depth!r}")
        if not (self.fx > 0 and self.fy > 0 and self.width > 0 and self.height > 0):
            raise ParameterError(f"camera {self.name}: fx, fy, width and height must be "
                                 "positive")
        if len(self.distortion) not in (0, 4, 5, 8):
            raise ParameterError(f"camera {self.name}: distortion takes 4, 5 or 8 numbers "
                                 f"(k1 k2 p1 p2 [k3 [k4 k5 k6]]), got {len(self.distortion)}")
        numbers = {"fx": self.fx, "fy": self.fy, "cx": self.cx, "cy": self.cy,
                   "depth_scale": self.depth_scale}
        for key, v in numbers.items():
            if not math.isfinite(v):
                raise ParameterError(f"camera {self.name}: {key} must be a finite number, "
                                     f"got {v}")
        if not self.depth_scale > 0:
            raise ParameterError(f"camera {self.name}: depth_scale must be positive metres "
                                 f"per unit, got {self.depth_scale}")
        if self.max_range is not None and not (math.isfinite(self.max_range)
                                               and self.max_range > 0):
            raise ParameterError(f"camera {self.name}: max_range must be positive metres, "
                                 f"got {self.max_range}")
        if not all(math.isfinite(k) for k in self.distortion):
            raise ParameterError(f"camera {self.name}: distortion must be finite numbers")
        return self

    def rays(self, unit: bool = False) -> np.ndarray:
        """(H, W, 3) undistorted normalized rays (x, y, 1) of every pixel centre (``unit``:
        scaled to length 1). Read-only: computed once per camera and kept (the iterative
        undistortion of a 640 x 576 frame takes about half a second)."""
        return _rays(self.width, self.height, float(self.fx), float(self.fy),
                     float(self.cx), float(self.cy), tuple(map(float, self.distortion)),
                     unit)

    def backproject(self, depth: np.ndarray) -> np.ndarray:
        """Depth image (H, W) in metres (NaN or <= 0 invalid) -> (H, W, 3) points, NaN where
        invalid. Radial depth scales the unit ray; z depth scales the ray with z = 1."""
        if depth.shape != (self.height, self.width):
            raise ValueError(f"depth image is {depth.shape[1]} x {depth.shape[0]}, camera "
                             f"{self.name} is {self.width} x {self.height}")
        rays = self.rays(unit=self.depth == "radial")
        d = np.where(np.isfinite(depth) & (depth > 0), depth, np.nan)
        return rays * d[..., None]


@lru_cache(maxsize=4)  # a sequence's frames share one camera: 4 x 8.8 MB at 640 x 576
def _rays(width, height, fx, fy, cx, cy, distortion, unit) -> np.ndarray:
    u, v = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    x, y = undistort((u - cx) / fx, (v - cy) / fy, distortion)
    rays = np.stack([x, y, np.ones_like(x)], axis=-1)
    if unit:
        rays /= np.linalg.norm(rays, axis=-1, keepdims=True)
    rays.flags.writeable = False
    return rays


def distort(x, y, k):
    """Apply OpenCV distortion ``k`` (k1 k2 p1 p2 [k3 [k4 k5 k6]]) to normalized x, y."""
    k = tuple(k) + (0.0,) * (8 - len(k))
    k1, k2, p1, p2, k3, k4, k5, k6 = k
    r2 = x * x + y * y
    radial = (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return xd, yd


def undistort(xd, yd, k, iterations: int = 100, tol: float = 1e-12):
    """Invert :func:`distort` by fixed-point iteration; exact (no-op) without distortion."""
    if not len(k) or not any(k):
        return xd, yd
    k = tuple(k) + (0.0,) * (8 - len(k))
    k1, k2, p1, p2, k3, k4, k5, k6 = k
    x, y = xd.copy(), yd.copy()
    for _ in range(iterations):
        r2 = x * x + y * y
        radial = (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
        dx = 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        dy = p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        nx = (xd - dx) / radial
        ny = (yd - dy) / radial
        step = np.nanmax(np.abs(nx - x) + np.abs(ny - y)) if nx.size else 0.0
        x, y = nx, ny
        if step < tol:
            break
    return x, y


#: Published PMD CamCube calibrations (the camera measures radial distance; 7.5 m is the
#: unambiguous range at 20 MHz modulation).
PRESETS = {
    "camcube2": CameraModel(204, 204, 279.9, 280.0, 99.8, 106.6, (-0.440, 0.0, 0.0, 0.0, 0.0),
                            "radial", 0.001, 7.5, "camcube2", "preset"),
    "camcube3": CameraModel(200, 200, 273.1, 273.5, 107.9, 98.4,
                            (-0.487, 0.554, 0.0, 0.0, 0.0), "radial", 0.001, 7.5, "camcube3",
                            "preset"),
}


def camera_yaml(cam: CameraModel) -> str:
    """The camera file text (tt3d's own keys) that ``load_camera`` reads back."""
    keys = ("width", "height", "fx", "fy", "cx", "cy", "depth", "depth_scale", "max_range")
    lines = [f"{k}: {getattr(cam, k)}" for k in keys if getattr(cam, k) is not None]
    if cam.distortion:
        lines.append(f"distortion: {list(cam.distortion)}")
    return "\n".join(lines) + "\n"


def load_camera(spec: str) -> CameraModel:
    """A preset name (``camcube2``, ``camcube3``) or a camera file (YAML or JSON)."""
    if spec in PRESETS:
        return PRESETS[spec]
    path = Path(spec)
    if not path.is_file():
        raise ParameterError("camera", f"must be a file or one of {sorted(PRESETS)}, "
                             f"got {spec!r}")
    return parse_camera(path.read_text(), path, json_text=path.suffix.lower() == ".json")


def parse_camera(text: str, source, json_text: bool = False) -> CameraModel:
    """A camera file's text (YAML, or JSON if ``json_text``) -> CameraModel; errors name
    ``source`` (a file, or where the text came from). The same text from the same source
    is parsed once (a sequence's frames carry one camera: its YAML took 0.6 ms a frame)."""
    return _parsed_camera(text, str(source), bool(json_text))


@lru_cache(maxsize=32)
def _parsed_camera(text: str, source: str, json_text: bool) -> CameraModel:
    """``parse_camera`` (a CameraModel is frozen: one may serve every frame)."""
    path = source
    try:
        data = json.loads(text) if json_text else _yaml(text)
    except ValueError as e:
        kind = "json" if json_text else "yaml"
        raise InputError(path, f"camera file is not valid {kind}: {e}") from None
    if not isinstance(data, dict):
        raise InputError(path, "camera file must hold a mapping of keys")
    try:
        if "CalibrationInformation" in data:
            cam = _azure_kinect(data)
        elif "camera_matrix" in data:
            cam = _ros_camera_info(data)
        else:
            cam = _own(data)
    except (KeyError, TypeError, IndexError, ValueError) as e:
        raise InputError(path, f"camera file lacks or mangles a key ({e})") from None
    try:
        return replace(cam, source=str(path)).validate()
    except ParameterError as e:  # a value of the file: name the file
        raise InputError(path, f"camera file: {e}") from None


def _yaml(text: str):
    import yaml

    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as e:
        raise ValueError(str(e).splitlines()[0]) from None


def _own(d: dict) -> CameraModel:
    return CameraModel(int(d["width"]), int(d["height"]), float(d["fx"]), float(d["fy"]),
                       float(d["cx"]), float(d["cy"]),
                       tuple(float(k) for k in d.get("distortion", ())),
                       str(d.get("depth", "radial")), float(d.get("depth_scale", 0.001)),
                       None if d.get("max_range") is None else float(d["max_range"]),
                       str(d.get("name", "custom")))


def _ros_camera_info(d: dict) -> CameraModel:
    k = [float(v) for v in d["camera_matrix"]["data"]]
    dist = tuple(float(v) for v in d.get("distortion_coefficients", {}).get("data", ()))
    return CameraModel(int(d["image_width"]), int(d["image_height"]), k[0], k[4], k[2], k[5],
                       dist, str(d.get("depth", "z")), float(d.get("depth_scale", 0.001)),
                       None, str(d.get("camera_name", "ros")))


#: Azure Kinect depth modes by image size: (crop offset x, y on the 1024 x 1024 sensor).
_AZURE_MODES = {(640, 576): ("NFOV_UNBINNED", 192, 180), (1024, 1024): ("WFOV_UNBINNED", 0, 0)}


def _azure_kinect(d: dict, size=(640, 576)) -> CameraModel:
    """The depth camera of an Azure Kinect factory calibration, for an unbinned mode.

    ModelParameters: cx cy fx fy (normalized by the 1024-pixel sensor) k1..k6 codx cody p2 p1.
    """
    cams = d["CalibrationInformation"]["Cameras"]
    depth = next(c for c in cams if c["Purpose"] == "CALIBRATION_CameraPurposeDepth")
    p = [float(v) for v in depth["Intrinsics"]["ModelParameters"]]
    sw, sh = int(depth["SensorWidth"]), int(depth["SensorHeight"])
    cx, cy, fx, fy, k1, k2, k3, k4, k5, k6, _codx, _cody, p2, p1 = p[:14]
    mode, ox, oy = _AZURE_MODES[size]
    return CameraModel(size[0], size[1], fx * sw, fy * sh, cx * sw - ox - 0.5,
                       cy * sh - oy - 0.5, (k1, k2, p1, p2, k3, k4, k5, k6), "z", 0.001,
                       None, f"azure_kinect_{mode.lower()}", extra={"azure": d})


def for_image(cam: CameraModel, width: int, height: int, path) -> CameraModel:
    """Check that ``cam`` fits an image; Azure Kinect calibrations adapt to the mode."""
    if (cam.width, cam.height) == (width, height):
        return cam
    if "azure" in cam.extra and (width, height) in _AZURE_MODES:
        return replace(_azure_kinect(cam.extra["azure"], (width, height)), source=cam.source)
    raise InputError(path, f"image is {width} x {height} but camera {cam.name} is "
                           f"{cam.width} x {cam.height}")
