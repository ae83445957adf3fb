"""Say when the frame looks wrong: two mistakes that silently ruin a terrain score.

- **A wrong up.** A given up direction (``ScoreParams.up``) more than ``UP_DISAGREES_DEG``
  (30 degrees) from the ground plane the points show (``tt3d.engine.ground.estimate_up``,
  which does not look at the given up): the step and slope are then measured against a
  wall, and 95-100 % of a lidar scan comes out obstacle.
- **Millimetres.** tt3d works in metres. Points seen from a sensor whose median distance
  from it exceeds ``MILLIMETRE_RANGE`` (1 km: no ground robot's sensor has that median
  range; a depth frame in millimetres has 1,000-7,000) are likely in millimetres: the ground
  fit's inlier distance (2-10 cm) and every limit are then a thousand times too fine.

Each is a note (logger ``tt3d``: one ``tt3d: note:`` line from the command line), not an
error: the score is still computed as asked.
"""

from __future__ import annotations

import logging
import math

import numpy as np

UP_DISAGREES_DEG = 30.0  # degrees between a given up and the points' ground plane
MILLIMETRE_RANGE = 1000.0  # a median distance from the sensor (in the file's units)
_SAMPLE = 20_000  # points the median distance is taken over (every k-th)


def frame_notes(points: np.ndarray, sensor: np.ndarray | None, up: np.ndarray,
                up_given: bool) -> list[str]:
    """The notes (module doc) for (M, 3) centred ``points`` seen from ``sensor`` (3,),
    centred, or None, scored against the unit ``up`` (3,), given by the caller or not."""
    notes = []
    if sensor is not None and len(points):
        sample = points[::max(1, len(points) // _SAMPLE)]
        median = float(np.median(np.linalg.norm(sample - sensor, axis=1)))
        if median > MILLIMETRE_RANGE:
            notes.append(f"the points lie a median {median:,.0f} units from the sensor: tt3d "
                         "works in metres; if these are millimetres, scale them by 0.001")
    if up_given and len(points) >= 3:
        from tt3d.engine.ground import estimate_up

        fitted, how = estimate_up(points, np.zeros(3) if sensor is None else sensor)
        if how.startswith("ground plane"):
            angle = math.degrees(math.acos(min(1.0, abs(float(fitted @ up)))))
            if angle > UP_DISAGREES_DEG:
                notes.append(
                    f"the up given ({_vec(up)}) is {angle:.0f} degrees from the ground plane "
                    f"the points show (up {_vec(fitted)}): check --up (ScoreParams.up)")
    return notes


def _vec(v) -> str:
    return ", ".join(f"{x:.2f}" for x in v)


def tell(notes: list[str]) -> None:
    """Each note on the ``tt3d`` logger."""
    for note in notes:
        logging.getLogger("tt3d").warning("%s", note)
