"""The live view: dac_node's Foxglove WebSocket, read by a real WebSocket client speaking the
Foxglove protocol (subprotocol foxglove.sdk.v1: serverInfo, advertise, subscribe, binary
message data), its protobuf payloads decoded with the schemas the server advertised.
"""

import asyncio
import base64
import json
import struct
import threading

import cv2
import numpy as np
import pytest
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image

from dac_ros.ros_messages import numpy_to_imgmsg
from dac_ros.testing import astronaut_sequence

pytestmark = pytest.mark.dds

SUBPROTOCOL = "foxglove.sdk.v1"
MESSAGE_DATA = 0x01  # binary opcode: uint32 subscription id, uint64 log time (ns), payload


class FoxgloveClient:
    """Connects to ``url`` on its own thread, subscribes to every advertised channel and keeps
    ``server_info``, ``channels`` (topic -> advertisement) and ``received`` (topic -> [(log
    time ns, decoded message)]); protobuf payloads become dicts, JSON payloads dicts.
    """

    def __init__(self, url: str):
        self.url = url
        self.server_info: dict | None = None
        self.channels: dict[str, dict] = {}
        self.received: dict[str, list] = {}
        self.subscribed = threading.Event()
        self.error: BaseException | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self):
        try:
            asyncio.run(self._converse())
        except BaseException as error:  # reported by the test
            self.error = error
            self.subscribed.set()

    async def _converse(self):
        import websockets

        async with websockets.connect(self.url, subprotocols=[SUBPROTOCOL]) as socket:
            decoders = {}
            while not self._stop.is_set():
                try:
                    frame = await asyncio.wait_for(socket.recv(), timeout=0.1)
                except asyncio.TimeoutError:
                    continue
                if isinstance(frame, str):
                    message = json.loads(frame)
                    if message["op"] == "serverInfo":
                        self.server_info = message
                    elif message["op"] == "advertise":
                        for channel in message["channels"]:
                            self.channels[channel["topic"]] = channel
                            decoders[channel["id"]] = (channel["topic"], decoder(channel))
                        by_subscription = list(decoders)
                        await socket.send(
                            json.dumps(
                                {
                                    "op": "subscribe",
                                    "subscriptions": [
                                        {"id": k, "channelId": c}
                                        for k, c in enumerate(by_subscription)
                                    ],
                                }
                            )
                        )
                        self._subscriptions = by_subscription
                        self.subscribed.set()
                    continue
                opcode, subscription, log_time = struct.unpack_from("<BIQ", frame, 0)
                if opcode != MESSAGE_DATA:
                    continue
                topic, decode = decoders[self._subscriptions[subscription]]
                self.received.setdefault(topic, []).append((log_time, decode(frame[13:])))

    def close(self):
        self._stop.set()
        self._thread.join(timeout=10)


def decoder(channel: dict):
    """Decode payload bytes -> dict, from the advertised schema (protobuf FileDescriptorSet, or
    JSON).
    """
    if channel["encoding"] == "json":
        return lambda payload: json.loads(payload)
    from google.protobuf import descriptor_pb2, descriptor_pool, json_format, message_factory

    files = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(channel["schema"]))
    pool = descriptor_pool.DescriptorPool()
    for file in files.file:
        pool.Add(file)
    cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(channel["schemaName"]))

    def decode(payload):
        message = cls.FromString(payload)
        as_dict = json_format.MessageToDict(message, preserving_proto_field_name=True)
        if channel["schemaName"] == "foxglove.CompressedImage":
            as_dict["data"] = message.data  # bytes, not base64
        return as_dict

    return decode


def stamp_of(message: dict) -> str:
    return message["timestamp"]  # RFC 3339 text from json_format: compared as given


@pytest.fixture
def live_node(ros_context, spin_until):
    from dac_ros.node import DacNode

    overrides = {
        "stats_period": 0.0,
        "live_view.enabled": True,
        "live_view.port": 0,
        "live_view.trail_length": 4,
    }
    node = DacNode(
        context=ros_context,
        parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()],
    )
    yield node
    node.stop()
    node.destroy_node()


def test_a_foxglove_client_sees_images_and_their_annotations(ros_context, spin_until, live_node):
    import rclpy

    from dac_ros.msg import Correspondences, OcclusionMaps

    sequence = astronaut_sequence(5, seed=2)
    harness = rclpy.create_node("live_harness", context=ros_context)
    publisher = harness.create_publisher(
        Image, "image", QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    )
    correspondences, maps = [], []
    harness.create_subscription(Correspondences, "correspondences", correspondences.append, 10)
    harness.create_subscription(OcclusionMaps, "occlusion_maps", maps.append, 10)
    view = live_node.live_view
    assert view is not None and view.port > 0
    client = FoxgloveClient(view.url)
    try:
        assert client.subscribed.wait(30) and client.error is None, client.error
        nodes = [live_node, harness]
        assert spin_until(
            nodes,
            lambda: (
                view.image.has_sinks()
                and view.annotations.has_sinks()
                and view.statistics.has_sinks()
            ),
            timeout=30,
        )
        assert spin_until(
            nodes,
            lambda: (
                publisher.get_subscription_count() > 0
                and live_node.subscription.get_publisher_count() > 0
            ),
            timeout=30,
        )
        stamps = []
        for t, frame in enumerate(sequence.frames):
            msg = numpy_to_imgmsg(frame, "mono8")
            msg.header.stamp.sec, msg.header.stamp.nanosec = 100 + t, 5_000 * t
            msg.header.frame_id = "camera"
            stamps.append(100 * 10**9 + t * 10**9 + 5_000 * t)
            publisher.publish(msg)
            assert spin_until(
                nodes, lambda t=t: live_node.stats.processed == t + 1 and len(maps) == t, timeout=60
            )
        pairs = len(sequence.frames) - 1
        received = client.received
        assert spin_until(
            nodes,
            lambda: all(
                len(received.get(topic, [])) >= pairs
                for topic in ("/image/compressed", "/dac_node/annotations", "/dac_node/statistics")
            ),
            timeout=30,
        )
    finally:
        client.close()
        harness.destroy_node()

    assert client.server_info["name"] == "/dac_node"
    kinds = {topic: (c["encoding"], c["schemaName"]) for topic, c in client.channels.items()}
    assert kinds["/image/compressed"] == ("protobuf", "foxglove.CompressedImage")
    assert kinds["/dac_node/annotations"] == ("protobuf", "foxglove.ImageAnnotations")
    assert kinds["/dac_node/statistics"][0] == "json"

    images = received["/image/compressed"]
    annotations = received["/dac_node/annotations"]
    statistics = received["/dac_node/statistics"]
    assert [log_time for log_time, _ in images] == stamps[1:]  # one per pair, stamped
    assert [log_time for log_time, _ in annotations] == stamps[1:]
    for (_, image), (_, notes), (_, stats), corr, occ in zip(
        images, annotations, statistics, correspondences, maps
    ):
        assert stamp_of(image) == stamp_of(notes["points"][0])  # the panel pairs them by it
        assert image["frame_id"] == "camera" and image["format"] == "jpeg"
        gray = cv2.imdecode(np.frombuffer(image["data"], np.uint8), cv2.IMREAD_GRAYSCALE)
        assert gray.shape == (480, 640)
        trails, matches, occluded, unconfirmed = notes["points"]
        assert (matches["type"], occluded["type"]) == ("LINE_LIST", "POINTS")
        expected = np.empty((2 * len(corr.match_previous), 2))
        expected[0::2] = np.column_stack([corr.previous_x, corr.previous_y])[
            list(corr.match_previous)
        ]
        expected[1::2] = np.column_stack([corr.current_x, corr.current_y])[list(corr.match_current)]
        drawn = np.array([(p.get("x", 0.0), p.get("y", 0.0)) for p in matches["points"]])
        np.testing.assert_allclose(drawn, expected + 0.5, atol=1e-4)  # Foxglove's pixel origin
        states = np.array(occ.current_state)
        not_seen = (states == OcclusionMaps.OCCLUDED) | (states == OcclusionMaps.OUT_OF_VIEW)
        assert len(occluded.get("points", [])) == int(not_seen.sum())
        assert len(unconfirmed.get("points", [])) == int(
            (states == OcclusionMaps.UNCONFIRMED).sum()
        )
        # Trails: each current track's last trail_length (4) positions, so min(length, 4) - 1
        # segments of 2 points for a track seen in `length` frames.
        lengths = np.minimum(np.array(corr.current_track_lengths), 4)
        assert len(trails.get("points", [])) == 2 * int((lengths - 1).sum())
        assert notes["texts"][0]["text"].startswith(f"{len(corr.match_previous)} matches, ")
        assert stats["matches"] == len(corr.match_previous)
        assert stats["sequence"] == corr.current_sequence
    segments = [len(n["points"][0].get("points", [])) // 2 for _, n in annotations]
    assert segments[-1] > 1.5 * segments[0]  # the trails grow with the tracks


def test_live_view_refuses_a_port_in_use_by_name(ros_context):
    import os
    import socket
    import subprocess
    import sys

    from dac_ros.live_view import LiveViewUnavailable
    from dac_ros.node import DacNode

    taken = socket.socket()
    taken.bind(("127.0.0.1", 0))
    taken.listen()
    port = taken.getsockname()[1]
    try:
        with pytest.raises(
            LiveViewUnavailable,
            match=f"live view: port {port} on 127.0.0.1 is in use .*: set live_view.port to a "
            "free port, or to 0 for any free one",
        ):
            DacNode(
                context=ros_context,
                parameter_overrides=[
                    Parameter("live_view.enabled", value=True),
                    Parameter("live_view.port", value=port),
                ],
            )
        node = subprocess.run(
            [os.path.join(os.path.dirname(sys.executable), "dac_node"), "--ros-args"]
            + ["-p", "live_view.enabled:=true", "-p", f"live_view.port:={port}"],
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert node.returncode == 2, node.stderr
        assert f"dac_node: error: live view: port {port} on 127.0.0.1 is in use" in node.stderr
        assert "invalid parameter" not in node.stderr
    finally:
        taken.close()


def test_without_the_foxglove_sdk_the_error_says_what_to_install(monkeypatch):
    import sys

    from dac_ros.live_view import LiveView

    monkeypatch.setitem(sys.modules, "foxglove", None)  # import foxglove raises ImportError
    with pytest.raises(ValueError, match=r'pip install "dac_ros\[foxglove\]"'):
        LiveView("/image", "/dac_node", port=0)
