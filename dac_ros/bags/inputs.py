"""Reading a bag with rosbags: opening it, finding the image topic and the camera_info and IMU
topics beside it, and the type store with dac_ros's own messages.

rosbags is imported when a function needs it, so that importing :mod:`dac_ros.bags` does not.
"""

from __future__ import annotations

import bisect
import functools
import sys
from pathlib import Path

from .common import (
    IMAGE_TYPES,
    BagError,
)


def camera_info_topic_for(reader, image_topic: str, requested: str | None) -> str | None:
    """The camera_info topic to read: ``requested`` ("" for none), or by default the one
    beside the image topic if the bag has it. Raises BagError if a requested topic is not a
    ``sensor_msgs/CameraInfo`` topic of the bag.
    """
    infos = sorted(
        {c.topic for c in reader.connections if c.msgtype == "sensor_msgs/msg/CameraInfo"}
    )
    if requested is None:
        beside = camera_info_topic_beside(image_topic)
        return beside if beside in infos else None
    if requested == "":
        return None
    if requested not in infos:
        raise BagError(
            f"camera_info topic {requested!r} is not in the bag; CameraInfo topics: "
            f"{', '.join(infos) or 'none'}"
        )
    return requested


def camera_info_topic_beside(image_topic: str) -> str:
    """The ``sensor_msgs/CameraInfo`` topic image_transport pairs with an image topic (the
    node's rule): ``/cam/image_raw`` and ``/cam/image_raw/compressed`` -> ``/cam/camera_info``.
    """
    base = image_topic.removesuffix("/compressed")
    return base.rsplit("/", 1)[0] + "/camera_info"


class BagCameras:
    """The valid camera models of a bag's camera_info topic, by stamp: a frame gets the one
    of its own stamp, else the last one before it, else the first (fixed intrinsics, as the
    node assumes). ``refused``: camera_info records that failed validation.
    """

    def __init__(self, reader, topic: str | None):
        from ..camera import CameraModel

        self.topic = topic
        self.stamps: list[int] = []
        self.models: list = []
        self.refused = 0
        connections = [
            c
            for c in reader.connections
            if topic is not None and c.topic == topic and c.msgtype == "sensor_msgs/msg/CameraInfo"
        ]
        if not connections:
            return
        found = []
        for connection, _, rawdata in reader.messages(connections=connections):
            try:
                msg = reader.deserialize(rawdata, connection.msgtype)
                model = CameraModel.from_camera_info(msg)
            except Exception:  # a record that does not decode, or an invalid calibration
                self.refused += 1
                continue
            found.append((msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec, model))
        found.sort(key=lambda item: item[0])
        self.stamps = [stamp for stamp, _ in found]
        self.models = [model for _, model in found]

    def __len__(self) -> int:
        return len(self.models)

    def for_stamp(self, stamp_ns: int):
        """The camera model of an image stamped ``stamp_ns`` (ns), or None if there is none."""
        if not self.models:
            return None
        index = bisect.bisect_right(self.stamps, stamp_ns) - 1
        return self.models[max(index, 0)]


def check_imu_topic(reader, topic: str) -> None:
    """BagError when the bag has no ``sensor_msgs/Imu`` topic ``topic`` (naming those it has)."""
    if not any(c.topic == topic and c.msgtype == "sensor_msgs/msg/Imu" for c in reader.connections):
        found = sorted({c.topic for c in reader.connections if c.msgtype == "sensor_msgs/msg/Imu"})
        raise BagError(
            f"no sensor_msgs/Imu topic {topic} in the bag (Imu topics: "
            f"{', '.join(found) or 'none'})"
        )


class BagGyro:
    """The gyro samples of a bag's ``sensor_msgs/Imu`` topic, all read first and put in stamp
    order (a bag records in arrival order), in a :class:`~dac_ros.gyro.GyroBuffer`. Samples
    that do not decode, are not finite or repeat a stamp are ``refused``.

    Raises
    ------
    BagError
        The bag has no ``sensor_msgs/Imu`` topic of that name.
    """

    def __init__(self, reader, topic: str, config=None):
        from ..gyro import GyroBuffer

        self.topic = topic
        self.buffer = GyroBuffer(config, keep=float("inf"))
        self.refused = 0
        check_imu_topic(reader, topic)
        connections = [
            c for c in reader.connections if c.topic == topic and c.msgtype == "sensor_msgs/msg/Imu"
        ]
        samples = []
        for connection, _, rawdata in reader.messages(connections=connections):
            try:
                msg = reader.deserialize(rawdata, connection.msgtype)
                rate = msg.angular_velocity
                samples.append(
                    (
                        msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec,
                        (rate.x, rate.y, rate.z),
                    )
                )
            except Exception:
                self.refused += 1
        samples.sort(key=lambda sample: sample[0])
        for stamp, rate in samples:
            self.refused += self.buffer.add(stamp, rate) is not None

    def __len__(self) -> int:
        return len(self.buffer)


def gyro_config_from(settings: dict | None):
    """The :class:`~dac_ros.gyro.GyroConfig` of the ``imu.*`` settings (the node's names, e.g.
    :func:`~dac_ros.config.imu_settings_from_file`), the defaults for those not given;
    BagError when they are invalid.
    """
    from ..config import SETTINGS_BY_NAME
    from ..gyro import GyroConfig

    def value(name):
        return (settings or {}).get(name, SETTINGS_BY_NAME[name].default)

    try:
        x, y, z, w = (float(value(f"imu.camera_from_imu.{axis}")) for axis in "xyzw")
        return GyroConfig(
            time_offset=float(value("imu.time_offset")),
            max_gap=float(value("imu.max_gap")),
            camera_from_imu=(x, y, z, w),
        )
    except (TypeError, ValueError) as error:
        raise BagError(f"imu: {error}") from None


def typestore_with_dac_messages():
    """The ROS 2 Kilted typestore plus this package's message definitions (read from msg/)."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_KILTED)
    types = {}
    for name in ("Correspondences", "OcclusionMaps"):
        types.update(get_types_from_msg(message_definition(name), f"dac_ros/msg/{name}"))
    store.register(types)
    return store


def message_definition(name: str) -> str:
    """Text of ``msg/<name>.msg``: from the installed share/ (pip or colcon), else the source."""
    candidates = [
        Path(sys.prefix) / "share" / "dac_ros" / "msg" / f"{name}.msg",
        Path(__file__).resolve().parents[1] / "msg" / f"{name}.msg",
    ]
    try:
        from ament_index_python.packages import get_package_share_directory

        candidates.insert(0, Path(get_package_share_directory("dac_ros")) / "msg" / f"{name}.msg")
    except Exception:  # ament index absent or package not registered there
        pass
    for path in candidates:
        if path.is_file():
            return path.read_text()
    raise BagError(f"cannot find the definition of dac_ros/msg/{name}")


def open_image_topic(reader, topic: str):
    """The connections of an image topic.

    Parameters
    ----------
    reader : rosbags.highlevel.AnyReader
        Opened.
    topic : str

    Returns
    -------
    list of rosbags connections
        Those of ``topic``.

    Raises
    ------
    BagError
        ``topic`` is absent or not an image type; the message lists the bag's image topics.
    """
    images = sorted({c.topic for c in reader.connections if c.msgtype in IMAGE_TYPES})
    listed = clipped(", ".join(images) or "none", 4 * ECHO_CHARS)
    connections = [c for c in reader.connections if c.topic == topic]
    if topic in getattr(reader, "unreadable", {}):
        raise BagError(f"topic {clipped(topic)!r}: {reader.unreadable[topic]}")
    if not connections:
        raise BagError(f"topic {clipped(topic)!r} is not in the bag; image topics: {listed}")
    types = {c.msgtype for c in connections}
    if not types <= set(IMAGE_TYPES):
        raise BagError(
            f"topic {clipped(topic)!r} has type {clipped(', '.join(sorted(types)))}, expected "
            f"sensor_msgs/msg/Image or CompressedImage; image topics: {listed}"
        )
    return connections


#: Characters of a name or message taken from a bag that an error line echoes at most.
ECHO_CHARS = 120


def clipped(text, limit: int = ECHO_CHARS) -> str:
    """``text`` as it is if short, else its start and how long it was: what a bag says
    (a type name, a topic, rosbags' error) goes into one readable error line.
    """
    text = str(text)
    return text if len(text) <= limit else f"{text[:limit]}... ({len(text)} characters)"


def open_reader(input_bag: Path, store):
    """An opened reader (rosbags' AnyReader), or BagError naming what is wrong with
    ``input_bag``.

    A connection whose message definition cannot be read (malformed, nested beyond
    Python's recursion limit, self-referential, a hash that does not match) is left out of
    ``reader.connections`` and named in ``reader.unreadable`` (topic -> reason), so one bad
    topic costs only itself: :func:`open_image_topic` says so if it is the one asked for.
    """
    if not input_bag.exists():
        raise BagError(f"input bag {input_bag} does not exist")
    try:
        reader = _topic_tolerant_reader()([input_bag], default_typestore=store)
        reader.open()
    except Exception as error:  # rosbags raises several types for "not a bag"
        raise BagError(f"cannot open {input_bag} as a bag: {clipped(error, 300)}") from None
    return reader


@functools.cache  # one class, made at the first use (rosbags is imported only then)
def _topic_tolerant_reader():
    """AnyReader whose message definitions are read one connection at a time.

    ``AnyReader._open`` registers the definitions of every connection at once, so one that
    fails makes the whole bag unreadable; this is its loop (rosbags 0.10-0.11) with each
    connection's definition and hash check in a ``try`` of its own.
    """
    from rosbags.highlevel import AnyReader
    from rosbags.interfaces import MessageDefinitionFormat
    from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg, get_typestore

    def definitions_of(connection) -> dict:
        if connection.msgdef.format == MessageDefinitionFormat.MSG:
            return dict(get_types_from_msg(connection.msgdef.data, connection.msgtype))
        sep = "=" * 80 + "\n"
        data = connection.msgdef.data
        types: dict = {}
        if data.startswith(f"{sep}IDL: "):
            for msgdef in data.split(sep)[1:]:
                types.update(get_types_from_idl(msgdef.split("\n", 1)[1]))
        else:
            types.update(get_types_from_idl(data))
        return types

    class TopicTolerantReader(AnyReader):
        unreadable: dict[str, str]

        def _open(self) -> None:
            assert self.stack
            for reader in self.readers:
                self.stack.enter_context(reader)
            connections = [c for r in self.readers for c in r.connections]
            typestore = get_typestore(Stores.EMPTY)
            self.unreadable = {}
            defined = [c for c in connections if c.msgdef.format != MessageDefinitionFormat.NONE]
            if not defined:
                if self.default_typestore is None:
                    raise ValueError("the bag has no message definitions")
                typestore.register(self.default_typestore.fielddefs)
            digest_of = (
                typestore.hash_rihs01 if self.is2 else lambda t: typestore.generate_msgdef(t)[1]
            )
            for connection in defined:
                try:
                    typestore.register(definitions_of(connection))
                    if connection.digest and digest_of(connection.msgtype) != connection.digest:
                        raise ValueError("its hash does not match its definition")
                except Exception as error:  # RecursionError too: a definition too deep
                    self.unreadable[connection.topic] = (
                        f"the definition of {clipped(connection.msgtype)} cannot be read: "
                        f"{type(error).__name__}: {clipped(error)}"
                    )
            self.connections = [c for c in connections if c.topic not in self.unreadable]
            self.typestore = typestore

    return TopicTolerantReader


def records(reader, connections, bag, **options):
    """``reader.messages(connections=connections, **options)``, with a record that cannot be
    read (a chunk whose checksum does not match, a file cut short) turned into BagError
    naming the bag, how many records were read before it and the last one's log time.
    """
    read, last = 0, None
    iterator = iter(reader.messages(connections=connections, **options))
    while True:
        try:
            record = next(iterator)
        except StopIteration:
            return
        except Exception as error:
            after = f" (log time {last / 1e9:.9f} s)" if last is not None else ""
            topics = clipped(", ".join(sorted({c.topic for c in connections})))
            raise BagError(
                f"cannot read record {read + 1} of {topics} in {bag} after {read} "
                f"read{after}: {type(error).__name__}: {clipped(error)}"
            ) from None
        read, last = read + 1, record[1]
        yield record
