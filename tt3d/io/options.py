"""What a loader may need beyond the path: a camera model, a frame shape, column names,
ToF cleaning. Loaders take the options they understand and ignore the rest."""

from __future__ import annotations

from dataclasses import dataclass, field

from tt3d.tof import ToFCleaning


@dataclass(frozen=True)
class ReadOptions:
    """camera : a preset name or camera file (depth images and ToF frames).
    shape : (H, W) of raw binary frames. depth : 'radial' or 'z', overriding the camera's.
    columns : column names of text and .bin files (x, y, z must be among them).
    topic, index : ROS bags: the topic (None = the first point-cloud or depth topic) and
        which of its messages (0 = the first).
    """

    camera: str | None = None
    shape: tuple[int, int] | None = None
    depth: str | None = None
    columns: tuple[str, ...] | None = None
    cleaning: ToFCleaning = field(default_factory=ToFCleaning)
    topic: str | None = None
    index: int = 0
