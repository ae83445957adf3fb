"""What a loader may need beyond the path: a camera model, a frame shape, column names,
ToF cleaning. Each format uses some of them (``USED_BY``); one that a format cannot use is
refused (``check_usable``), never silently ignored."""

from __future__ import annotations

from dataclasses import dataclass, field

from tt3d.errors import ParameterError
from tt3d.tof import ToFCleaning

_TOF = ("camera", "depth", "min_amplitude", "use_flags", "max_range", "flying")
#: read option (ReadOptions field, or a ToFCleaning field) -> the formats that use it
USED_BY = {
    "camera": ("npy", "npz", "hdf5", "rosbag", "depth", "raw"),
    "depth": ("npy", "npz", "hdf5", "rosbag", "depth", "raw"),
    "min_amplitude": ("npz", "hdf5", "rosbag"),
    "use_flags": ("npz", "hdf5", "rosbag"),
    "max_range": ("npy", "npz", "hdf5", "rosbag", "depth", "raw"),
    "flying": ("npy", "npz", "hdf5", "rosbag", "depth", "raw"),
    "columns": ("bin", "xyz"),
    "topic": ("rosbag",),
    "index": ("hdf5", "rosbag"),
}


@dataclass(frozen=True, kw_only=True)
class ReadOptions:
    """camera : a preset name or camera file (depth images and ToF frames).
    shape : (H, W): organize an unorganized cloud stored row by row (any format); the size
        of raw binary frames. depth : 'radial' or 'z', overriding the camera's.
    columns : column names of text and .bin files (x, y, z must be among them).
    cleaning : ToF cleaning (``tt3d.tof.ToFCleaning``) of depth and ToF frames.
    topic, index : ROS bags: the topic (None = the first point-cloud or depth topic) and
        which of its messages (0 = the first); HDF5 sequences: the frame index.
    """

    camera: str | None = None
    shape: tuple[int, int] | None = None
    depth: str | None = None
    columns: tuple[str, ...] | None = None
    cleaning: ToFCleaning = field(default_factory=ToFCleaning)
    topic: str | None = None
    index: int = 0

    def given(self) -> list[str]:
        """The options set away from their defaults (names as in ``USED_BY``)."""
        default, clean = ReadOptions(), ToFCleaning()
        names = [n for n in ("camera", "depth", "columns", "topic", "index")
                 if getattr(self, n) != getattr(default, n)]
        return names + [n for n in _TOF[2:] if getattr(self.cleaning, n) != getattr(clean, n)]


def check_usable(fmt: str, opts: ReadOptions, what: str = "") -> None:
    """ParameterError naming the first option of ``opts`` that format ``fmt`` cannot use."""
    for name in opts.given():
        if fmt not in USED_BY[name]:
            users = ", ".join(USED_BY[name])
            raise ParameterError(name, f"does nothing for {fmt} input{what} (it is used by "
                                       f"{users})")
