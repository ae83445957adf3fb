"""ROS map_server maps: an occupancy PGM and its YAML (the format ``map_server`` loads and
``map_saver`` writes; navigation stacks read it as ``nav_msgs/OccupancyGrid``).

PGM (P5, 8 bit): 0 occupied (obstacle), 254 free (traversable), 205 unknown, as map_saver
writes them; row 0 is the top of the image (north, or ahead). YAML: ``image``,
``resolution`` (metres a pixel), ``origin`` [x, y, yaw] (the lower-left pixel's outer
corner in the map frame, yaw 0; or in the sensor's frame, with the yaw of the map's
columns: ``origin_of``), ``negate`` 0, ``occupied_thresh`` 0.65, ``free_thresh``
0.196, ``mode`` trinary. With ``negate`` 0 map_server reads a pixel p as occupancy
(255 - p) / 255: 0 -> 1.0 (occupied), 254 -> 0.004 (free), 205 -> 0.196 (neither: unknown).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from tt3d.io.atomic import atomic_path

OCCUPIED, FREE, UNKNOWN = 0, 254, 205
OCCUPIED_THRESH, FREE_THRESH = 0.65, 0.196


def pgm_of(label: np.ndarray) -> np.ndarray:
    """(rows, cols) int8 labels (1 obstacle, 0 traversable, -1 unknown) -> uint8 pixels."""
    out = np.full(label.shape, UNKNOWN, np.uint8)
    out[label == 1] = OCCUPIED
    out[label == 0] = FREE
    return out


def origin_of(topdown) -> list[float]:
    """The map's ``origin: [x, y, yaw]``: the lower-left pixel's outer corner. In the
    map's own coordinates (``TopDownMap.west_north``: easting, northing for a world frame;
    yaw 0), or, where ``topdown.map_server_frame`` is "sensor", in the cloud's own x-y
    plane with the yaw of the map's columns there (exact where the map's up is the cloud's
    +z; a ground tilted by t from it shortens lengths along the tilt by cos t)."""
    rows = topdown.label.shape[0]
    if getattr(topdown, "map_server_frame", "ground") == "sensor":
        f = topdown.frame
        corner = topdown.corner - rows * topdown.cell * f.forward
        return [float(corner[0]), float(corner[1]), math.atan2(f.right[1], f.right[0])]
    west, north = topdown.west_north
    return [west, north - rows * topdown.cell, 0.0]


def write(yaml_path: Path, topdown, force: bool = False) -> list[Path]:
    """Write ``X.pgm`` and ``X.yaml`` for a ``tt3d.maps.TopDownMap`` (or a fused map),
    its origin as ``origin_of`` says."""
    yaml_path = Path(yaml_path)
    pgm_path = yaml_path.with_suffix(".pgm")
    pixels = pgm_of(topdown.label)
    rows, cols = pixels.shape
    origin = origin_of(topdown)
    with atomic_path(pgm_path, force) as tmp:
        with open(tmp, "wb") as f:
            f.write(f"P5\n# tt3d traversability map, cell {topdown.cell:g} m\n"
                    f"{cols} {rows}\n255\n".encode("ascii"))
            f.write(pixels.tobytes())
    text = (f"image: {pgm_path.name}\n"
            f"resolution: {topdown.cell!r}\n"
            f"origin: [{origin[0]!r}, {origin[1]!r}, {origin[2]!r}]\n"
            "negate: 0\n"
            f"occupied_thresh: {OCCUPIED_THRESH}\n"
            f"free_thresh: {FREE_THRESH}\n"
            "mode: trinary\n")
    with atomic_path(yaml_path, force) as tmp:
        Path(tmp).write_text(text)
    return [yaml_path, pgm_path]
