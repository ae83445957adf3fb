"""How much memory scoring a cloud needs, and refusing early what the machine cannot hold.

Measured (``tt3d score`` of flat terrain clouds, peak resident set, this project's machine):
300,000 points 277 MB, 1,000,000 points 513 MB, 3,000,000 points 1,173 MB: about 183 MB of
interpreter and libraries plus 330 bytes a point; the first run after installing also
compiles the kernels (400,000 points: 403 MB instead of 323). The estimate, 300 MB plus 400
bytes a point, covers both. The default ``terrain`` since its support's grid cubes
(``tt3d.engine.cells``: the binning's keys and order, a few int64 columns a point): 400,000
points 399 MB (479 MB on a first run, compiling), 1,000,000 points 728 MB: about 180 MB
plus 548 bytes a point; its estimate is 300 MB plus 600 bytes a point. Since the ground fit
runs beside the support (both working sets at once; 2026-12-24, the process's VmHWM,
writing PLY): 1,000,000 points 696 MB, 3,000,000 points 1,720 MB, about 524 bytes a point
(460 before, 644 and 1,543 MB, measured the same hour): still under the estimate.
"""

from __future__ import annotations

from pathlib import Path

from tt3d.errors import InputError

BASE_BYTES = 300 * 2 ** 20
BYTES_PER_POINT = {"paper": 480,  # tau at two scales
                   "terrain": 600}  # the support's grid cubes; the other methods:
DEFAULT_BYTES_PER_POINT = 400


def estimate_bytes(points: int, method: str = "slope") -> int:
    """Peak memory of scoring (and writing) a cloud of ``points`` points, bytes."""
    return BASE_BYTES + points * BYTES_PER_POINT.get(method, DEFAULT_BYTES_PER_POINT)


def available_bytes() -> int | None:
    """Memory this process may still use: the system's MemAvailable, or the cgroup's limit
    less its usage when that is smaller (containers). None when neither can be read."""
    found = []
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                found.append(int(line.split()[1]) * 1024)
    except (OSError, ValueError, IndexError):
        pass
    try:
        limit = Path("/sys/fs/cgroup/memory.max").read_text().strip()
        used = int(Path("/sys/fs/cgroup/memory.current").read_text())
        if limit != "max":
            found.append(int(limit) - used)
    except (OSError, ValueError):
        pass
    return min(found) if found else None


def check(source, points: int, method: str, limit_bytes: int | None = None) -> int:
    """Raise InputError if scoring ``points`` points would need more than ``limit_bytes``
    (default: what is available now); return the estimate."""
    need = estimate_bytes(points, method)
    room = limit_bytes if limit_bytes is not None else available_bytes()
    if room is not None and need > room:
        raise InputError(source, f"{points} points need about {need / 2 ** 30:.1f} GB to "
                                 f"score; {room / 2 ** 30:.1f} GB "
                                 + ("allowed (max_memory)" if limit_bytes is not None
                                    else "available") + "; split the cloud or use a "
                                 "machine with more memory",
                         params=("max_memory",) if limit_bytes is not None else ())
    return need


def check_declared(source, points: int, nbytes: int = 0) -> None:
    """Raise InputError, before a reader allocates anything, for a file whose header
    declares ``points`` points (or ``nbytes`` bytes of arrays) that this machine could not
    hold and score: the sizes a damaged or hostile file declares are not trusted."""
    need = max(estimate_bytes(int(points)), int(nbytes))
    room = available_bytes()
    if room is not None and need > room:
        raise InputError(source, f"declares {int(points)} points"
                         + (f" ({int(nbytes) / 2 ** 30:.1f} GB of arrays)" if nbytes else "")
                         + f": about {need / 2 ** 30:.1f} GB to read and score, "
                           f"{room / 2 ** 30:.1f} GB available (a damaged header, or a cloud "
                           "to split)")
