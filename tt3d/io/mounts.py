"""Which filesystem holds a path, and whether HDF5 readers there can be trusted to lock.

HDF5 readers take a shared ``flock`` on the files they open. On network and cluster
filesystems (NFS, Lustre, GPFS, CIFS ...) locks are often unsupported or unreliable, and sites
set ``HDF5_USE_FILE_LOCKING=FALSE``: a reader there holds a file open without any lock a
writer could see.
"""

from __future__ import annotations

import os
from pathlib import Path

#: Filesystem types (as in /proc/self/mountinfo) whose readers may hold files without a lock.
UNLOCKED_FILESYSTEMS = frozenset({
    "nfs", "nfs4", "lustre", "gpfs", "beegfs", "cifs", "smb3", "smbfs", "ceph", "glusterfs",
    "fuse.glusterfs", "fuse.sshfs", "fuse.cephfs", "9p", "afs", "orangefs", "panfs",
    "fuse.juicefs", "fuse.s3fs", "fuse.gcsfuse",
})

MOUNTINFO = Path("/proc/self/mountinfo")


def _unescape(field: str) -> str:
    """mountinfo escapes space, tab, newline and backslash as octal ``\\040`` etc."""
    out, k = [], 0
    while k < len(field):
        if field[k] == "\\" and field[k + 1:k + 4].isdigit():
            out.append(chr(int(field[k + 1:k + 4], 8)))
            k += 4
        else:
            out.append(field[k])
            k += 1
    return "".join(out)


def filesystem_type(path: Path, mountinfo: str | None = None) -> str | None:
    """The type of the filesystem holding ``path`` (``"ext4"``, ``"nfs4"`` ...), from the
    mount with the longest mount point above it; None where mountinfo cannot be read."""
    if mountinfo is None:
        try:
            mountinfo = MOUNTINFO.read_text()
        except OSError:
            return None
    target = os.path.realpath(path)
    best, kind = -1, None
    for line in mountinfo.splitlines():
        head, sep, tail = line.partition(" - ")
        fields = head.split()
        if not sep or len(fields) < 5 or not tail.split():
            continue
        point = _unescape(fields[4])
        inside = target == point or target.startswith(point.rstrip("/") + "/")
        if inside and len(point) > best:
            best, kind = len(point), tail.split()[0]
    return kind


def readers_may_not_lock(folder: Path, environ=os.environ, mountinfo: str | None = None
                         ) -> bool:
    """True where an HDF5 reader of a file in ``folder`` may hold it open without a lock:
    ``HDF5_USE_FILE_LOCKING`` is FALSE here, or ``folder`` is on a network filesystem."""
    if environ.get("HDF5_USE_FILE_LOCKING", "").strip().upper() in ("FALSE", "0"):
        return True
    return filesystem_type(folder, mountinfo) in UNLOCKED_FILESYSTEMS
