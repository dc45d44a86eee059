"""Bag replay (``dac_play``): a bag's records (an image topic with its camera_info and IMU,
any list of topics, or all) published with rclpy in log-time order at their recorded pace
(or a multiple of it), optionally with ``/clock``, for a running ``dac_node``.

The only module of :mod:`dac_ros.bags` that imports rclpy (when :func:`play_bag` runs).
"""

from __future__ import annotations

import importlib
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from .common import (
    IMAGE_TYPES,
    BagError,
    Progress,
)
from .inputs import (
    ECHO_CHARS,
    camera_info_topic_beside,
    clipped,
    open_image_topic,
    open_reader,
    records,
    typestore_with_dac_messages,
)

CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
IMU = "sensor_msgs/msg/Imu"


@dataclass(frozen=True)
class PlayOptions:
    """How :func:`play_bag` plays.

    Attributes
    ----------
    companions : bool
        With the topics named, also play what a ``dac_node`` reads beside each image topic:
        its ``sensor_msgs/CameraInfo`` topic (``/cam/camera_info`` beside
        ``/cam/image_raw``) and every ``sensor_msgs/Imu`` topic, where the bag has them.
    rate : float
        Speed factor (2 = twice as fast), > 0.
    loop : bool
        Start again at the end (``max_loops`` times at most, if given).
    max_loops : int, optional
    start : float
        Seconds to skip from the first message played (>= 0).
    clock : bool
        Also publish ``/clock`` (rosgraph_msgs/Clock) with each record's log time, for nodes
        with ``use_sim_time``.
    remap_to : str, optional
        Publish the (one) image topic there instead, its camera_info beside the new name.
    remap : mapping of str to str
        Recorded topic name -> name to publish on, for any topic.
    reliable : bool
        Reliable (like rosbag2) or best-effort QoS.
    wait_for_subscriber : float
        Seconds to wait for a subscriber before playing anyway.
    """

    companions: bool = True
    rate: float = 1.0
    loop: bool = False
    max_loops: int | None = None
    start: float = 0.0
    clock: bool = False
    remap_to: str | None = None
    remap: Mapping[str, str] = field(default_factory=dict)
    reliable: bool = True
    wait_for_subscriber: float = 5.0

    def __post_init__(self):
        if not self.rate > 0:
            raise BagError(f"--rate must be > 0, got {self.rate}")
        if not 0 <= self.start < float("inf"):
            raise BagError(f"--start must be a number of seconds >= 0, got {self.start}")
        if not 0 <= self.wait_for_subscriber < float("inf"):
            raise BagError(
                f"--wait-for-subscriber must be seconds >= 0, got {self.wait_for_subscriber}"
            )


def play_bag(
    input_bag,
    topic: str | Sequence[str] | None = None,
    options: PlayOptions | None = None,
    *,
    context=None,
    counts: dict[str, int] | None = None,
) -> int:
    """Publish topics of ``input_bag`` in log-time order with their recorded timing scaled by
    ``1 / options.rate``, as ``ros2 bag play`` does.

    Records are published as their raw CDR bytes (no re-encoding). Playback starts once a
    subscriber is matched on an image topic (on any topic if none is played), or after
    ``options.wait_for_subscriber`` seconds, so the first frames are not sent into the void.

    Parameters
    ----------
    input_bag : str or Path
    topic : str, sequence of str, or None
        The topics to play; None: every topic of the bag whose message type this Python can
        import (the others are named in a warning).
    options : PlayOptions, optional
        Default ``PlayOptions()``: companions, recorded pace, once, reliable, no ``/clock``.
    context : rclpy.context.Context, optional
    counts : dict, optional
        Filled with the messages published per recorded topic.

    Returns
    -------
    int
        Messages published, all topics together.

    Raises
    ------
    BagError
        A missing or unreadable bag, a record that cannot be read (the messages published
        before it stay published), an unknown topic or one whose type cannot be imported,
        ``start`` past the end of the bag.
    """
    import rclpy

    options = PlayOptions() if options is None else options
    input_bag = Path(input_bag)
    store = typestore_with_dac_messages()
    counts = {} if counts is None else counts
    reader = open_reader(input_bag, store)
    try:
        named = [topic] if isinstance(topic, str) else None if topic is None else list(topic)
        connections, skipped = connections_to_play(reader, named, options.companions)
        start_ns = _start_ns(reader, connections, input_bag, options.start)
        node = rclpy.create_node("dac_play", context=context)
        try:
            for name, why in skipped:
                node.get_logger().warning(f"not playing {name}: {why}")
            publishers, clock_pub = _publishers(node, connections, options)
            images = [publishers[c.topic] for c in connections if c.msgtype in IMAGE_TYPES]
            _wait_for_subscriber(
                node, images or list(publishers.values()), options.wait_for_subscriber
            )
            total = sum(c.msgcount for c in connections)
            bar = Progress(
                "dac_play",
                "messages published",
                None
                if options.loop and options.max_loops is None
                else total * (options.max_loops or 1),
            )
            published = loops = 0
            while True:
                recorded = records(reader, connections, input_bag, start=start_ns)
                published = _play(
                    recorded, start_ns, options.rate, publishers, clock_pub, bar, published, counts
                )
                loops += 1
                if published == 0:
                    raise BagError(f"nothing to play from --start {options.start:g} s on")
                if not options.loop or (
                    options.max_loops is not None and loops >= options.max_loops
                ):
                    break
            bar.end()
            _flush(publishers)
        finally:
            node.destroy_node()
    finally:
        reader.close()
    return published


def _start_ns(reader, connections, input_bag: Path, start: float) -> int:
    """The log time playback starts at: ``start`` s after the first message played;
    BagError when the topics have no messages or ``start`` is past the end.
    """
    first = next(records(reader, connections, input_bag), None)
    if first is None:
        raise BagError(
            f"{', '.join(sorted({c.topic for c in connections}))} has no messages in {input_bag}"
        )
    start_ns = first[1] + int(start * 1e9)
    if start_ns > reader.end_time:
        raise BagError(
            f"--start {start:g} s is past the end of {input_bag}: it spans "
            f"{(reader.end_time - first[1]) / 1e9:.3f} s from the first message played"
        )
    return start_ns


def _publishers(node, connections, options: PlayOptions):
    """One publisher per recorded topic, on its published name (remapped), and ``/clock``'s
    (None without ``options.clock``).
    """
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock

    targets = published_names(connections, options.remap_to, options.remap)
    qos = QoSProfile(
        depth=10,
        durability=DurabilityPolicy.VOLATILE,
        reliability=(
            ReliabilityPolicy.RELIABLE if options.reliable else ReliabilityPolicy.BEST_EFFORT
        ),
    )
    publishers = {}
    for connection in connections:
        if connection.topic not in publishers:
            publishers[connection.topic] = node.create_publisher(
                message_class(connection.msgtype), targets[connection.topic], qos
            )
    clock_pub = node.create_publisher(Clock, "/clock", 10) if options.clock else None
    return publishers, clock_pub


def _flush(publishers) -> None:
    """Reliable subscribers get the last records before the process goes away (and
    best-effort ones, which send no acknowledgements, half a second).
    """
    from rclpy.duration import Duration

    for publisher in publishers.values():
        publisher.wait_for_all_acked(Duration(seconds=5))
    time.sleep(0.5)


def message_class(msgtype: str):
    """The rclpy message class of a bag's type name (``sensor_msgs/msg/Imu``).

    Raises
    ------
    BagError
        The type's Python package is not installed (or has no such message).
    """
    package, _, name = msgtype.rpartition("/")
    try:
        return getattr(importlib.import_module(package.replace("/", ".")), name)
    except (ImportError, AttributeError, ValueError):
        raise BagError(
            f"message type {clipped(msgtype)} is not installed for this Python"
        ) from None


def connections_to_play(reader, named: list[str] | None, companions: bool):
    """The connections to play and the (topic, reason) pairs left out.

    ``named`` None: every topic whose type imports. Else the named topics, each of which must
    be in the bag (an image topic checked as such), and with ``companions`` the camera_info
    beside each image topic and every IMU topic of the bag.
    """
    if named is None:
        chosen, skipped = [], []
        for connection in reader.connections:
            try:
                message_class(connection.msgtype)
            except BagError as error:
                skipped.append((connection.topic, str(error)))
                continue
            chosen.append(connection)
        if not chosen:
            raise BagError("the bag has no topic of a message type installed here")
        return chosen, skipped
    topics = list(dict.fromkeys(named))
    by_topic = {c.topic: c for c in reader.connections}
    for name in topics:
        if name not in by_topic:
            found = clipped(", ".join(sorted(by_topic)) or "none", 4 * ECHO_CHARS)
            if name in getattr(reader, "unreadable", {}):
                raise BagError(f"topic {clipped(name)!r}: {reader.unreadable[name]}")
            raise BagError(f"topic {clipped(name)!r} is not in the bag; its topics: {found}")
        if by_topic[name].msgtype in IMAGE_TYPES:
            open_image_topic(reader, name)
    if companions:
        for name in list(topics):
            if by_topic[name].msgtype in IMAGE_TYPES:
                beside = camera_info_topic_beside(name)
                if beside in by_topic and by_topic[beside].msgtype == CAMERA_INFO:
                    topics.append(beside)
        topics += [c.topic for c in reader.connections if c.msgtype == IMU]
    chosen_topics = set(topics)
    chosen = [c for c in reader.connections if c.topic in chosen_topics]
    for connection in chosen:
        message_class(connection.msgtype)
    return chosen, []


def published_names(connections, remap_to: str | None, remap: Mapping[str, str]) -> dict:
    """Recorded topic -> the name it is published on (``remap_to`` moves the one image topic
    and its camera_info beside it; ``remap`` any topic).
    """
    names = {c.topic: c.topic for c in connections}
    if remap_to is not None:
        images = sorted({c.topic for c in connections if c.msgtype in IMAGE_TYPES})
        if len(images) != 1:
            raise BagError(
                f"--remap-to needs exactly one image topic played, not {len(images)} "
                f"({', '.join(images) or 'none'}); use --remap FROM:=TO"
            )
        names[images[0]] = remap_to
        beside = camera_info_topic_beside(images[0])
        if beside in names:
            names[beside] = camera_info_topic_beside(remap_to)
    unknown = sorted(set(remap) - set(names))
    if unknown:
        raise BagError(f"--remap names {', '.join(unknown)}, which is not played")
    names.update(remap)
    return names


def _wait_for_subscriber(node, publishers, seconds: float) -> None:
    """Wait until one of ``publishers`` has a subscriber, at most ``seconds``; say so if none
    came.
    """
    deadline = time.monotonic() + seconds

    def matched() -> bool:
        return any(publisher.get_subscription_count() > 0 for publisher in publishers)

    while not matched() and time.monotonic() < deadline:
        time.sleep(0.05)
    if not matched():
        names = ", ".join(publisher.topic_name for publisher in publishers)
        node.get_logger().warning(f"no subscriber on {names} after {seconds:.0f} s; playing anyway")


def _play(
    recorded, start_ns: int, rate: float, publishers, clock_pub, bar, published: int, counts
) -> int:
    """Publish ``recorded`` (connection, log time ns, raw CDR) at their pace from ``start_ns``
    scaled by ``1 / rate``, each on its topic's publisher, with ``/clock`` if ``clock_pub``;
    returns ``published`` plus their count (``counts`` per topic).
    """
    from rosgraph_msgs.msg import Clock

    wall_start = time.monotonic()
    for connection, timestamp, rawdata in recorded:
        bar.update(published)
        due = wall_start + (timestamp - start_ns) / 1e9 / rate
        while (delay := due - time.monotonic()) > 0:
            time.sleep(min(delay, 0.05))
        if clock_pub is not None:
            clock_msg = Clock()
            clock_msg.clock.sec, clock_msg.clock.nanosec = divmod(timestamp, 10**9)
            clock_pub.publish(clock_msg)
        publishers[connection.topic].publish(bytes(rawdata))
        counts[connection.topic] = counts.get(connection.topic, 0) + 1
        published += 1
    return published
