"""Scored bags (``tt3d batch BAG:TOPIC -o scored.bag``, or ``-o scored --bag-storage mcap``):
the input bag's messages back, scored, for RViz, Foxglove and planners.

For every message of a scored topic ``T`` the bag holds, at the input message's own bag
timestamp:

- on ``T/tt3d`` a ``sensor_msgs/PointCloud2``: the input's header (stamp, frame_id; a
  ROS 1 seq), organization (height x width), byte order and every point's bytes as they
  were, each point followed by tt3d's fields: ``tt3d_score``, the method's parts
  (``tt3d_slope_deg``, ``tt3d_step_m``, ``tt3d_support_m`` for terrain; float32) and
  ``tt3d_label`` (int8: 1 obstacle, 0 traversable, -1 invalid or unscored). An input field
  named ``tt3d_*`` (an earlier run's) is dropped from the field list, as every writer
  replaces it. A frame that failed is sent with NaN scores and label -1;
- on ``T/tt3d/grid`` a ``nav_msgs/OccupancyGrid`` of the frame's map: the same header; the
  cell; the origin pose in the cloud's frame (the grid's lower-left outer corner, x along
  the map's columns, y along its rows toward ahead, z up), data row-major from that corner:
  0 free, 100 obstacle, -1 unknown (free space from rays included, ``tt3d.freespace``).
  A frame without a map has no grid message.

``copy_topics``: every other topic of the input, message for message and byte for byte
(the bags must be of the same ROS version). ROS 1 bags take ROS 1 Noetic's message
definitions (a Header with seq), ROS 2 bags Humble's.

The bag is written from the run's results file once every frame has finished, into a
temporary name beside it, then renamed: it is complete or it is not there. The results file
(``BagOutput.results``) stays beside it, so ``--resume`` continues an interrupted run and
``tt3d report`` reads it.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tt3d.errors import OutputError, ParameterError
from tt3d.io.atomic import check_folder

#: ROS 2 storage plugins by name (``--bag-storage``)
STORAGES = ("mcap", "sqlite3")
FREE, OCCUPIED, UNKNOWN = 0, 100, -1


@dataclass(frozen=True)
class BagOutput:
    """Where a scored bag goes: ``path`` a ROS 1 ``.bag`` file (``storage`` None) or a ROS 2
    bag folder (``storage`` "mcap" or "sqlite3"); ``copy_topics``: the input's other topics
    too."""

    path: Path
    storage: str | None = None
    copy_topics: bool = False

    @property
    def ros1(self) -> bool:
        return self.storage is None

    @property
    def results(self) -> Path:
        """The run's results file, beside the bag: ``<bag>.tt3d.h5``."""
        return self.path.with_name(self.path.name + ".tt3d.h5")


def bag_output(path, storage: str | None, copy_topics: bool = False) -> BagOutput | None:
    """The scored bag an output path asks for: a ``.bag`` path (ROS 1), or any path with a
    ROS 2 ``storage``; None for a results file (no storage, any other suffix)."""
    path = Path(path)
    bag = path.suffix.lower() == ".bag"
    if storage is None:
        if copy_topics and not bag:
            raise ParameterError("copy_topics", "copies bag topics into a scored bag: give "
                                 "-o X.bag or a bag_storage", params=("bag_storage",))
        return BagOutput(path, None, copy_topics) if bag else None
    if storage not in STORAGES:
        raise ParameterError("bag_storage", f"must be one of {list(STORAGES)}, got "
                                            f"{storage!r}")
    if bag or path.suffix.lower() in (".h5", ".hdf5"):
        raise ParameterError("bag_storage", f"makes a ROS 2 bag folder, not "
                                            f"{path.name!r}: name a folder")
    return BagOutput(path, storage, copy_topics)


def plan_bag(out: BagOutput, refs, force: bool) -> None:
    """Before any work: every frame is a bag message; the bag is not an input; an existing
    bag is replaced only with ``force``, and only a regular file (ROS 1) or a folder that
    is a ROS 2 bag (its ``metadata.yaml`` and storage files, nothing else)."""
    not_bag = next((r for r in refs if r.kind != "rosbag"), None)
    if not_bag is not None:
        raise ParameterError("output", f"a scored bag needs bag inputs (BAG or BAG:TOPIC); "
                                       f"{not_bag.address} is not a bag message")
    path = Path(out.path)
    if out.copy_topics:
        other = next((r.path for r in refs if _is_ros1(r.path) != out.ros1), None)
        if other is not None:
            raise ParameterError("copy_topics", f"copies messages unchanged, but {other} is "
                                 f"a ROS {1 if _is_ros1(other) else 2} bag and the output "
                                 f"a ROS {1 if out.ros1 else 2} bag")
    inputs = {Path(r.path).resolve() for r in refs}
    if path.resolve() in inputs:
        raise OutputError(path, "is an input; the scored bag needs a name of its own")
    holder = next((i for i in sorted(inputs) if path.resolve() in i.parents), None)
    if holder is not None:  # a ROS 2 bag is a folder: replacing it would remove the input
        raise OutputError(path, f"holds the input {holder}; the scored bag needs a folder "
                                "of its own")
    if not (path.exists() or path.is_symlink()):
        check_folder(path.parent)
        return
    if not force:
        raise OutputError(path, "exists; use force to overwrite", params=("force",))
    if out.ros1 and not (path.is_file() and not path.is_symlink()):
        raise OutputError(path, "exists and is not a regular file; not replaced")
    if not out.ros1 and not _is_ros2_bag(path):
        raise OutputError(path, "exists and is not a ROS 2 bag folder (metadata.yaml and "
                                "its storage files); not replaced")


def _is_ros1(bag) -> bool:
    """Is ``bag`` a ROS 1 bag (rosbags' rule: a ``.bag`` file)?"""
    return Path(bag).suffix == ".bag"


def _is_ros2_bag(path: Path) -> bool:
    if not path.is_dir() or path.is_symlink() or not (path / "metadata.yaml").is_file():
        return False
    return all(p.is_file() and not p.is_symlink()
               and (p.name == "metadata.yaml" or p.suffix in (".mcap", ".db3"))
               for p in path.iterdir())


# --------------------------------------------------------------------------- the messages
def _typestore(ros1: bool):
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)


def _header(types, header, ros1: bool):
    stamp = types["builtin_interfaces/msg/Time"](sec=int(header.stamp.sec),
                                                 nanosec=int(header.stamp.nanosec))
    if ros1:
        return types["std_msgs/msg/Header"](seq=int(getattr(header, "seq", 0)), stamp=stamp,
                                            frame_id=header.frame_id)
    return types["std_msgs/msg/Header"](stamp=stamp, frame_id=header.frame_id)


def scored_fields(score, label, parts) -> list[tuple[str, str, np.ndarray]]:
    """(name, numpy type code, values) of tt3d's fields in a scored PointCloud2, in order:
    ``tt3d_score``, the parts (float32), then ``tt3d_label`` (int8)."""
    out = [("tt3d_score", "f4", score)]
    out += [(f"tt3d_{k}", "f4", v) for k, v in parts.items()]
    return out + [("tt3d_label", "i1", label)]


def scored_cloud(types, msg, score, label, parts: dict, ros1: bool):
    """The scored ``sensor_msgs/PointCloud2`` of input message ``msg`` (a PointCloud2):
    each point's input bytes, then tt3d's fields (``scored_fields``), padded to 4 bytes.
    score, label, parts: arrays of the frame's shape (height x width points, row-major)."""
    h, w = int(msg.height), int(msg.width)
    step = int(msg.point_step)
    data = np.asarray(msg.data, np.uint8)
    points = data[: h * msg.row_step].reshape(h, msg.row_step)[:, : w * step]
    kept = [(f.name, f.offset, f.datatype, f.count) for f in msg.fields
            if not f.name.startswith("tt3d_")]
    return _pointcloud(types, _header(types, msg.header, ros1), h, w,
                       np.ascontiguousarray(points).reshape(h * w, step), kept,
                       bool(msg.is_bigendian), bool(msg.is_dense),
                       scored_fields(score, label, parts))


def image_cloud(types, msg, cloud, score, label, parts: dict, ros1: bool):
    """The scored ``sensor_msgs/PointCloud2`` of a depth image ``msg``: its pixels'
    points (``cloud``, height x width; x y z float32, NaN where invalid), their scalar
    fields (float32), then tt3d's."""
    h, w = (cloud.shape if cloud.organized else (1, cloud.size))
    names = ["x", "y", "z"] + [k for k, v in cloud.fields.items()
                               if np.ndim(v) == len(cloud.shape) and k not in "xyz"]
    xyz = np.where(cloud.valid[..., None], cloud.xyz, np.nan).reshape(-1, 3)
    columns = [xyz[:, 0], xyz[:, 1], xyz[:, 2]] + [
        np.asarray(cloud.fields[k], np.float64).reshape(-1) for k in names[3:]]
    base = np.stack(columns, -1).astype("<f4")
    kept = [(n, 4 * k, 7, 1) for k, n in enumerate(names)]
    return _pointcloud(types, _header(types, msg.header, ros1), h, w,
                       base.view(np.uint8).reshape(h * w, -1), kept, False, False,
                       scored_fields(score, label, parts))


def _pointcloud(types, header, h, w, points, kept, bigendian, dense, extra):
    """A PointCloud2 of (h * w, step) uint8 ``points`` whose fields are ``kept`` ((name,
    offset, datatype, count)), each point followed by the ``extra`` fields."""
    step = points.shape[1]
    order = ">" if bigendian else "<"
    offsets, offset = [], step
    for _, code, _ in extra:
        offsets.append(offset)
        offset += np.dtype(code).itemsize
    itemsize = -(-offset // 4) * 4
    dtype = np.dtype({"names": ["_input"] + [n for n, _, _ in extra],
                      "formats": [f"V{step}"] + [order + c for _, c, _ in extra],
                      "offsets": [0] + offsets, "itemsize": itemsize})
    table = np.zeros(h * w, dtype)
    table["_input"] = points.view(f"V{step}")[:, 0]
    for name, _, values in extra:
        table[name] = np.asarray(values).reshape(h * w)
    pf = types["sensor_msgs/msg/PointField"]
    kinds = {"f4": 7, "i1": 1}
    fields = [pf(name=n, offset=o, datatype=d, count=c) for n, o, d, c in kept]
    fields += [pf(name=n, offset=o, datatype=kinds[c], count=1)
               for (n, c, _), o in zip(extra, offsets)]
    return types["sensor_msgs/msg/PointCloud2"](
        header=header, height=h, width=w, fields=fields, is_bigendian=bigendian,
        point_step=itemsize, row_step=itemsize * w,
        data=np.frombuffer(table.tobytes(), np.uint8), is_dense=dense)


def quaternion(rotation: np.ndarray) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a (3, 3) rotation matrix (Shepperd's method, w >= 0).

    >>> [round(v, 6) for v in quaternion(np.eye(3))]
    [0.0, 0.0, 0.0, 1.0]
    """
    m = np.asarray(rotation, np.float64)
    t = np.trace(m)
    if t > 0:
        s = 2.0 * np.sqrt(t + 1.0)
        q = ((m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, s / 4)
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + m[i, i] - m[j, j] - m[k, k])
        v = np.zeros(3)
        v[i] = s / 4
        v[j] = (m[j, i] + m[i, j]) / s
        v[k] = (m[k, i] + m[i, k]) / s
        q = (*v, (m[k, j] - m[j, k]) / s)
    q = np.array(q) / np.linalg.norm(q)
    return tuple(float(v) for v in (q if q[3] >= 0 else -q))


def grid_data(label: np.ndarray) -> np.ndarray:
    """(rows, cols) map labels (row 0 farthest ahead) -> OccupancyGrid data, row-major from
    the grid's lower-left cell: 0 free, 100 obstacle, -1 unknown."""
    out = np.full(label.shape, UNKNOWN, np.int8)
    out[label == 0] = FREE
    out[label == 1] = OCCUPIED
    return out[::-1].reshape(-1)


def occupancy_grid(types, header, topdown, ros1: bool):
    """The ``nav_msgs/OccupancyGrid`` of a frame's map (``tt3d.maps.TopDownMap``)."""
    rows, cols = topdown.label.shape
    f = topdown.frame
    origin = topdown.corner - rows * topdown.cell * f.forward  # the lower-left outer corner
    origin = origin + (topdown.ground_level() - topdown.corner @ f.up) * f.up  # at the ground
    x, y, z, w = quaternion(np.column_stack([f.right, f.forward, f.up]))
    pose = types["geometry_msgs/msg/Pose"](
        position=types["geometry_msgs/msg/Point"](x=float(origin[0]), y=float(origin[1]),
                                                  z=float(origin[2])),
        orientation=types["geometry_msgs/msg/Quaternion"](x=x, y=y, z=z, w=w))
    head = _header(types, header, ros1)
    info = types["nav_msgs/msg/MapMetaData"](map_load_time=head.stamp,
                                             resolution=float(topdown.cell), width=cols,
                                             height=rows, origin=pose)
    return types["nav_msgs/msg/OccupancyGrid"](header=head, info=info,
                                               data=grid_data(topdown.label))


# ------------------------------------------------------------------------------ the bag
class _Frames:
    """The results file's frames by address (``run.bag:/points[3]``), read one at a time
    as the bag's messages come (a night's run does not fit in memory): ``get(address)`` ->
    (status, score, label, parts, map), ``_FAILED`` for a frame not scored."""

    def __init__(self, f):
        self.f = f
        addresses = [a.decode() if isinstance(a, bytes) else str(a)
                     for a in f["sequence/address"][()]]
        self.groups = {addresses[int(g.attrs["index"])]: name
                       for name, g in f["results"].items()}
        ok = (g for g in f["results"].values() if str(g.attrs["status"]) == "ok")
        first = next(ok, None)
        self.parts = [] if first is None else \
            [k[len("part_"):] for k in first if k.startswith("part_")]

    def get(self, address: str):
        from tt3d.batch.results import damaged_file

        with damaged_file(self.f.filename):
            return self._get(address)

    def _get(self, address: str):
        from tt3d.maps import TopDownMap

        name = self.groups.get(address)
        if name is None:
            return _FAILED
        g = self.f["results"][name]
        if str(g.attrs["status"]) != "ok":
            return _FAILED
        parts = {k: g[f"part_{k}"][()] for k in self.parts if f"part_{k}" in g}
        topdown = None
        if "map" in g:
            side = json.loads(g["map/score"].attrs["sidecar"])
            layers = {k: v[()] for k, v in g["map"].items() if k != "score"}
            topdown = TopDownMap.from_sidecar(g["map/score"][()], side, layers)
        return ("ok", g["score"][()], g["label"][()], parts, topdown)


#: a frame the results file does not hold as scored
_FAILED = ("failed", None, None, {}, None)


def _unscored(n: int, parts_names):
    """NaN scores and parts, label -1, for the n points of a frame that failed."""
    return (np.full(n, np.nan, np.float32), np.full(n, -1, np.int8),
            {k: np.full(n, np.nan, np.float32) for k in parts_names})


def _scored_message(types, bag, reader, conn, raw, msg, read, frame, parts_names, ros1):
    """The scored PointCloud2 of one input message and its frame's results."""
    status, score, label, parts, _ = frame
    if conn.msgtype.endswith("PointCloud2"):
        if status != "ok":
            score, label, parts = _unscored(int(msg.height) * int(msg.width), parts_names)
        return scored_cloud(types, msg, score, label, parts, ros1)
    points = _image_points(bag, reader, conn, raw, read)  # a depth image
    if status != "ok":
        score, label, parts = _unscored(points.size, parts_names)
    return image_cloud(types, msg, points, score, label, parts, ros1)


def _image_points(bag, reader, conn, raw, read):
    """The cloud of a depth-image message, decoded as the run decoded it."""
    from dataclasses import replace

    from tt3d.io import rosbag

    opts = replace(read, topic=conn.topic)
    return rosbag.decode(bag, reader, conn, raw, opts)


def write_scored_bag(results, refs, out: BagOutput, read, force: bool = False) -> dict:
    """Write the scored bag of a finished run (module doc); return its record: path,
    messages written per topic, failed frames sent unscored, and failed frames whose
    message holds no points to send. ``read``: the run's
    ``tt3d.io.options.ReadOptions`` (depth images are decoded again with them)."""
    from rosbags.highlevel import AnyReader

    from tt3d.batch.results import damaged_file, open_results

    ts = _typestore(out.ros1)
    types = ts.types
    serialize = ts.serialize_ros1 if out.ros1 else ts.serialize_cdr
    path = Path(out.path)
    # written under its own name inside a hidden folder beside it, then moved out: a ROS 2
    # bag's storage file is named after its folder
    work = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    path.parent.mkdir(parents=True, exist_ok=True)
    for stale in path.parent.glob(f".{path.name}.tmp-*"):  # a killed run's
        if not _alive(stale.name.rsplit("-", 1)[-1]):
            _remove(stale)
    _remove(work)
    work.mkdir()
    tmp = work / path.name
    scored = {}
    for r in refs:
        scored.setdefault(r.path, set()).add(r.topic)
    counts, unscored, not_sent = {}, 0, 0
    try:
        with open_results(results) as f, _writer(tmp, out) as writer:
            with damaged_file(results):
                frames = _Frames(f)
            parts_names = frames.parts
            conns = {}
            # the topics this bag writes itself: a copied one of the same name (an earlier
            # run's scores in the input) is left out, never interleaved with the new
            written = {f"{t}/tt3d{s}" for ts_ in scored.values() for t in ts_
                       for s in ("", "/grid")}
            skipped: dict[str, int] = {}

            def send(topic, msgtype, data, stamp, **kw):
                if topic not in conns:
                    conns[topic] = writer.add_connection(topic, msgtype, **kw)
                writer.write(conns[topic], stamp, data)
                counts[topic] = counts.get(topic, 0) + 1

            for bag, topics in scored.items():
                with AnyReader([Path(bag)]) as reader:
                    number = {t: 0 for t in topics}
                    for conn, stamp, raw in reader.messages():
                        if conn.topic not in topics:
                            if out.copy_topics and conn.topic in written:
                                skipped[conn.topic] = skipped.get(conn.topic, 0) + 1
                            elif out.copy_topics:
                                send(conn.topic, conn.msgtype, raw, stamp,
                                     **_copy_args(conn, out.ros1))
                            continue
                        k = number[conn.topic]
                        number[conn.topic] += 1
                        frame = frames.get(f"{bag}:{conn.topic}[{k}]")
                        try:
                            msg = reader.deserialize(raw, conn.msgtype)
                            cloud = _scored_message(types, bag, reader, conn, raw, msg,
                                                    read, frame, parts_names, out.ros1)
                        except Exception:
                            if frame[0] == "ok":
                                raise
                            not_sent += 1  # a failed frame whose message holds no points
                            continue
                        unscored += frame[0] != "ok"
                        send(f"{conn.topic}/tt3d", "sensor_msgs/msg/PointCloud2",
                             serialize(cloud, "sensor_msgs/msg/PointCloud2"), stamp,
                             typestore=ts)
                        if frame[4] is not None:
                            grid = occupancy_grid(types, msg.header, frame[4], out.ros1)
                            send(f"{conn.topic}/tt3d/grid", "nav_msgs/msg/OccupancyGrid",
                                 serialize(grid, "nav_msgs/msg/OccupancyGrid"), stamp,
                                 typestore=ts)
        _replace(tmp, path, force)
    finally:
        _remove(work)
    for topic, n in sorted(skipped.items()):
        logging.getLogger("tt3d").warning(
            "%s: %d messages of %s not copied: the scored bag writes that topic itself (an "
            "earlier run's scores in the input)", path, n, topic)
    return {"bag": str(path), "storage": out.storage or "ros1", "messages": counts,
            "frames_unscored": unscored, "frames_not_sent": not_sent,
            "not_copied": skipped}


def _writer(path: Path, out: BagOutput):
    if out.ros1:
        from rosbags.rosbag1 import Writer

        return Writer(path)
    from rosbags.rosbag2 import StoragePlugin, Writer

    plugin = StoragePlugin.MCAP if out.storage == "mcap" else StoragePlugin.SQLITE3
    return Writer(path, version=8, storage_plugin=plugin)


def _copy_args(conn, ros1: bool) -> dict:
    """What a writer needs to take a connection's raw messages unchanged."""
    if ros1:
        return {"msgdef": conn.msgdef.data, "md5sum": conn.digest,
                "callerid": getattr(conn.ext, "callerid", None),
                "latching": getattr(conn.ext, "latching", None)}
    return {"msgdef": conn.msgdef.data, "rihs01": conn.digest,
            "serialization_format": getattr(conn.ext, "serialization_format", "cdr"),
            "offered_qos_profiles": getattr(conn.ext, "offered_qos_profiles", ())}


def _alive(pid: str) -> bool:
    """Is there a process ``pid`` (a work folder's owner)?"""
    try:
        os.kill(int(pid), 0)
    except (ValueError, ProcessLookupError):
        return False
    except PermissionError:
        return True
    return True


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    elif path.exists() or path.is_symlink():
        path.unlink()


def _replace(tmp: Path, path: Path, force: bool) -> None:
    """Put the finished bag in place: a file by one rename; a folder by renaming the old
    bag aside first (``plan_bag`` said it may go), then the new one in."""
    if tmp.is_file():
        os.replace(tmp, path)
        return
    aside = None
    if path.exists():
        if not force:
            raise OutputError(path, "exists; use force to overwrite", params=("force",))
        aside = path.with_name(f".{path.name}.old-{os.getpid()}")
        os.rename(path, aside)
    os.rename(tmp, path)
    if aside is not None:
        shutil.rmtree(aside)
