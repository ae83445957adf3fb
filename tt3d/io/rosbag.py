"""ROS 1 and ROS 2 bags, read without ROS (the ``rosbags`` package).

A frame is addressed as ``BAG`` (the first point-cloud topic, else the first depth-image
topic), ``BAG:TOPIC`` or ``BAG --topic TOPIC``, and ``--index N`` picks the N-th message of
that topic (default 0, the first). BAG is a ROS 1 ``.bag`` file or a ROS 2 bag folder (the
one holding ``metadata.yaml``).

- ``sensor_msgs/PointCloud2``: fields by name, offset and type (any endianness, padding
  skipped); HEIGHT > 1 stays organized; x, y, z become ``Cloud.xyz``, the rest fields.
- ``sensor_msgs/Image`` depth (``16UC1`` millimetres or ``32FC1`` metres, z-depth, 0 or NaN
  invalid) with the ``CameraInfo`` of the same camera namespace (``.../camera_info``), or
  ``--camera``: back-projected through that model, ToF cleaning as for depth images.

``tt3d info BAG`` lists every topic with its type and message count.
"""

from __future__ import annotations

from contextlib import contextmanager
from pathlib import Path

import numpy as np

from tt3d.cloud import Cloud
from tt3d.errors import InputError

CLOUD_TYPES = ("sensor_msgs/msg/PointCloud2", "sensor_msgs/PointCloud2")
IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/Image")
INFO_TYPES = ("sensor_msgs/msg/CameraInfo", "sensor_msgs/CameraInfo")
_PF = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}


#: bag files by suffix: ROS 1, and a ROS 2 bag's storage file on its own (MCAP or SQLite3,
#: its folder's ``metadata.yaml`` absent: rosbags reads them so)
BAG_FILES = (".bag", ".mcap", ".db3")


def is_bag(path: Path) -> bool:
    """A ROS 1 bag file, a bare ROS 2 storage file (``.mcap``, ``.db3``) or a ROS 2 bag
    folder."""
    return (path.is_file() and path.suffix.lower() in BAG_FILES) or \
        (path / "metadata.yaml").is_file()


def split_address(text: str) -> tuple[Path, str | None]:
    """``BAG:TOPIC`` -> (BAG, TOPIC); a plain path -> (path, None)."""
    if ":" in text and not Path(text).exists():
        bag, topic = text.split(":", 1)
        return Path(bag), topic or None
    return Path(text), None


@contextmanager
def _reader(path):
    """An open AnyReader; an unreadable bag is an InputError."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    try:
        reader = AnyReader([Path(path)], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
        reader.open()
    except Exception as e:  # rosbags raises several unrelated types for unreadable bags
        raise InputError(path, f"not a readable ROS bag: {str(e).splitlines()[0]}") from None
    try:
        yield reader
    finally:
        reader.close()


def topics(path) -> list[dict]:
    """Every topic: name, message type, message count."""
    with _reader(path) as reader:
        return [{"topic": c.topic, "type": c.msgtype, "messages": c.msgcount}
                for c in sorted(reader.connections, key=lambda c: c.topic)]


def _topic(path, conns, topic):
    """The connections of ``topic`` (None: the first cloud, else depth-image topic)."""
    if topic is None:
        pick = [c for c in conns if c.msgtype in CLOUD_TYPES] or \
            [c for c in conns if c.msgtype in IMAGE_TYPES]
        if not pick:
            raise InputError(path, "no PointCloud2 or Image topic in the bag; topics: "
                                   + ", ".join(sorted({c.topic for c in conns})))
        topic = sorted(pick, key=lambda c: c.topic)[0].topic
    chosen = [c for c in conns if c.topic == topic]
    if not chosen:
        raise InputError(path, f"no topic {topic!r}; topics: "
                               + ", ".join(sorted({c.topic for c in conns})))
    msgtype = chosen[0].msgtype
    if msgtype not in CLOUD_TYPES + IMAGE_TYPES:
        raise InputError(path, f"topic {topic} is {msgtype}, not a PointCloud2 or Image")
    return topic, chosen


def decode(path, reader, conn, raw, opts) -> Cloud:
    """The cloud of one raw message of connection ``conn`` of an open reader."""
    return _decode(path, reader, reader.connections, conn.topic, [conn], raw, opts)


def _decode(path, reader, conns, topic, chosen, raw, opts) -> Cloud:
    msg = reader.deserialize(raw, chosen[0].msgtype)
    if chosen[0].msgtype in CLOUD_TYPES:
        return _cloud(path, topic, msg)
    info = _camera_info(reader, conns, topic) if opts.camera is None else None
    return _depth(path, topic, msg, info, opts)


@contextmanager
def _errors(path, topic):
    try:
        yield
    except InputError:
        raise
    except Exception as e:
        raise InputError(path, f"cannot read topic {topic}: {str(e).splitlines()[0]}") \
            from None


def read(path, opts) -> Cloud:
    with _errors(path, opts.topic), _reader(path) as reader:
        topic, chosen = _topic(path, reader.connections, opts.topic)
        for k, (_, _, raw) in enumerate(reader.messages(connections=chosen)):
            if k == opts.index:
                return _decode(path, reader, reader.connections, topic, chosen, raw, opts)
        raise InputError(path, f"topic {topic} has no message {opts.index} (it has "
                               f"{sum(c.msgcount for c in chosen)})")


def message_count(path, topic: str | None) -> tuple[str, int]:
    """(the topic read, how many messages it has)."""
    with _errors(path, topic), _reader(path) as reader:
        topic, chosen = _topic(path, reader.connections, topic)
        return topic, sum(c.msgcount for c in chosen)


def iter_frames(path, opts, skip=frozenset()):
    """Every message of the topic, in bag order, read once: yields (index, stamp seconds,
    sha256 of the raw message, Cloud or the InputError that message gave). Messages whose
    index is in ``skip`` are passed over undecoded (yielding None for the cloud)."""
    import hashlib

    with _errors(path, opts.topic), _reader(path) as reader:
        topic, chosen = _topic(path, reader.connections, opts.topic)
        for k, (_, stamp, raw) in enumerate(reader.messages(connections=chosen)):
            if k in skip:
                yield k, stamp * 1e-9, None, None
                continue
            digest = hashlib.sha256(bytes(raw)).hexdigest()
            try:
                with _errors(path, topic):
                    cloud = _decode(path, reader, reader.connections, topic, chosen, raw,
                                    opts)
            except InputError as e:
                cloud = e
            yield k, stamp * 1e-9, digest, cloud


def _cloud(path, topic, msg) -> Cloud:
    order = ">" if msg.is_bigendian else "<"
    names, formats, offsets = [], [], []
    for f in msg.fields:
        if f.datatype not in _PF:
            raise InputError(path, f"{topic}: PointField {f.name} has unknown datatype "
                                   f"{f.datatype}")
        names.append(f.name)
        formats.append((order + _PF[f.datatype], (f.count,)) if f.count > 1 else
                       order + _PF[f.datatype])
        offsets.append(f.offset)
    dtype = np.dtype({"names": names, "formats": formats, "offsets": offsets,
                      "itemsize": msg.point_step})
    h, w = int(msg.height), int(msg.width)
    data = np.asarray(msg.data, dtype=np.uint8)
    if data.size < h * msg.row_step or msg.row_step < w * msg.point_step:
        raise InputError(path, f"{topic}: {data.size} bytes of data for {h} x {w} points")
    rows = data[: h * msg.row_step].reshape(h, msg.row_step)[:, : w * msg.point_step]
    table = np.frombuffer(np.ascontiguousarray(rows).tobytes(), dtype=dtype).reshape(h, w)
    from tt3d.io.columns import xyz_names

    axes = xyz_names(names)
    if axes is None:
        raise InputError(path, f"{topic}: PointCloud2 has no x, y, z; fields are "
                               f"{' '.join(names)}")
    shape = (h, w) if h > 1 else (w,)
    table = table.reshape(shape)
    xyz = np.stack([table[a].astype(np.float64) for a in axes], axis=-1)
    fields = {n: np.ascontiguousarray(table[n]) for n in names if n not in axes}
    return Cloud.from_xyz(xyz, fields, None, f"{path}:{topic}",
                          {"topic": topic, "frame_id": msg.header.frame_id})


def _camera_info(reader, conns, topic):
    ns = topic.rsplit("/", 1)[0]
    infos = [c for c in conns if c.msgtype in INFO_TYPES and c.topic.rsplit("/", 1)[0] == ns]
    if not infos:
        return None
    for conn, _, raw in reader.messages(connections=infos[:1]):
        return reader.deserialize(raw, conn.msgtype)
    return None


def _depth(path, topic, msg, info, opts) -> Cloud:
    from tt3d.camera import CameraModel, load_camera
    from tt3d.io.depth import frame_to_cloud

    h, w = int(msg.height), int(msg.width)
    enc = msg.encoding.upper()
    kinds = {"16UC1": ("u2", False), "MONO16": ("u2", False), "32FC1": ("f4", True)}
    if enc not in kinds:
        raise InputError(path, f"{topic}: depth encoding {msg.encoding!r} is not 16UC1 or "
                               "32FC1")
    code, metres = kinds[enc]
    order = ">" if msg.is_bigendian else "<"
    raw = np.asarray(msg.data, dtype=np.uint8)
    rows = raw[: h * msg.step].reshape(h, msg.step)[:, : w * np.dtype(code).itemsize]
    depth = np.frombuffer(np.ascontiguousarray(rows).tobytes(), dtype=order + code).reshape(h, w)
    if opts.camera is not None:
        cam = load_camera(opts.camera)
    elif info is not None:
        k = [float(v) for v in (info.k if hasattr(info, "k") else info.K)]
        d = tuple(float(v) for v in (info.d if hasattr(info, "d") else info.D))
        cam = CameraModel(int(info.width), int(info.height), k[0], k[4], k[2], k[5], d, "z",
                          0.001, None, f"{topic} camera_info", f"{path}")
    else:
        raise InputError(path, f"{topic}: no CameraInfo beside the depth image; give camera",
                         params=("camera",))
    cloud = frame_to_cloud(f"{path}:{topic}", depth, cam, opts, scaled=metres)
    return Cloud.from_xyz(cloud.xyz, cloud.fields, None, cloud.source,
                          dict(cloud.meta) | {"topic": topic,
                                              "frame_id": msg.header.frame_id})
