"""What the inputs of ``tt3d batch`` expand to: an ordered list of frames.

An input is a file, a folder (every readable file in it, not recursive), a glob (``'*.pcd'``,
``'run/**/*.npz'``), an HDF5 sequence (every frame) or a ROS bag (every message of the topic).
Frames are numbered in input order; within a folder or glob, in natural order
(``frame_2`` before ``frame_10``).
"""

from __future__ import annotations

import glob
import math
import re
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

from tt3d import io
from tt3d.errors import InputError, ParameterError
from tt3d.io import h5seq, rosbag
from tt3d.io.options import ReadOptions


@dataclass(frozen=True)
class FrameRef:
    """One frame of the sequence.

    index : position in the sequence (0-based). address : how ``tt3d score`` would name it
    (a path, ``seq.h5[12]``, ``run.bag:/points[3]``). path : the file or bag. item : frame
    number inside a sequence file or bag topic (None for one-frame files). kind : "file",
    "hdf5" or "rosbag". name : base name for per-frame outputs. timestamp : seconds (NaN when
    unknown; bag stamps are known once the message is read).
    """

    index: int
    address: str
    path: str
    item: int | None
    kind: str
    name: str
    timestamp: float = math.nan
    topic: str | None = None
    error: str = ""  # why this input cannot be read at all (it fails as one frame)


def natural_key(text: str):
    """Sort key that orders embedded numbers by value.

    >>> sorted(["f10", "f2", "f1"], key=natural_key)
    ['f1', 'f2', 'f10']
    """
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", text)]


def stamp_from_name(name: str) -> float:
    """Seconds since the epoch from a file name, NaN if it holds none: ``<sec>_<nsec>``,
    ``<sec>.<frac>`` (9-10 digit seconds) or an ISO basic stamp ``20121214T142255.814212``.

    >>> f"{stamp_from_name('marv_1727353472_601360559'):.6f}"
    '1727353472.601361'
    >>> f"{stamp_from_name('frame_20121214T142255.814212'):.6f}"
    '1355494975.814212'
    >>> stamp_from_name("scan_0042")
    nan
    """
    m = re.search(r"(?<!\d)(\d{9,10})[._](\d{1,9})$", name)
    if m:
        return int(m.group(1)) + int(m.group(2)) / 10 ** len(m.group(2))
    m = re.search(r"(\d{8}T\d{6})(\.\d+)?", name)
    if m:
        t = datetime.strptime(m.group(1), "%Y%m%dT%H%M%S").replace(tzinfo=timezone.utc)
        return t.timestamp() + float(m.group(2) or 0)
    return math.nan


def _stem(path: Path) -> str:
    return path.name[: -len(path.suffix)] if path.suffix else path.name


def is_frame_file(p: Path, exclude: frozenset = frozenset()) -> bool:
    """A file a folder or glob contributes: readable by suffix, not hidden, not tt3d's own
    output (``*.tt3d.*``, this run's outputs, a results file)."""
    if p.name.startswith(".") or ".tt3d." in p.name or not p.is_file():
        return False
    if p.resolve() in exclude:
        return False
    if p.suffix.lower() in (".h5", ".hdf5") and _is_results(p):
        return False
    return p.suffix.lower() in {s for f in io.FORMATS.values() if f.read for s in f.suffixes}


def _is_results(p: Path) -> bool:
    import h5py

    try:
        with h5py.File(p, "r") as f:
            return f.attrs.get("format") == "tt3d-results"
    except OSError:
        return False


def glob_files(pattern: str) -> list[Path]:
    """The files a glob names; ``**`` crosses folders but never follows a link to a folder
    (a link loop would repeat files without end), and each file counts once."""
    if "**" not in pattern:
        hits = [Path(q) for q in glob.glob(pattern)]
    else:
        import os

        head = pattern.split("**")[0]
        root = Path(head.rsplit("/", 1)[0] if "/" in head else ".") if head else Path(".")
        if glob.has_magic(str(root)):
            raise ParameterError(f"{pattern!r}: put wildcards before '**' in a folder name, "
                                 "not in the folders above it")
        rx = _glob_regex(os.path.normpath(pattern))
        hits = []
        for folder, _dirs, files in os.walk(root, followlinks=False):
            for name in files:
                q = os.path.join(folder, name)
                if rx.fullmatch(os.path.normpath(q)):
                    hits.append(Path(q))
    seen, out = set(), []
    for q in hits:
        key = q.resolve()
        if q.is_file() and key not in seen:
            seen.add(key)
            out.append(q)
    return out


def _glob_regex(pattern: str):
    """A regex for a glob with ``**`` (any folders, or none), ``*`` and ``?`` (within a
    name) and ``[...]``."""
    import re

    out, i = [], 0
    while i < len(pattern):
        c = pattern[i]
        if pattern.startswith("**/", i):
            out.append("(?:.*/)?")
            i += 3
        elif pattern.startswith("**", i):
            out.append(".*")
            i += 2
        elif c == "*":
            out.append("[^/]*")
            i += 1
        elif c == "?":
            out.append("[^/]")
            i += 1
        elif c == "[":
            j = pattern.find("]", i + 1)
            if j < 0:
                out.append(re.escape(c))
                i += 1
            else:
                out.append("[" + pattern[i + 1:j].replace("\\", "\\\\") + "]")
                i = j + 1
        else:
            out.append(re.escape(c))
            i += 1
    return re.compile("".join(out))


def _paths(text: str, exclude: frozenset) -> list[Path]:
    """One input argument -> the paths it names, in order."""
    p = Path(text)
    bag, topic = rosbag.split_address(text)
    if topic is not None or rosbag.is_bag(p):
        return [Path(text)]
    if p.is_dir():
        found = sorted((q for q in p.iterdir() if is_frame_file(q, exclude)),
                       key=lambda q: natural_key(q.name))
        if not found:
            raise InputError(p, "folder holds no file tt3d reads (tt3d formats)")
        return found
    if not p.exists() and glob.has_magic(text):
        found = sorted((q for q in glob_files(text) if is_frame_file(q, exclude)),
                       key=lambda q: natural_key(str(q)))
        if not found:
            raise InputError(text, "the pattern matches no file tt3d reads")
        return found
    if not p.exists():
        raise InputError(p, "no such file or folder")
    return [p]


def expand(inputs, fmt: str | None = None, read: ReadOptions | None = None,
           exclude=()) -> list[FrameRef]:
    """Every frame the inputs name, numbered in order. Sequence files and bags are opened
    to count their frames (not read). Folders and globs leave out the paths in ``exclude``
    (the run's own outputs)."""
    read = read or ReadOptions()
    exclude = frozenset(Path(p).resolve() for p in exclude)
    refs: list[FrameRef] = []
    for text in inputs:
        for p in _paths(str(text), exclude):
            kind = io.input_format(p, fmt)
            if kind == "hdf5":
                try:
                    stamps = h5seq.timestamps(p)
                    count = h5seq.frame_count(p)
                except InputError as e:  # a damaged sequence: one failed frame, not the run
                    refs.append(FrameRef(len(refs), str(p), str(p), None, "file", _stem(p),
                                         math.nan, error=str(e)))
                    continue
                for t in range(count):
                    refs.append(FrameRef(len(refs), f"{p}[{t}]", str(p), t, "hdf5",
                                         f"{_stem(p)}_{t:06d}",
                                         math.nan if stamps is None else float(stamps[t])))
            elif kind == "rosbag":
                bag, topic = rosbag.split_address(str(p))
                topic, count = rosbag.message_count(bag, topic or read.topic)
                if not count:
                    raise InputError(bag, f"topic {topic} holds no messages: no frames")
                tag = topic.strip("/").replace("/", "_")
                for k in range(count):
                    refs.append(FrameRef(len(refs), f"{bag}:{topic}[{k}]", str(bag), k,
                                         "rosbag", f"{_stem(bag)}_{tag}_{k:06d}",
                                         topic=topic))
            else:
                refs.append(FrameRef(len(refs), str(p), str(p), None, "file", _stem(p),
                                     stamp_from_name(_stem(p))))
    if not refs:
        raise ParameterError("no frames: give files, folders, globs, HDF5 sequences or bags")
    _check_each_frame_once(refs)
    return refs


def _check_each_frame_once(refs: list[FrameRef]) -> None:
    """The same frame named twice (a bag and the same bag's topic, a file and its folder)
    would be scored twice into one record and never finish: refused."""
    seen: dict = {}
    for r in refs:
        key = (str(Path(r.path).resolve()), r.item, r.topic)
        if key in seen:
            raise ParameterError(f"{r.address} is named twice in the inputs (as frame "
                                 f"{seen[key]} and {r.index}); give each frame once")
        seen[key] = r.index


def check_unique_names(refs: list[FrameRef]) -> None:
    """Per-frame outputs are named after the frames: two frames must not share a name."""
    seen: dict[str, str] = {}
    for r in refs:
        if r.name in seen:
            raise ParameterError("per_frame", f"{seen[r.name]} and {r.address} would both "
                                 f"write {r.name}.tt3d.*; rename one or score them apart")
        seen[r.name] = r.address
