"""NumPy files. NPY: an (N, 3) or (H, W, 3) array of x, y, z in metres (extra trailing
columns kept as fields ``c3``, ``c4``, ...). NPZ: an ``xyz`` array plus per-point arrays of the
same leading shape (tt3d's own scored output reads back this way)."""

from __future__ import annotations

import json
import zipfile

import numpy as np

from tt3d.cloud import Cloud
from tt3d.errors import InputError


def read_npy(path) -> Cloud:
    try:
        arr = np.load(path, allow_pickle=False, mmap_mode=None)
    except (ValueError, EOFError) as e:
        raise InputError(path, f"not a readable NPY file ({e})") from None
    return _cloud_from_array(path, arr, {}, None)


def read_npz(path) -> Cloud:
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except (ValueError, EOFError, zipfile.BadZipFile, OSError) as e:
        if isinstance(e, OSError) and e.errno is not None:
            raise
        raise InputError(path, f"not a readable NPZ file ({e})") from None
    if "xyz" not in arrays:
        raise InputError(path, f"NPZ has no 'xyz' array; arrays are {', '.join(arrays)}")
    xyz = arrays.pop("xyz")
    origin = arrays.pop("origin", None)
    return _cloud_from_array(path, xyz, arrays, origin)


def _cloud_from_array(path, arr, extra: dict, origin) -> Cloud:
    if arr.dtype.kind not in "fiu" or arr.ndim not in (2, 3) or arr.shape[-1] < 3:
        raise InputError(path, f"expected a numeric (N, 3) or (H, W, 3) array, got "
                               f"{arr.dtype} {arr.shape}")
    shape = arr.shape[:-1]
    fields = {f"c{k}": arr[..., k] for k in range(3, arr.shape[-1])}
    if "tau" in extra and extra["tau"].shape[1:1 + len(shape)] == shape:
        extra["tau"] = np.moveaxis(extra["tau"], 0, len(shape))  # scales after the shape
    for name, a in extra.items():
        if a.shape[: len(shape)] == shape and a.ndim >= len(shape):
            fields[name] = a
    return Cloud.from_xyz(arr[..., :3].astype(np.float64), fields, origin, str(path))


def write_npz(path, cloud: Cloud, result) -> None:
    """The scored cloud as NPZ: xyz, score, label, normals, tau (scales first), scales,
    radii, origin and params (a JSON string of every parameter; ``radii`` = the radii used)."""
    params = result.params_record()
    with open(path, "wb") as f:
        np.savez_compressed(
            f, xyz=cloud.xyz, score=result.score, label=result.label, normals=result.normals,
            tau=result.tau, scales=np.array(result.scales), radii=np.array(result.radii),
            origin=cloud.origin, params=np.array(json.dumps(params)))
