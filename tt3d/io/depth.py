"""Depth images and time-of-flight frames -> organized clouds, through a camera model.

Sources (each needs a camera: ``--camera FILE|camcube2|camcube3``, or a camera file found
beside the image: ``<stem>.camera.yaml|json``, ``camera.yaml|json`` or ``calibration*.json``):

- 16-bit PNG or TIFF depth images: integer units of the camera's ``depth_scale`` (default
  millimetres), 0 = invalid (the ROS depth-image convention);
- raw float32 frames (``.raw``, ``.f32``): depth values in metres, little endian, row by
  row, ``--shape HxW`` required;
- NPY (H, W) arrays: float in metres, integer in ``depth_scale`` units;
- NPZ ToF frames: ``distance`` (H, W) metres, optional ``amplitude`` and ``flags`` (H, W).

Whether a value is radial distance or z-depth comes from ``--depth``, else from the camera
model (CamCube presets and tt3d camera files: radial; ROS camera_info and Azure Kinect: z).
Amplitude becomes the field ``amplitude``; cleaning (``tt3d.tof``) runs before
back-projection and its counts are in ``Cloud.meta['cleaning']``.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from tt3d import memory
from tt3d.camera import CameraModel, for_image, load_camera
from tt3d.cloud import Cloud
from tt3d.errors import InputError
from tt3d.tof import clean

MAX_PIXELS = 100_000_000


def find_camera(path: Path, spec: str | None) -> CameraModel:
    """The camera for ``path``: ``spec`` if given, else a camera file beside it."""
    if spec is not None:
        return load_camera(spec)
    folder = path.parent
    stem = path.name.split(".")[0]
    candidates = [folder / f"{stem}.camera.{e}" for e in ("yaml", "yml", "json")]
    candidates += [folder / f"camera.{e}" for e in ("yaml", "yml", "json")]
    candidates += sorted(folder.glob("calibration*.json"))
    for c in candidates:
        if c.is_file():
            return load_camera(str(c))
    raise InputError(path, f"a depth image needs its intrinsics: give camera (a file, "
                           f"camcube2 or camcube3), or put {stem}.camera.yaml (or .json), "
                           "camera.yaml or an Azure Kinect calibration*.json beside it",
                     params=("camera",))


def frame_to_cloud(path, distance, camera: CameraModel, opts, amplitude=None, flags=None,
                   scaled=True) -> Cloud:
    """(H, W) depth values (metres if ``scaled``, else camera units) -> organized Cloud."""
    h, w = distance.shape
    camera = for_image(camera, w, h, path)
    if opts.depth is not None:
        camera = replace(camera, depth=opts.depth).validate()
    d = np.asarray(distance, np.float64)
    if not scaled:
        d = np.where(d > 0, d * camera.depth_scale, np.nan)
    d, report = clean(d, amplitude, flags, opts.cleaning.validate(), camera.max_range)
    xyz = camera.backproject(d)
    fields = {"distance" if camera.depth == "radial" else "depth": d}
    if amplitude is not None:
        fields["amplitude"] = np.asarray(amplitude)
    meta = {"camera": {"name": camera.name, "source": camera.source, "depth": camera.depth,
                       "fx": camera.fx, "fy": camera.fy, "cx": camera.cx, "cy": camera.cy,
                       "distortion": list(camera.distortion)},
            "cleaning": report}
    return Cloud.from_xyz(xyz, fields, None, str(path), meta)


def read_image(path, opts) -> Cloud:
    """A 16-bit PNG or TIFF depth image."""
    import warnings

    from PIL import Image, UnidentifiedImageError

    try:
        with warnings.catch_warnings():  # tt3d checks the size itself, below
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            im = Image.open(path)
        with im:
            if im.width * im.height > MAX_PIXELS:
                raise InputError(path, f"image of {im.width} x {im.height} pixels is too large")
            memory.check_declared(path, im.width * im.height)
            if im.mode not in ("I;16", "I;16B", "I;16L", "I", "F", "L"):
                raise InputError(path, f"not a depth image: mode {im.mode} (expected a "
                                       "single-channel 16-bit image)")
            arr = np.asarray(im)
    except UnidentifiedImageError:
        raise InputError(path, "not a PNG or TIFF image") from None
    except Image.DecompressionBombError as e:
        raise InputError(path, f"image too large: {str(e).split(',')[0]}") from None
    camera = find_camera(Path(path), opts.camera)
    if arr.dtype.kind == "f":
        return frame_to_cloud(path, arr, camera, opts)
    return frame_to_cloud(path, arr, camera, opts, scaled=False)


def read_raw(path, opts) -> Cloud:
    """A raw little-endian float32 frame of depth values in metres, --shape HxW."""
    if opts.shape is None:
        raise InputError(path, "a raw frame needs its size: give shape HxW (e.g. 204x204)",
                         params=("shape",))
    h, w = opts.shape
    size = Path(path).stat().st_size
    if size != h * w * 4:
        raise InputError(path, f"shape {h}x{w} needs {h * w * 4} bytes of float32, the "
                               f"file has {size}", params=("shape",))
    d = np.fromfile(path, dtype="<f4").reshape(h, w)
    return frame_to_cloud(path, d, find_camera(Path(path), opts.camera), opts)
