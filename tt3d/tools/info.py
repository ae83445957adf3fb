"""``tt3d info`` and ``tt3d convert``: what a file holds; any cloud to any cloud format."""

from __future__ import annotations

from pathlib import Path

from tt3d import io
from tt3d.io.options import ReadOptions
from tt3d.io.plan import check_plan


def describe(src: Path, fmt: str | None = None, read: ReadOptions | None = None) -> dict:
    """``tt3d info``: what a file holds (for a ROS bag without a topic: its topics)."""
    from tt3d.io import rosbag

    bag, topic = rosbag.split_address(str(src))
    if topic is None and (read is None or read.topic is None) and \
            io.format_of(bag, io.READERS, fmt) == "rosbag":
        return {"input": str(src), "format": "rosbag", "topics": rosbag.topics(bag)}
    cloud = io.load(src, fmt, read)
    valid = cloud.valid
    pts = cloud.xyz[valid]
    bounds = [pts.min(axis=0).tolist(), pts.max(axis=0).tolist()] if len(pts) else None
    return {
        "input": str(src), "format": io.input_format(src, fmt),
        "points": cloud.size, "shape": list(cloud.shape), "organized": cloud.organized,
        "valid": int(valid.sum()), "invalid": int(cloud.size - valid.sum()),
        "fields": ["x", "y", "z"] + list(cloud.fields),
        "bounds": bounds, "origin": cloud.origin.tolist(), **dict(cloud.meta),
    }


def convert_file(src: Path, dst: Path, fmt: str | None = None, out_fmt: str | None = None,
                 force: bool = False, read: ReadOptions | None = None,
                 compress: bool = False) -> dict:
    """``tt3d convert``: any readable cloud to any cloud writer, organization kept."""
    io.check_compress(dst, io.format_of(dst, io.CLOUD_WRITERS, out_fmt), compress)
    check_plan([dst], [src], force)
    cloud = io.load(src, fmt, read)
    io.save_cloud(dst, cloud, out_fmt, force, compress)
    return {"input": str(src), "output": str(dst), "points": cloud.size,
            "shape": list(cloud.shape), "valid": int(cloud.valid.sum()),
            "fields": ["x", "y", "z"] + list(cloud.fields), **dict(cloud.meta)}
