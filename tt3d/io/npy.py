"""NumPy files.

NPY: an (N, 3) or (H, W, 3) array of x, y, z in metres (extra trailing columns kept as fields
``c3``, ``c4``, ...); a structured array with fields x, y, z (others kept); or an (H, W)
depth image (float metres, integer camera units; needs a camera, see ``tt3d.io.depth``).
NPZ: an ``xyz`` array plus per-point arrays of the same leading shape (tt3d's own scored
output reads back this way); or named columns ``x``, ``y``, ``z`` (and any others of the
same shape); or a structured ``cloud`` array with x, y, z fields; or a ToF frame:
``distance`` (H, W) metres with optional ``amplitude`` and ``flags``.
"""

from __future__ import annotations

import json
import warnings
import zipfile
from contextlib import contextmanager
from pathlib import Path
from tokenize import TokenError

import numpy as np

from tt3d.cloud import Cloud
from tt3d.errors import InputError


def read_npy(path, opts) -> Cloud:
    try:
        with open(path, "rb") as f, _quiet():  # our handle: numpy leaks its own on bad files
            _check_header(path, f)
            arr = np.load(f, allow_pickle=False)
    except (ValueError, EOFError, SyntaxError, TokenError) as e:  # numpy parses the header
        raise InputError(path, f"not a readable NPY file ({str(e).splitlines()[0]})") \
            from None
    if arr.dtype.names:
        return _from_structured(path, arr)
    if arr.ndim == 2 and arr.shape[1] > 8 and arr.dtype.kind in "fiu":  # (H, W) depth
        from tt3d.io.depth import find_camera, frame_to_cloud

        cam = find_camera(Path(path), opts.camera)
        return frame_to_cloud(path, arr, cam, opts, scaled=arr.dtype.kind == "f")
    return _cloud_from_array(path, arr, {}, None)


@contextmanager
def _quiet():
    """numpy's warning about Python 2 style headers (which fuzzed files have) is not for
    tt3d's users: the file reads, or fails with one line."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="Reading `.npy` or `.npz` file required")
        yield


def _check_header(path, f) -> None:
    """Refuse, from the header alone, an array larger than the file (then rewind)."""
    fmt = np.lib.format
    magic = f.read(6)
    if magic.startswith(b"PK"):
        raise InputError(path, "a zip archive (an NPZ?), not an NPY file; give fmt npz",
                         params=("fmt",))
    if magic != b"\x93NUMPY":
        f.seek(0)
        return  # not an NPY: np.load says so
    f.seek(0)
    version = fmt.read_magic(f)
    read = fmt.read_array_header_1_0 if version == (1, 0) else fmt.read_array_header_2_0
    shape, _, dtype = read(f)
    need = int(np.prod(shape, dtype=object)) * dtype.itemsize
    size = Path(path).stat().st_size
    if need > size:
        raise InputError(path, f"header declares a {dtype} array of shape {shape} "
                               f"({need} bytes), the file has {size} bytes")
    f.seek(0)


def _check_members(path) -> None:
    """Refuse, from the archive's directory and each member's .npy header, before any
    array is read: a member whose header declares more data than the member holds, and
    arrays that together could not be held and scored (a zip bomb)."""
    from numpy.lib import format as npformat

    from tt3d import memory

    total = points = 0
    with zipfile.ZipFile(path) as zf:
        for info in zf.infolist():
            if not info.filename.endswith(".npy"):
                continue
            with zf.open(info) as m:
                try:
                    version = npformat.read_magic(m)
                    read = npformat.read_array_header_1_0 if version == (1, 0) else \
                        npformat.read_array_header_2_0
                    shape, _, dtype = read(m)
                except (ValueError, OSError, EOFError):
                    continue  # np.load says what is wrong with it
            nbytes = int(np.prod(shape, dtype=object)) * dtype.itemsize
            if nbytes > info.file_size:
                raise InputError(path, f"NPZ member {info.filename!r} declares {shape} of "
                                       f"{dtype} ({nbytes} bytes) but holds {info.file_size}")
            total += nbytes
            points = max(points, int(np.prod(shape[:-1] if shape[-1:] == (3,) else shape,
                                             dtype=object)))
    memory.check_declared(path, points, total)


def read_npz(path, opts) -> Cloud:
    try:
        _check_members(path)
        with open(path, "rb") as f, _quiet(), np.load(f, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
        bad = [k for k, a in arrays.items() if not isinstance(a, np.ndarray)]
        if bad:  # numpy hands back the raw bytes of a member that is not an .npy
            raise InputError(path, f"NPZ member {bad[0]!r} is not a NumPy array")
    except (ValueError, EOFError, zipfile.BadZipFile, OSError, NotImplementedError,
            RuntimeError) as e:  # zipfile: unsupported flags, encrypted members
        if isinstance(e, OSError) and e.errno is not None:
            raise
        raise InputError(path, f"not a readable NPZ file ({e})") from None
    if "xyz" in arrays:
        xyz = arrays.pop("xyz")
        return _cloud_from_array(path, xyz, arrays, arrays.pop("origin", None))
    if "distance" in arrays:
        from tt3d.io.depth import find_camera, frame_to_cloud

        cam = find_camera(Path(path), opts.camera)
        return frame_to_cloud(path, arrays["distance"], cam, opts, arrays.get("amplitude"),
                              arrays.get("flags"))
    structured = [k for k, a in arrays.items() if a.dtype.names and
                  {"x", "y", "z"} <= set(a.dtype.names)]
    if structured:
        return _from_structured(path, arrays[structured[0]])
    if {"x", "y", "z"} <= set(arrays):  # named columns: x, y, z and more, one array each
        shape = arrays["x"].shape
        if any(arrays[a].shape != shape for a in "yz"):
            raise InputError(path, "NPZ columns x, y, z differ in shape")
        xyz = np.stack([arrays[a].astype(np.float64) for a in "xyz"], axis=-1)
        return _cloud_from_array(path, xyz, {k: v for k, v in arrays.items()
                                             if k not in ("x", "y", "z")}, None)
    raise InputError(path, f"NPZ has no 'xyz', x/y/z columns, 'distance' or structured x/y/z "
                           f"array; arrays are {', '.join(arrays) or 'none'}")


def _from_structured(path, arr) -> Cloud:
    from tt3d.io.columns import xyz_names

    names = arr.dtype.names
    axes = xyz_names(names)
    if axes is None:
        raise InputError(path, f"structured array has no x, y, z fields; fields are "
                               f"{' '.join(names)}")
    xyz = np.stack([arr[a].astype(np.float64) for a in axes], axis=-1)
    fields = {k: np.ascontiguousarray(arr[k]) for k in names if k not in axes}
    return Cloud.from_xyz(xyz, fields, None, str(path))


def _cloud_from_array(path, arr, extra: dict, origin) -> Cloud:
    if arr.dtype.kind not in "fiu" or arr.ndim not in (2, 3) or arr.shape[-1] < 3:
        raise InputError(path, f"expected a numeric (N, 3) or (H, W, 3) array or an (H, W) "
                               f"depth image, got {arr.dtype} {arr.shape}")
    shape = arr.shape[:-1]
    fields = {f"c{k}": arr[..., k] for k in range(3, arr.shape[-1])}
    for tau in ("tt3d_tau", "tau"):  # tau: files of tt3d before 0.3
        if tau in extra and extra[tau].shape[1:1 + len(shape)] == shape:
            extra[tau] = np.moveaxis(extra[tau], 0, len(shape))  # scales after the shape
    for name, a in extra.items():
        if a.shape[: len(shape)] == shape and a.ndim >= len(shape):
            fields[name] = a
    return Cloud.from_xyz(arr[..., :3].astype(np.float64), fields, origin, str(path))


def write_npz(path, cloud: Cloud, result, compress: bool = False) -> None:
    """The scored cloud as NPZ: xyz (NaN where invalid), origin, the input's fields under
    their own names (but ``xyz``, ``origin`` and ``tt3d_*``), then tt3d's: tt3d_score,
    tt3d_label, tt3d_normals, tt3d_tau (scales first; method paper only), tt3d_scales,
    tt3d_radii (the radii used), tt3d_params (a JSON string of every parameter) and the
    method's parts (tt3d_slope_deg ...). ``compress``: deflated (``savez``)."""
    params = result.params_record()
    xyz = np.where(result.valid[..., None], cloud.xyz, np.nan)
    carried = {k: v for k, v in cloud.fields.items()
               if k not in ("xyz", "origin") and not k.startswith("tt3d_")}
    tau = {"tt3d_tau": result.tau} if result.tau.shape[0] else {}
    savez(path, dict(xyz=xyz, origin=cloud.origin, **carried, tt3d_score=result.score,
                     tt3d_label=result.label, tt3d_normals=result.normals, **tau,
                     tt3d_scales=np.array(result.scales), tt3d_radii=np.array(result.radii),
                     tt3d_params=np.array(json.dumps(params)),
                     **{f"tt3d_{name}": arr.astype(np.float32)
                        for name, arr in result.parts.items()}), compress)


def write_cloud_npz(path, cloud: Cloud, compress: bool = False) -> None:
    """A plain cloud (``tt3d convert``): xyz, origin and every field."""
    savez(path, dict(xyz=cloud.xyz, origin=cloud.origin, **dict(cloud.fields)), compress)


def savez(path, arrays: dict, compress: bool = False) -> None:
    """``np.savez`` (``compress``: ``np.savez_compressed``) of ``arrays`` {name: array},
    but byte-identical for identical arrays: numpy stamps each member with the current
    time; here every member is dated 1980-01-01. Stored by default, as numpy's
    ``savez``: deflating a scored frame's float coordinates took 122 ms for 26 % less
    (zlib's fastest level: 91 ms for 26 %), where the rest of a ``tt3d score`` of it
    takes about a second."""
    method = zipfile.ZIP_DEFLATED if compress else zipfile.ZIP_STORED
    with zipfile.ZipFile(path, "w", method) as z:
        for name, arr in arrays.items():
            info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = method
            with z.open(info, "w", force_zip64=True) as f:
                np.lib.format.write_array(f, np.asanyarray(arr), allow_pickle=False)


def _structured(columns: dict, shape: tuple) -> np.ndarray:
    table = np.empty(int(np.prod(shape)), dtype=[(k, np.asarray(v).dtype) for k, v in
                                                  columns.items()])
    for k, v in columns.items():
        table[k] = v
    return table.reshape(shape)


def write_npy(path, cloud: Cloud, result) -> None:
    """The scored cloud as one structured NPY array of the cloud's shape, fields as in
    ``tt3d.io.columns`` (x y z, normals, colours, the input's fields, tt3d_*): what pipes
    carry."""
    from tt3d.io.columns import scored_columns

    with open(path, "wb") as f:
        np.save(f, _structured(scored_columns(cloud, result), cloud.shape))


def write_cloud_npy(path, cloud: Cloud) -> None:
    """A plain cloud as one structured NPY array: x y z and every numeric field."""
    from tt3d.io.columns import cloud_columns

    with open(path, "wb") as f:
        np.save(f, _structured(cloud_columns(cloud), cloud.shape))
