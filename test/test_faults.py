"""Fuzzing the input path: thousands of random and mutated Image / CompressedImage messages.

Seeded, so every run presents the same messages. The contract under test: decoding and the
frame path either return a result or raise ``ValueError`` (the documented error, which the
node and dac_bag turn into a counted, logged skip); nothing else escapes, the input message is
never modified, and matching is correct again as soon as valid frames come back.
"""

from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from dac_ros.config import pipeline_config
from dac_ros.image_codec import ENCODINGS, message_to_gray
from dac_ros.testing import astronaut_sequence, png_claiming

pytestmark = pytest.mark.dds

SEED = 20261214
ENCODING_NAMES = sorted(ENCODINGS) + ["", "hsv9", "mono8 ", "MONO8", "bgr8\0", "16FC1"]


@pytest.fixture(scope="module")
def sequence():
    return astronaut_sequence(3, seed=4)


def random_raw(rng) -> SimpleNamespace:
    """An Image-like message with random fields: sizes (zero, odd, huge), encodings (real and
    not), steps and data lengths near and far from consistent.
    """
    encoding = str(rng.choice(ENCODING_NAMES))
    height = int(rng.choice([0, 1, 2, 3, 7, 16, 33, 2**16, 2**31 - 1]))
    width = int(rng.choice([0, 1, 2, 5, 8, 31, 64, 2**16]))
    bpp = ENCODINGS[encoding].bytes_per_pixel if encoding in ENCODINGS else int(rng.integers(1, 9))
    step = int(max(0, width * bpp + rng.choice([0, 0, 0, -1, 1, 3, -width])))
    rows = height * 3 // 2 if encoding in ("nv12", "nv21") else height
    size = min(rows * step, 1 << 16)
    size = int(max(0, size + rng.choice([0, 0, 0, -1, 1, -step, 17])))
    return raw_message(rng, height, width, encoding, step, size)


def raw_message(rng, height, width, encoding, step, size) -> SimpleNamespace:
    """An Image-like message with ``size`` random data bytes and a random byte order."""
    return SimpleNamespace(
        height=height,
        width=width,
        encoding=encoding,
        is_bigendian=int(rng.integers(0, 2)),
        step=step,
        data=rng.integers(0, 256, size, dtype=np.uint8).tobytes(),
    )


def valid_raw(rng) -> SimpleNamespace:
    encoding = str(rng.choice(sorted(ENCODINGS)))
    layout = ENCODINGS[encoding]
    height, width = (int(v) * 2 for v in rng.integers(1, 12, 2))
    rows = height * 3 // 2 if layout.planar_rows != 1.0 else height
    step = width * layout.bytes_per_pixel + int(rng.integers(0, 4))
    return raw_message(rng, height, width, encoding, step, rows * step)


def mutated_raw(rng) -> SimpleNamespace:
    msg = valid_raw(rng)
    data = bytearray(msg.data)
    choice = rng.integers(0, 6)
    if choice == 0 and data:
        data = data[: int(rng.integers(0, len(data)))]
    elif choice == 1:
        msg.step = int(rng.integers(0, 3 * msg.step + 1))
    elif choice == 2:
        msg.height, msg.width = msg.width, msg.height
    elif choice == 3:
        msg.encoding = str(rng.choice(ENCODING_NAMES))
    elif choice == 4:
        msg.height = int(msg.height * rng.integers(2, 2**20))
    else:
        for at in rng.integers(0, max(len(data), 1), 5):
            if data:
                data[at] ^= 0xFF
    msg.data = bytes(data)
    return msg


def mutated_compressed(rng) -> SimpleNamespace:
    """PNG/JPEG data of small random images, then cut, flipped, resized in the header,
    replaced by noise or by a claim of a huge image.
    """
    shape = tuple(int(v) for v in rng.integers(1, 40, 2)) + ((3,) if rng.random() < 0.5 else ())
    dtype = np.uint16 if rng.random() < 0.2 else np.uint8
    image = rng.integers(0, np.iinfo(dtype).max, shape, dtype=dtype)
    ext = ".png" if dtype == np.uint16 or rng.random() < 0.5 else ".jpg"
    data = bytearray(cv2.imencode(ext, image)[1].tobytes())
    choice = rng.integers(0, 6)
    if choice == 0:
        data = data[: int(rng.integers(0, len(data)))]
    elif choice == 1:
        for at in rng.integers(0, len(data), int(rng.integers(1, 20))):
            data[at] = int(rng.integers(0, 256))
    elif choice == 2:
        data = bytearray(rng.integers(0, 256, int(rng.integers(0, 200)), dtype=np.uint8).tobytes())
    elif choice == 3:
        data = bytearray(png_claiming(int(rng.integers(1, 2**31)), int(rng.integers(1, 2**31))))
    elif choice == 4:
        data = bytearray(b"\xff\xd8" + bytes(rng.integers(0, 256, 64, dtype=np.uint8)))
    fmt = str(rng.choice(["png", "jpeg", "bgr8; jpeg compressed bgr8", "", "tiff"]))
    return SimpleNamespace(format=fmt, data=bytes(data))


def fuzz_messages(count: int, seed: int = SEED):
    rng = np.random.default_rng(seed)
    makers = (random_raw, valid_raw, mutated_raw, mutated_compressed)
    return [makers[int(rng.integers(0, len(makers)))](rng) for _ in range(count)]


def test_codec_returns_gray_or_raises_value_error_and_never_modifies_the_input():
    outcomes = {"decoded": 0, "rejected": 0}
    for msg in fuzz_messages(4000):
        before = (msg.data, dict(vars(msg)))
        try:
            gray = message_to_gray(msg, max_pixels=1 << 20)
        except ValueError as error:
            assert str(error), msg
            outcomes["rejected"] += 1
        else:
            assert gray.dtype == np.uint8 and gray.ndim == 2 and gray.flags.c_contiguous
            outcomes["decoded"] += 1
        assert msg.data is before[0] and vars(msg) == before[1]
    # both branches are exercised in earnest
    assert outcomes["decoded"] > 800 and outcomes["rejected"] > 800, outcomes


def test_the_frame_path_survives_fuzz_and_matches_correctly_afterwards(sequence):
    from builtin_interfaces.msg import Time
    from std_msgs.msg import Header

    from dac_ros.ros_messages import MessageMatcher, numpy_to_imgmsg

    frames = MessageMatcher(pipeline_config())
    outcomes = {"pair": 0, "first frame": 0, "rejected": 0}
    for k, msg in enumerate(fuzz_messages(1500, seed=SEED + 1)):
        msg.header = Header(
            stamp=Time(sec=10 + k // 30, nanosec=(k % 30) * 33_000_000), frame_id="fuzz"
        )
        try:
            outcomes["first frame" if frames.process(msg) is None else "pair"] += 1
        except ValueError:
            outcomes["rejected"] += 1
    # most decodable fuzz frames differ in size from the one before (a reset), some pair up
    assert outcomes["pair"] > 0 and outcomes["first frame"] > 300 and outcomes["rejected"] > 300, (
        outcomes
    )
    results = []
    for t, frame in enumerate(sequence.frames):
        header = Header(stamp=Time(sec=100, nanosec=t * 33_000_000), frame_id="fuzz")
        msg = numpy_to_imgmsg(frame, "mono8", header)
        results.append(frames.process(msg))
    assert results[0] is None  # the size change from the fuzz frames reset the matcher
    for t, pair in enumerate(results[1:]):
        m = pair.result.matches
        correct = sequence.correct(
            t, pair.result.keypoints1[m[:, 0]], pair.result.keypoints2[m[:, 1]]
        )
        assert correct.mean() >= 0.9 and len(m) > 100


def rclpy_message(msg):
    """The rclpy message with the same fields (values outside the field's type are clipped,
    as a publisher could not send them).
    """
    from sensor_msgs.msg import CompressedImage, Image

    if hasattr(msg, "format"):
        return CompressedImage(format=msg.format, data=msg.data)
    clip = lambda v: int(min(max(v, 0), 2**32 - 1))  # noqa: E731
    return Image(
        height=clip(msg.height),
        width=clip(msg.width),
        encoding=msg.encoding,
        is_bigendian=int(msg.is_bigendian),
        step=clip(msg.step),
        data=msg.data,
    )


def test_the_node_over_dds_counts_every_fuzzed_frame_and_still_matches(
    ros_context, spin_until, sequence
):
    import rclpy
    from rclpy.parameter import Parameter
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import CompressedImage, Image

    from dac_ros.msg import Correspondences
    from dac_ros.node import DacNode
    from dac_ros.ros_messages import numpy_to_imgmsg

    raw_node = DacNode(
        context=ros_context,
        namespace="fuzz",
        parameter_overrides=[
            Parameter("stats_period", value=0.0),
            Parameter("qos_overrides./fuzz/image.subscription.reliability", value="reliable"),
        ],
    )
    packed_node = DacNode(
        context=ros_context,
        namespace="fuzzc",
        parameter_overrides=[
            Parameter("stats_period", value=0.0),
            Parameter("image_transport", value="compressed"),
            Parameter(
                "qos_overrides./fuzzc/image/compressed.subscription.reliability", value="reliable"
            ),
        ],
    )
    client = rclpy.create_node("fuzzer", context=ros_context)
    reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    raw_pub = client.create_publisher(Image, "/fuzz/image", reliable)
    packed_pub = client.create_publisher(CompressedImage, "/fuzzc/image/compressed", reliable)
    results = []
    client.create_subscription(Correspondences, "/fuzz/correspondences", results.append, 10)
    everyone = [raw_node, packed_node, client]
    try:
        assert spin_until(
            everyone,
            lambda: (
                raw_pub.get_subscription_count() > 0
                and packed_pub.get_subscription_count() > 0
                and raw_node.subscription.get_publisher_count() > 0
                and packed_node.subscription.get_publisher_count() > 0
            ),
        )

        def settled(node, count):
            """Every frame received and handled by the worker (processed or rejected)."""
            s = node.stats
            return (
                s.received == count
                and s.busy_since is None
                and not node.slot.occupied
                and s.processed + s.rejected + s.failed == count
            )

        sent = {"raw": 0, "packed": 0}
        for msg in fuzz_messages(600, seed=SEED + 2):
            kind = "packed" if hasattr(msg, "format") else "raw"
            (packed_pub if kind == "packed" else raw_pub).publish(rclpy_message(msg))
            sent[kind] += 1
            node = packed_node if kind == "packed" else raw_node
            # one at a time, so that every fuzzed frame goes through the node's frame path
            assert spin_until(everyone, lambda: settled(node, sent[kind]), timeout=30), (
                node.stats.counts()
            )
        for node in (raw_node, packed_node):
            assert node.stats.failed == 0 and node.stats.dropped == 0, node.stats.counts()
            assert node.stats.rejected > 100 and node.stats.processed > 30, node.stats.counts()
        for t, frame in enumerate(sequence.frames):  # valid frames again: correct matching
            msg = numpy_to_imgmsg(frame, "mono8")
            msg.header.stamp.sec, msg.header.stamp.nanosec = 500, t * 33_000_000
            msg.header.frame_id = "camera"
            raw_pub.publish(msg)
            assert spin_until(everyone, lambda: settled(raw_node, sent["raw"] + t + 1), timeout=30)
        assert spin_until(
            everyone,
            lambda: any(
                r.header.stamp.sec == 500
                and r.current_sequence == r.previous_sequence + 1
                and r.previous_stamp.sec == 500
                and r.previous_stamp.nanosec == 33_000_000
                for r in results
            ),
            timeout=30,
        )
        last = results[-1]
        m = np.column_stack([last.match_previous, last.match_current]).astype(int)
        p1 = np.column_stack([last.previous_x, last.previous_y])[m[:, 0]]
        p2 = np.column_stack([last.current_x, last.current_y])[m[:, 1]]
        assert sequence.correct(1, p1, p2).mean() >= 0.9 and len(m) > 100
    finally:
        for node in (raw_node, packed_node):
            node.stop()
            node.destroy_node()
        client.destroy_node()
