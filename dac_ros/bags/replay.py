"""Bag replay (``dac_play``): a bag's image records published with rclpy at their recorded
pace (or a multiple of it), optionally with ``/clock``, for a running ``dac_node``.

The only module of :mod:`dac_ros.bags` that imports rclpy (when :func:`play_bag` runs).
"""

from __future__ import annotations

import time
from pathlib import Path

from .common import (
    BagError,
    Progress,
)
from .inputs import (
    open_image_topic,
    open_reader,
    records,
    typestore_with_dac_messages,
)


def play_bag(
    input_bag,
    topic: str,
    *,
    rate: float = 1.0,
    loop: bool = False,
    start: float = 0.0,
    clock: bool = False,
    remap_to: str | None = None,
    reliable: bool = True,
    context=None,
    max_loops: int | None = None,
    wait_for_subscriber: float = 5.0,
) -> int:
    """Publish ``topic`` of ``input_bag`` with its recorded timing scaled by ``1 / rate``.

    Records are published as their raw CDR bytes (no re-encoding). Playback starts once a
    subscriber is matched, or after ``wait_for_subscriber`` seconds, so the first frames are
    not sent into the void.

    Parameters
    ----------
    input_bag : str or Path
    topic : str
    rate : float
        Speed factor (2 = twice as fast).
    loop : bool
        Start again at the end (``max_loops`` times at most, if given).
    start : float
        Seconds to skip from the first message of ``topic``.
    clock : bool
        Also publish ``/clock`` (rosgraph_msgs/Clock) with the log time, for nodes with
        ``use_sim_time``.
    remap_to : str, optional
        Publish there instead of the recorded topic name.
    reliable : bool
        Reliable (like rosbag2) or best-effort QoS.
    context : rclpy.context.Context, optional

    Returns
    -------
    int
        Messages published.

    Raises
    ------
    BagError
        A missing or unreadable bag, a record that cannot be read (the messages published
        before it stay published), an unknown topic, ``rate <= 0``, ``start`` negative,
        infinite or past the end of the bag.
    """
    import rclpy
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import CompressedImage, Image

    _check_arguments(rate, start, wait_for_subscriber)
    input_bag = Path(input_bag)
    store = typestore_with_dac_messages()
    published = 0
    reader = open_reader(input_bag, store)
    try:
        connections = open_image_topic(reader, topic)
        first = next(records(reader, connections, input_bag), None)
        if first is None:
            raise BagError(f"topic {topic!r} has no messages in {input_bag}")
        start_ns = first[1] + int(start * 1e9)
        if start_ns > reader.end_time:
            raise BagError(
                f"--start {start:g} s is past the end of {input_bag}: it spans "
                f"{(reader.end_time - first[1]) / 1e9:.3f} s from the first "
                f"message of {topic!r}"
            )
        msg_type = CompressedImage if connections[0].msgtype.endswith("CompressedImage") else Image
        node = rclpy.create_node("dac_play", context=context)
        qos = QoSProfile(
            depth=10,
            durability=DurabilityPolicy.VOLATILE,
            reliability=(ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT),
        )
        publisher = node.create_publisher(msg_type, remap_to or topic, qos)
        clock_pub = node.create_publisher(Clock, "/clock", 10) if clock else None
        _wait_for_subscriber(node, publisher, wait_for_subscriber)
        loops = 0
        total = sum(c.msgcount for c in connections)
        bar = Progress(
            "dac_play",
            "messages published",
            None if loop and max_loops is None else total * (max_loops or 1),
        )
        try:
            while True:
                recorded = records(reader, connections, input_bag, start=start_ns)
                published = _play(recorded, start_ns, rate, publisher, clock_pub, bar, published)
                loops += 1
                if published == 0:
                    raise BagError(
                        f"nothing to play: no message of {topic!r} from --start {start:g} s on"
                    )
                if not loop or (max_loops is not None and loops >= max_loops):
                    break
            bar.end()
            # Reliable subscribers get the last records before the process goes away.
            from rclpy.duration import Duration

            publisher.wait_for_all_acked(Duration(seconds=5))
            time.sleep(0.5)  # and best-effort ones, which send no acknowledgements
        finally:
            node.destroy_node()
    finally:
        reader.close()
    return published


def _check_arguments(rate: float, start: float, wait_for_subscriber: float) -> None:
    if not rate > 0:
        raise BagError(f"--rate must be > 0, got {rate}")
    if not 0 <= start < float("inf"):
        raise BagError(f"--start must be a number of seconds >= 0, got {start}")
    if not 0 <= wait_for_subscriber < float("inf"):
        raise BagError(f"--wait-for-subscriber must be seconds >= 0, got {wait_for_subscriber}")


def _wait_for_subscriber(node, publisher, seconds: float) -> None:
    """Wait until a subscriber is matched, at most ``seconds``; say so if none came."""
    deadline = time.monotonic() + seconds
    while publisher.get_subscription_count() == 0 and time.monotonic() < deadline:
        time.sleep(0.05)
    if publisher.get_subscription_count() == 0:
        node.get_logger().warning(
            f"no subscriber on {publisher.topic_name} after {seconds:.0f} s; playing anyway"
        )


def _play(recorded, start_ns: int, rate: float, publisher, clock_pub, bar, published: int) -> int:
    """Publish ``recorded`` (log time ns, raw CDR) at their pace from ``start_ns`` scaled by
    ``1 / rate``, with ``/clock`` if ``clock_pub``; returns ``published`` plus their count.
    """
    from rosgraph_msgs.msg import Clock

    wall_start = time.monotonic()
    for _, timestamp, rawdata in recorded:
        bar.update(published)
        due = wall_start + (timestamp - start_ns) / 1e9 / rate
        while (delay := due - time.monotonic()) > 0:
            time.sleep(min(delay, 0.05))
        if clock_pub is not None:
            clock_msg = Clock()
            clock_msg.clock.sec, clock_msg.clock.nanosec = divmod(timestamp, 10**9)
            clock_pub.publish(clock_msg)
        publisher.publish(bytes(rawdata))
        published += 1
    return published
