"""HDF5 frame sequences: many frames in one file, read one frame at a time.

The layout tt3d reads (every name but one of ``xyz`` / ``distance`` is optional)::

    /frames/xyz        (T, H, W, 3) or (T, N, 3) float, metres; NaN = no point
    /frames/distance   (T, H, W) float, metres (radial or z, as the camera says); 0/NaN = none
    /frames/amplitude  (T, H, W) ToF amplitude, for --min-amplitude
    /frames/flags      (T, H, W) integer ToF flags, non-zero = flagged by the camera
    /frames/timestamp  (T,) float64 seconds (used to match poses)
    /frames attribute ``camera``: the text of a camera file (tt3d's own YAML keys, a ROS
        camera_info YAML or JSON), needed by ``distance`` unless --camera is given.

``--index T`` picks frame T (default 0); ``tt3d batch seq.h5`` scores every frame. Only the
frame asked for is read, so a sequence of any length costs one frame of memory.
"""

from __future__ import annotations

import hashlib
import os
import warnings
from pathlib import Path

import numpy as np

from tt3d.cloud import Cloud
from tt3d.errors import InputError, reading

MAX_POINTS = 200_000_000


def _open(path):
    import h5py

    try:
        return h5py.File(path, "r")
    except OSError as e:
        raise InputError(path, f"not a readable HDF5 file: {str(e).splitlines()[0]}") from None


def _frames(path, f):
    group = f.get("frames")
    if group is None or not hasattr(group, "keys"):
        raise InputError(path, "HDF5 file has no /frames group (see docs/formats.md, HDF5 "
                               "sequences)")
    kind = "xyz" if "xyz" in group else "distance" if "distance" in group else None
    if kind is None:
        raise InputError(path, "/frames holds neither 'xyz' nor 'distance'; it holds "
                               + (", ".join(group) or "nothing"))
    data = group[kind]
    want = (4, 3) if kind == "xyz" else (3,)
    if data.ndim not in want or (kind == "xyz" and data.shape[-1] != 3):
        raise InputError(path, f"/frames/{kind} has shape {data.shape}; expected "
                               + ("(T, H, W, 3) or (T, N, 3)" if kind == "xyz" else "(T, H, W)"))
    if data.dtype.kind not in "fiu":
        raise InputError(path, f"/frames/{kind} is {data.dtype}, not numeric")
    per_frame = int(np.prod(data.shape[1:-1] if kind == "xyz" else data.shape[1:]))
    if per_frame > MAX_POINTS:
        raise InputError(path, f"frames of {per_frame} points are too large")
    return group, kind, data


def frame_count(path) -> int:
    """How many frames the sequence holds."""
    probe(path, 0)
    with _open(path) as f, reading(path, "cannot read as hdf5"):  # link loops and the like
        return int(_frames(path, f)[2].shape[0])


def timestamps(path) -> np.ndarray | None:
    """(T,) float64 seconds, or None when the file has no /frames/timestamp."""
    with _open(path) as f, reading(path, "cannot read as hdf5"):
        group, _, data = _frames(path, f)
        if "timestamp" not in group:
            return None
        raw = group["timestamp"][()]
        if np.asarray(raw).dtype.kind not in "fiu":
            raise InputError(path, f"/frames/timestamp is {np.asarray(raw).dtype}, not "
                                   "seconds")
        t = np.asarray(raw, np.float64).reshape(-1)
        if len(t) != data.shape[0]:
            raise InputError(path, f"/frames/timestamp has {len(t)} values for "
                                   f"{data.shape[0]} frames")
        return t


#: the probe's limits: seconds, and bytes of address space beyond the process's own
PROBE_SECONDS = 30.0
PROBE_EXTRA_BYTES = 2 * 2 ** 30
_PROBED: set = set()


def probe(path, index: int = 0, seconds: float | None = None) -> None:
    """Read frame ``index`` once in a forked child first: some damaged files send the HDF5
    C library into an endless loop or a giant allocation (both found by fuzzing), which no
    Python code can interrupt. The child gets ``seconds`` and ``PROBE_EXTRA_BYTES`` of
    memory; if it fails, its error is raised here and the file is not read in this process.
    Done once a file (path, inode, size, mtime) per process."""
    import resource
    import signal
    import time

    seconds = PROBE_SECONDS if seconds is None else seconds
    st = Path(path).stat()
    key = (str(Path(path).resolve()), st.st_ino, st.st_size, st.st_mtime_ns)
    if key in _PROBED or not hasattr(os, "fork"):
        return
    rd, wr = os.pipe()
    with warnings.catch_warnings():  # 3.12+ warns on fork with threads; the child only reads
        warnings.simplefilter("ignore", DeprecationWarning)
        pid = os.fork()
    if pid == 0:  # the child: read, and report a failure through the pipe
        os.close(rd)
        code, text = 0, ""
        try:
            os.close(2)
            vm = int(Path("/proc/self/statm").read_text().split()[0]) * os.sysconf("SC_PAGE_SIZE")
            resource.setrlimit(resource.RLIMIT_AS, (vm + PROBE_EXTRA_BYTES,) * 2)
            from tt3d.io.options import ReadOptions

            _read(path, ReadOptions(index=index))
        except InputError as e:
            code, text = 3, e.problem
        except MemoryError:
            code, text = 4, (f"the HDF5 library needed more than {PROBE_EXTRA_BYTES >> 30} GB "
                             f"to read frame {index}: a damaged file")
        except BaseException as e:
            code, text = 5, f"cannot read as hdf5: {type(e).__name__}: {e}".splitlines()[0]
        os.write(wr, text.encode()[:4000])
        os._exit(code)
    os.close(wr)
    try:
        deadline = time.monotonic() + seconds
        while True:
            done, status = os.waitpid(pid, os.WNOHANG)
            if done:
                break
            if time.monotonic() > deadline:
                os.kill(pid, signal.SIGKILL)
                os.waitpid(pid, 0)
                raise InputError(path, f"the HDF5 library did not finish reading frame "
                                       f"{index} in {seconds:g} s: a damaged file")
            time.sleep(0.005)
        text = os.read(rd, 4096).decode(errors="replace")
    finally:
        os.close(rd)
    if os.WIFSIGNALED(status):
        raise InputError(path, f"the HDF5 library crashed reading frame {index} (signal "
                               f"{os.WTERMSIG(status)}): a damaged file")
    if os.WEXITSTATUS(status):
        raise InputError(path, text or "cannot read as hdf5")
    _PROBED.add(key)


def read(path, opts) -> Cloud:
    """Frame ``opts.index`` of the sequence as a Cloud (organized when the frames are)."""
    probe(path, opts.index)
    try:
        return _read(path, opts)
    except RuntimeError as e:  # HDF5's word for a damaged file's inner structures
        raise InputError(path, f"damaged HDF5 file: {str(e).splitlines()[0]}") from None


def _read(path, opts) -> Cloud:
    from tt3d.camera import load_camera, parse_camera
    from tt3d.io.depth import frame_to_cloud

    with _open(path) as f:
        group, kind, data = _frames(path, f)
        t = opts.index
        if not 0 <= t < data.shape[0]:
            raise InputError(path, f"the sequence has {data.shape[0]} frames; no frame {t}")
        # every dataset's slice t, read once: the frame, and its sha256 (the bytes of each
        # slice in name order, then the camera attribute) for tt3d batch
        slices = {name: np.asarray(group[name][t]) for name in sorted(group)
                  if getattr(group[name], "shape", None) and
                  group[name].shape[0] == data.shape[0]}
        h = hashlib.sha256()
        for name, arr in slices.items():
            h.update(name.encode())
            h.update(np.ascontiguousarray(arr).tobytes())
        h.update(str(group.attrs.get("camera", "")).encode())
        meta = {"frame": t, "sha256": h.hexdigest()}
        frame = slices[kind]
        source = f"{path}[{t}]"
        if kind == "xyz":
            return Cloud.from_xyz(frame.astype(np.float64), None, None, source, meta)
        extra = {}
        for name in ("amplitude", "flags"):
            if name in group:
                if group[name].shape != data.shape:
                    raise InputError(path, f"/frames/{name} has shape {group[name].shape}, "
                                           f"distance has {data.shape}")
                extra[name] = slices[name]
        if opts.camera is not None:
            camera = load_camera(opts.camera)
        elif "camera" in group.attrs:
            text = group.attrs["camera"]
            text = text.decode() if isinstance(text, bytes) else str(text)
            camera = parse_camera(text, f"{path} /frames attribute 'camera'",
                                  json_text=text.lstrip().startswith("{"))
        else:
            raise InputError(path, "distance frames need a camera: a 'camera' attribute on "
                                   "/frames, or give camera", params=("camera",))
    cloud = frame_to_cloud(source, frame, camera, opts, extra.get("amplitude"),
                           extra.get("flags"))
    return Cloud.from_xyz(cloud.xyz, cloud.fields, None, source, dict(cloud.meta) | meta)


def write_sequence(path: Path, distance: np.ndarray | None = None, xyz: np.ndarray | None = None,
                   camera_text: str | None = None, timestamp: np.ndarray | None = None,
                   amplitude: np.ndarray | None = None, extra: dict | None = None,
                   force: bool = False) -> None:
    """Write frames in the layout above (atomically): what tests and benches feed batch."""
    import h5py

    from tt3d.io.atomic import atomic_path

    with atomic_path(Path(path), force) as tmp, h5py.File(tmp, "w") as f:
        g = f.create_group("frames")
        opts = {"compression": "gzip", "compression_opts": 4, "shuffle": True}
        arrays = {"distance": distance, "xyz": xyz, "amplitude": amplitude} | (extra or {})
        for name, arr in arrays.items():
            if arr is not None:
                g.create_dataset(name, data=arr, chunks=(1,) + arr.shape[1:], **opts)
        if timestamp is not None:
            g.create_dataset("timestamp", data=np.asarray(timestamp, np.float64))
        if camera_text is not None:
            g.attrs["camera"] = camera_text
