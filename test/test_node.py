"""dac_node in-process (private context) and as a separate process, over real DDS."""

import os
import signal
import subprocess
import sys
import time

import cv2
import numpy as np
import pytest
import rclpy
import yaml
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image
from std_srvs.srv import Trigger

from dac_ros.ros_messages import numpy_to_imgmsg
from dac_ros.testing import (
    assert_markers_match,
    assert_track_ids_consistent,
    astronaut_sequence,
    jpeg_with_hidden_frame,
    png_claiming,
    write_image_bag,
)

pytestmark = pytest.mark.dds

RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)


@pytest.fixture(scope="module")
def sequence():
    return astronaut_sequence(6, seed=2)


def frame_msg(gray, t, encoding="mono8"):
    """Frame t of a 30 Hz camera, stamped from 100 s on, frame_id "camera"."""
    msg = numpy_to_imgmsg(gray, encoding)
    msg.header.stamp.sec, msg.header.stamp.nanosec = 100 + t // 30, int((t % 30) * 1e9 / 30)
    msg.header.frame_id = "camera"
    return msg


class Harness:
    """A publisher of frames and a collector of both outputs, in the test's context."""

    def __init__(self, context, spin_until, image_topic="image", namespace=""):
        from dac_ros.msg import Correspondences, OcclusionMaps

        self.node = rclpy.create_node("harness", context=context, namespace=namespace)
        self.spin_until = spin_until
        self.pub = self.node.create_publisher(Image, image_topic, RELIABLE)
        self.correspondences, self.maps = [], []
        self.node.create_subscription(
            Correspondences, "correspondences", self.correspondences.append, 10
        )
        self.node.create_subscription(OcclusionMaps, "occlusion_maps", self.maps.append, 10)

    def send(self, nodes, msg, expect_pairs, timeout=20, processed=None):
        """Publish one frame and spin until the node has produced ``expect_pairs`` results in
        total (and, for frames that give no pair, until ``processed()`` is true).
        """
        self.pub.publish(msg)
        return self.spin_until(
            nodes,
            lambda: (
                len(self.correspondences) >= expect_pairs
                and len(self.maps) >= expect_pairs
                and (processed is None or processed())
            ),
            timeout=timeout,
        )

    def send_first(self, nodes, msg, dac_node):
        """Publish a frame that gives no pair (the first after start or a reset) and spin
        until ``dac_node`` has processed it, so the next frame cannot overwrite it.
        """
        processed = dac_node.stats.processed + 1
        return self.send(
            nodes,
            msg,
            expect_pairs=len(self.correspondences),
            processed=lambda: dac_node.stats.processed == processed,
        )

    def wait_connected(self, nodes, subscriber_count=1, dac_node=None):
        """Until our image publisher sees the node's subscription and we see its publishers;
        with ``dac_node`` (in-process), also until its subscription has matched our publisher
        (discovery is per side: a best-effort sample sent before that is lost).
        """
        return self.spin_until(
            nodes,
            lambda: (
                self.pub.get_subscription_count() >= subscriber_count
                and self.node.count_publishers("correspondences") >= 1
                and (dac_node is None or dac_node.subscription.get_publisher_count() >= 1)
            ),
            timeout=10,
        )


def check_messages(sequence, correspondences, maps, first_t=1):
    from dac_ros.msg import OcclusionMaps

    rates = []
    for offset, (corr, occ) in enumerate(zip(correspondences, maps)):
        t = first_t + offset
        assert corr.header == occ.header and corr.header.frame_id == "camera"
        assert (corr.current_sequence, corr.previous_sequence) == (
            occ.current_sequence,
            occ.previous_sequence,
        )
        assert corr.current_sequence == corr.previous_sequence + 1
        assert (corr.image_width, corr.image_height) == (640, 480)
        p1 = np.column_stack([corr.previous_x, corr.previous_y])
        p2 = np.column_stack([corr.current_x, corr.current_y])
        assert list(occ.previous_x) == list(corr.previous_x)
        m = np.column_stack([corr.match_previous, corr.match_current]).astype(int)
        assert len(np.unique(m[:, 0])) == len(m) == len(np.unique(m[:, 1]))
        assert len(corr.match_distance) == len(m) and corr.epochs >= 1
        state1, state2 = np.array(occ.previous_state), np.array(occ.current_state)
        assert np.all(state1[m[:, 0]] == OcclusionMaps.MATCHED)
        assert np.all(state2[m[:, 1]] == OcclusionMaps.MATCHED)
        # DAC's own map is the winners: a feature without one is in no match
        assert np.all(state1[np.array(occ.previous_winner) == -1] != OcclusionMaps.MATCHED)
        assert set(state1.tolist()) <= {0, 1, 2, OcclusionMaps.OUT_OF_VIEW}
        assert (state1 == OcclusionMaps.MATCHED).sum() == len(m)
        correct = sequence.correct(t - 1, p1[m[:, 0]], p2[m[:, 1]])
        rates.append(correct.mean())
    assert_track_ids_consistent(correspondences)
    return rates


def make_node(context, namespace="", **overrides):
    from dac_ros.node import DacNode

    params = [Parameter(k, value=v) for k, v in overrides.items()]
    return DacNode(context=context, parameter_overrides=params, namespace=namespace)


@pytest.fixture
def nodes(ros_context, spin_until):
    """Creates a DacNode with a Harness (or plain nodes) and tears them all down after the test."""
    created = []

    class Factory:
        def dac(self, namespace="", **overrides):
            created.append(make_node(ros_context, namespace, **{"stats_period": 0.0, **overrides}))
            return created[-1]

        def harness(self, **kwargs):
            harness = Harness(ros_context, spin_until, **kwargs)
            created.append(harness.node)
            return harness

        def plain(self, name):
            created.append(rclpy.create_node(name, context=ros_context))
            return created[-1]

    yield Factory()
    for node in reversed(created):
        if hasattr(node, "stop"):
            node.stop()
        node.destroy_node()


def test_node_matches_a_moving_sequence_in_process(nodes, sequence):
    node, harness = nodes.dac(), nodes.harness()
    both = [node, harness.node]
    assert harness.wait_connected(both, dac_node=node)
    for t, frame in enumerate(sequence.frames):
        assert harness.send(
            both, frame_msg(frame, t), expect_pairs=t, processed=lambda: node.stats.processed > t
        )
    rates = check_messages(sequence, harness.correspondences, harness.maps)
    assert len(rates) == len(sequence.frames) - 1
    assert min(rates) >= 0.9, rates  # measured 0.94-0.97
    first = harness.correspondences[0]
    assert (first.previous_stamp.sec, first.header.stamp.sec) == (100, 100)
    assert node.stats.dropped == 0 and node.stats.rejected == 0


def test_two_threads_publish_what_one_thread_publishes(nodes, sequence):
    """threads:=2 (each frame detected in a worker process while the pair before is matched)
    and threads:=1 publish equal messages for the same frames, through a change of contrast
    (the threshold window).
    """
    frames = [
        (f.astype(np.float64) * (0.5 if t >= 3 else 1.0)).round().astype(np.uint8)
        for t, f in enumerate(sequence.frames)
    ]
    published = {}
    for threads in (1, 2):
        node = nodes.dac(namespace=f"threads{threads}", threads=threads)
        harness = nodes.harness(namespace=f"threads{threads}")
        both = [node, harness.node]
        assert node.threads == threads
        assert harness.wait_connected(both, dac_node=node)
        for t, frame in enumerate(frames):
            assert harness.send(
                both,
                frame_msg(frame, t),
                expect_pairs=t,
                processed=lambda: node.stats.processed > t,
            )
        published[threads] = (harness.correspondences, harness.maps)
        assert node.stats.dropped == 0
        if threads == 2:
            assert node.matcher.detections_used == len(frames)
    assert len(published[1][0]) == len(frames) - 1
    for one, two in zip(published[1][0], published[2][0]):
        one.processing_time_ms = two.processing_time_ms = 0.0  # the only field that may differ
    assert published[1] == published[2]
    assert min(check_messages(sequence, *published[2])) >= 0.9


def test_bad_messages_are_skipped_and_the_node_keeps_answering(nodes, spin_until, sequence):
    node, harness = nodes.dac(), nodes.harness()
    both = [node, harness.node]
    assert harness.wait_connected(both, dac_node=node)
    assert harness.send_first(both, frame_msg(sequence.frames[0], 0), node)
    broken = frame_msg(sequence.frames[1], 1)
    broken.step = 100  # shorter than a row
    harness.pub.publish(broken)
    assert spin_until(both, lambda: node.stats.rejected == 1, timeout=10)
    unknown = frame_msg(sequence.frames[1], 1)
    unknown.encoding = "hsv9"
    harness.pub.publish(unknown)
    assert spin_until(both, lambda: node.stats.rejected == 2, timeout=10)
    assert harness.send(both, frame_msg(sequence.frames[1], 1), expect_pairs=1)
    assert check_messages(sequence, harness.correspondences, harness.maps)[0] >= 0.9


def test_megabyte_encoding_and_frame_id_give_short_log_lines(nodes, spin_until, sequence, capfd):
    node, harness = nodes.dac(), nodes.harness()
    both = [node, harness.node]
    assert harness.wait_connected(both, dac_node=node)
    huge = "x" * 2**20
    odd = frame_msg(sequence.frames[0], 0)
    odd.encoding = huge
    harness.pub.publish(odd)
    assert spin_until(both, lambda: node.stats.rejected == 1, timeout=10)
    named = frame_msg(sequence.frames[0], 0)
    named.header.frame_id = huge
    assert harness.send_first(both, named, node)
    assert harness.send(
        both,
        frame_msg(sequence.frames[1], 1),
        expect_pairs=0,
        processed=lambda: node.stats.processed == 2,
    )  # frame_id changed: reset
    log = capfd.readouterr().err
    assert "unsupported image encoding 'xxxx" in log and "... (1048576 characters)" in log
    assert "frame_id changed from 'xxxx" in log and "first image on /image" in log
    assert max(len(line) for line in log.splitlines()) < 1000


def call(both, spin_until, client, request):
    assert client.wait_for_service(timeout_sec=5)
    future = client.call_async(request)
    assert spin_until(both, future.done, timeout=10)
    return future.result()


def test_parameters_are_validated_and_reset_service_works(nodes, spin_until, sequence):
    node, harness = nodes.dac(), nodes.harness()
    both = [node, harness.node]
    client = harness.node.create_client(SetParameters, "/dac_node/set_parameters")
    set_params = SetParameters.Request()
    set_params.parameters = [Parameter("susan.mode", value="harris").to_parameter_msg()]
    refused = call(both, spin_until, client, set_params).results[0]
    assert not refused.successful and "susan.mode='harris' is not one of" in refused.reason
    set_params.parameters = [Parameter("dac.max_epochs", value=5000).to_parameter_msg()]
    assert not call(both, spin_until, client, set_params).results[0].successful
    set_params.parameters = [Parameter("attributes.names", value=["x", "y"]).to_parameter_msg()]
    read_only = call(both, spin_until, client, set_params).results[0]
    assert not read_only.successful and "read-only" in read_only.reason
    set_params.parameters = [Parameter("susan.max_feature", value=300).to_parameter_msg()]
    unknown = call(both, spin_until, client, set_params).results[0]
    assert not unknown.successful and unknown.reason == (
        "unknown parameter 'susan.max_feature' (did you mean 'susan.max_features'?)"
    )
    set_params.parameters = [Parameter("dac.max_epochs", value=4).to_parameter_msg()]
    assert call(both, spin_until, client, set_params).results[0].successful
    assert node.get_parameter("dac.max_epochs").value == 4

    assert harness.wait_connected(both, dac_node=node)
    assert harness.send_first(both, frame_msg(sequence.frames[0], 0), node)
    assert harness.send(both, frame_msg(sequence.frames[1], 1), expect_pairs=1)
    assert node.matcher.config.dac.max_epochs == 4  # applied at the next frame
    reset = harness.node.create_client(Trigger, "/dac_node/reset")
    assert call(both, spin_until, reset, Trigger.Request()).success
    harness.pub.publish(frame_msg(sequence.frames[2], 2))  # first after reset
    assert spin_until(both, lambda: node.stats.processed == 3, timeout=10)
    assert harness.send(both, frame_msg(sequence.frames[3], 3), expect_pairs=2)
    assert harness.correspondences[-1].reset_before
    assert not harness.correspondences[0].reset_before
    assert node.stats.resets == 1  # requested resets are counted (issue 25, item 7)
    set_params.parameters = [Parameter("susan.max_features", value=400).to_parameter_msg()]
    assert call(both, spin_until, client, set_params).results[0].successful
    assert harness.send(
        both,
        frame_msg(sequence.frames[4], 4),
        expect_pairs=2,
        processed=lambda: node.stats.processed == 5,
    )
    assert node.stats.resets == 2  # and so are resets by detection settings
    # the statistics line has a timer of its own, at exactly stats_period (item 9)
    assert node._stats_timer is None  # the tests' nodes start with stats_period 0
    node.set_parameters([Parameter("stats_period", value=2.0)])
    assert node._stats_timer.timer_period_ns == 2 * 10**9
    node.set_parameters([Parameter("stats_period", value=0.0)])
    assert node._stats_timer is None


def test_no_images_warning_names_the_image_topics_it_sees(nodes, spin_until, capfd):
    node = nodes.dac("wrong")  # listens on /wrong/image
    other = nodes.plain("camera_driver")
    other.create_publisher(Image, "/camera/image_raw", RELIABLE)
    both = [node, other]
    assert spin_until(both, lambda: "/camera/image_raw" in node.image_topics_seen())
    node.set_parameters([Parameter("no_image_warning", value=0.001)])
    node._watchdog()
    log = capfd.readouterr().err
    assert "no images received after" in log and "on /wrong/image" in log
    hint = log.split("sensor_msgs/msg/Image topics seen: ")[1].splitlines()[0]
    assert "/camera/image_raw" in hint and "(remap with --ros-args -r image:=/" in hint


def test_qos_override_makes_the_subscription_reliable(nodes):
    reliable = nodes.dac(
        "reliable", **{"qos_overrides./reliable/image.subscription.reliability": "reliable"}
    )
    info = reliable.get_subscriptions_info_by_topic("/reliable/image")
    assert info and info[0].qos_profile.reliability == ReliabilityPolicy.RELIABLE
    default = nodes.dac("default")
    info = default.get_subscriptions_info_by_topic("/default/image")
    assert [i.qos_profile.reliability for i in info] == [ReliabilityPolicy.BEST_EFFORT], [
        (i.node_namespace, i.qos_profile) for i in info
    ]


@pytest.mark.multiprocess
def test_dac_node_process_with_remapping_and_params_file(
    ros_context, spin_until, sequence, tmp_path, process_output
):
    params = os.path.join(sys.prefix, "share", "dac_ros", "config", "dac.yaml")
    node_exe = os.path.join(os.path.dirname(sys.executable), "dac_node")
    # Reliable (the README's override, on the remapped name): across processes discovery
    # completes on each side separately, and a best-effort frame sent in between is lost.
    proc = subprocess.Popen(
        [
            node_exe,
            "--ros-args",
            "--params-file",
            params,
            "-r",
            "image:=/cam/image_raw",
            "-p",
            "stats_period:=0.0",
            "-p",
            "qos_overrides./cam/image_raw.subscription.reliability:=reliable",
        ],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    output = process_output(proc)
    harness = Harness(ros_context, spin_until, image_topic="/cam/image_raw")
    try:
        assert harness.wait_connected([harness.node]), "dac_node did not come up"
        for t, frame in enumerate(sequence.frames):
            assert harness.send([harness.node], frame_msg(frame, t), expect_pairs=t, timeout=60)
            if t == 0:  # no message for the first frame: wait until the node has taken it
                assert spin_until(
                    [harness.node], lambda: output.has("first image on"), timeout=60
                ), output.text()
        rates = check_messages(sequence, harness.correspondences, harness.maps)
        assert len(rates) == len(sequence.frames) - 1 and min(rates) >= 0.9, rates
    finally:
        proc.send_signal(signal.SIGINT)
        text = output.finish()
        harness.node.destroy_node()
    assert proc.returncode == 0, text
    assert "listening on /cam/image_raw (Image, reliable, depth 5)" in text
    assert "first image on /cam/image_raw: 640x480 'mono8', frame_id 'camera'" in text
    assert (
        f"{len(sequence.frames)} received, 0 lost, 0 dropped, 0 rejected, 0 failed, "
        f"0 resets, 0 over budget, {len(sequence.frames)} processed, "
        f"{len(sequence.frames) - 1} pairs"
    ) in text
    assert "Traceback" not in text


def test_compressed_transport_and_debug_overlay(nodes, spin_until, sequence):
    from sensor_msgs.msg import CompressedImage

    from dac_ros.msg import Correspondences

    node, client = nodes.dac("cam", image_transport="compressed"), nodes.plain("compressed_client")
    pub = client.create_publisher(CompressedImage, "/cam/image/compressed", RELIABLE)
    results, overlays, jpegs = [], [], []
    client.create_subscription(Correspondences, "/cam/correspondences", results.append, 10)
    client.create_subscription(Image, "/cam/dac_node/debug_image", overlays.append, 10)
    client.create_subscription(
        CompressedImage, "/cam/dac_node/debug_image/compressed", jpegs.append, 10
    )
    both = [node, client]
    assert node.input_topic == "/cam/image/compressed"
    assert spin_until(
        both,
        lambda: (
            pub.get_subscription_count() > 0
            and node.subscription.get_publisher_count() > 0
            and node.outputs.debug_pub.get_subscription_count() > 0
            and node.outputs.debug_compressed_pub.get_subscription_count() > 0
        ),
    )
    for t, frame in enumerate(sequence.frames[:3]):
        msg = CompressedImage(format="png", data=cv2.imencode(".png", frame)[1].tobytes())
        msg.header.stamp.sec = 200 + t
        pub.publish(msg)
        assert spin_until(
            both,
            lambda: (
                node.stats.processed > t
                and len(results) >= t
                and len(overlays) >= t
                and len(jpegs) >= t
            ),
            timeout=15,
        )
    assert len(results) == 2 and len(overlays) == 2 and len(jpegs) == 2
    assert (overlays[0].encoding, overlays[0].height, overlays[0].width) == ("bgr8", 480, 640)
    assert overlays[0].header.stamp.sec == 201 and jpegs[0].header.stamp.sec == 201
    assert len(results[0].match_previous) > 100
    # the jpeg stream is the same picture as the raw one
    raw = np.frombuffer(bytes(overlays[0].data), np.uint8).reshape(480, 640, 3)
    packed = cv2.imdecode(np.frombuffer(bytes(jpegs[0].data), np.uint8), cv2.IMREAD_COLOR)
    assert jpegs[0].format == "bgr8; jpeg compressed bgr8"
    assert np.abs(packed.astype(int) - raw).mean() < 8  # JPEG quality 85 (measured 4.4)


def rate_capped_camera(nodes, spin_until, namespace: str, max_rate: float):
    """A node in ``namespace`` capped at ``max_rate`` Hz and a camera connected to it:
    (node, image publisher, both nodes).
    """
    node, client = nodes.dac(namespace, max_rate=max_rate), nodes.plain(f"{namespace}_camera")
    pub = client.create_publisher(Image, f"/{namespace}/image", RELIABLE)
    both = [node, client]
    assert spin_until(
        both,
        lambda: pub.get_subscription_count() > 0 and node.subscription.get_publisher_count() > 0,
    )
    return node, pub, both


def test_max_rate_drops_frames_instead_of_queueing(nodes, spin_until, sequence):
    node, pub, both = rate_capped_camera(nodes, spin_until, "slow", 0.01)
    for t, frame in enumerate(sequence.frames):  # 6 frames in a burst; 0.01 Hz cap
        pub.publish(frame_msg(frame, t))
        assert spin_until(both, lambda: node.stats.received == t + 1)
    assert spin_until(both, lambda: node.stats.processed == 1, timeout=30)
    # One frame is processed within the 100 s the cap allows; each other one overwrote the
    # one-frame slot (counted as dropped) or waits in it; none is queued.
    assert node.stats.processed + node.stats.dropped + node.slot.occupied == 6
    assert node.stats.dropped >= 4


def test_a_deeper_queue_keeps_frames_in_order_and_drops_the_oldest():
    from dac_ros.node import LatestSlot

    dropped = []
    slot = LatestSlot(3, on_drop=dropped.append)
    assert [slot.put(k) for k in range(5)] == [None, None, None, 0, 1]
    assert dropped == [0, 1] and slot.waiting == 3
    assert [slot.take(), slot.take()] == [2, 3]  # in arrival order
    for k in (5, 6):
        slot.put(k)
    assert slot.take(newest=True) == 6 and dropped == [0, 1, 4, 5]  # a rate cap: the newest
    keep_latest = LatestSlot(on_drop=dropped.append)
    assert [keep_latest.put(k) for k in (7, 8)] == [None, 7] and keep_latest.take() == 8
    with pytest.raises(ValueError, match="depth"):
        LatestSlot(0)


def test_queue_depth_keeps_that_many_frames_waiting_behind_a_rate_cap(nodes, spin_until, sequence):
    node, client = nodes.dac("queued", max_rate=0.01, queue_depth=3), nodes.plain("queued_camera")
    pub = client.create_publisher(Image, "/queued/image", RELIABLE)
    both = [node, client]
    assert spin_until(
        both,
        lambda: pub.get_subscription_count() > 0 and node.subscription.get_publisher_count() > 0,
    )
    pub.publish(frame_msg(sequence.frames[0], 0))
    assert spin_until(both, lambda: node.stats.processed == 1, timeout=30)
    for t, frame in enumerate(sequence.frames[1:], 1):  # 5 more in a burst; 0.01 Hz cap
        pub.publish(frame_msg(frame, t))
        assert spin_until(both, lambda: node.stats.received == t + 1)
    # Behind the cap the three newest wait (depth 1 would keep one); the two oldest were
    # pushed out by them and counted as dropped.
    assert node.slot.depth == 3
    assert (node.stats.processed, node.stats.dropped, node.slot.waiting) == (1, 2, 3)


def test_bombs_are_rejected_throttled_and_counted_and_matching_goes_on(
    nodes, spin_until, sequence, capfd
):
    from sensor_msgs.msg import CompressedImage

    from dac_ros.msg import Correspondences

    node, client = nodes.dac("bomb", image_transport="compressed"), nodes.plain("bomb_client")
    pub = client.create_publisher(CompressedImage, "/bomb/image/compressed", RELIABLE)
    results = []
    client.create_subscription(Correspondences, "/bomb/correspondences", results.append, 10)
    both = [node, client]
    assert spin_until(
        both,
        lambda: pub.get_subscription_count() > 0 and node.subscription.get_publisher_count() > 0,
    )
    # a JPEG whose pseudo-marker hides its real frame header, then PNG bombs
    pub.publish(CompressedImage(format="jpeg", data=jpeg_with_hidden_frame(24000, 24000)))
    assert spin_until(both, lambda: node.stats.rejected == 1)
    for k in range(5):
        pub.publish(CompressedImage(format="png", data=png_claiming(40000, 40000)))
        assert spin_until(both, lambda: node.stats.rejected == k + 2)
    for t, frame in enumerate(sequence.frames[:2]):
        msg = CompressedImage(format="png", data=cv2.imencode(".png", frame)[1].tobytes())
        msg.header.stamp.sec = 300 + t
        pub.publish(msg)
        assert spin_until(both, lambda: node.stats.processed == t + 1 and len(results) == t)
    assert node.stats.failed == 0 and len(results[0].match_previous) > 100
    log = capfd.readouterr().err
    assert (
        log.count(
            "jpeg image (format='jpeg') is 24000x24000 = 576000000 pixels, more than the limit"
        )
        == 1
    )
    assert log.count("pixels, more than the limit") < 6  # throttled
    assert "ERROR" not in log


def test_a_frame_over_the_time_budget_is_skipped_and_said(nodes, spin_until, sequence, capfd):
    # 1 us: over before decoding is done, so the whole frame is skipped. (DAC's own cut, with
    # the pair published as not converged, is tested in test_dac and test_pipeline.)
    node, harness = nodes.dac(time_budget=1e-6), nodes.harness()
    both = [node, harness.node]
    assert harness.wait_connected(both, dac_node=node)
    for t in range(2):
        assert harness.send_first(both, frame_msg(sequence.frames[t], t), node)
    assert node.stats.over_budget == 2 and not harness.correspondences
    log = capfd.readouterr().err
    assert "over time_budget=1e-06 s, in decoding: skipped, not published" in log
    node.set_parameters([Parameter("time_budget", value=0.0)])  # applies from the next frame
    assert harness.send_first(both, frame_msg(sequence.frames[2], 2), node)
    assert harness.send(both, frame_msg(sequence.frames[3], 3), expect_pairs=1)
    assert node.stats.over_budget == 2
    assert check_messages(sequence, harness.correspondences, harness.maps, first_t=3)[0] >= 0.9


def test_frames_the_node_drops_are_not_a_jump_in_time(nodes, spin_until, sequence, capfd):
    """A node slower than its camera processes frames far apart in time; the frames it drops
    are booked, so the time-gap limit (1 s at 30 Hz) is not taken for a jump.
    """
    node, harness = nodes.dac(), nodes.harness()
    both = [node, harness.node]
    assert harness.wait_connected(both, dac_node=node)
    for t in range(3):  # 30 Hz: the automatic gap limit becomes 1 s
        assert harness.send(
            both,
            frame_msg(sequence.frames[t], t),
            expect_pairs=t,
            processed=lambda: node.stats.processed == t + 1,
        )
    # 150 frames (5 s of camera) arrive at once: the worker takes one or two, the others are
    # dropped, and the processed ones are seconds apart in stamp time
    burst = [frame_msg(sequence.frames[t % 2 + 3], t) for t in range(3, 153)]
    for msg in burst:
        node._on_image(msg, {})
    stats = node.stats
    assert spin_until(
        both,
        lambda: (
            stats.processed + stats.dropped == stats.received == 153
            and stats.busy_since is None
            and len(harness.correspondences) == stats.processed - 1
        ),
        timeout=60,
    )
    assert stats.dropped >= 140  # the burst came far faster than frames are matched
    assert stats.resets == 0 and "time jumped forward" not in capfd.readouterr().err
    assert not any(c.reset_before for c in harness.correspondences)


def test_publisher_sequence_gaps_are_counted_as_lost_in_transport(
    nodes, spin_until, sequence, capfd
):
    node, harness = nodes.dac(), nodes.harness()
    both = [node, harness.node]
    assert harness.wait_connected(both, dac_node=node)
    for t in range(2):
        assert harness.send(
            both,
            frame_msg(sequence.frames[t], t),
            expect_pairs=t,
            processed=lambda: node.stats.processed == t + 1,
        )
    first = node._last_publication
    assert first is not None and first >= 2  # this RMW gives publication sequence numbers
    assert node.stats.lost == 0
    # Frames that never arrived leave a gap in the publisher's numbers: 3 missing here.
    node._on_image(frame_msg(sequence.frames[2], 5), {"publication_sequence_number": first + 4})
    assert spin_until(both, lambda: node.stats.processed == 3)
    assert node.stats.lost == 3
    log = capfd.readouterr().err
    assert "3 frame(s) lost in transport before reaching /image" in log
    assert "qos_overrides./image.subscription.reliability:=reliable" in log
    # over a reliable subscription the advice is not to make it reliable
    reliable = nodes.dac(
        "reliable", **{"qos_overrides./reliable/image.subscription.reliability": "reliable"}
    )
    reliable._on_image(frame_msg(sequence.frames[0], 0), {"publication_sequence_number": 1})
    reliable._on_image(frame_msg(sequence.frames[1], 1), {"publication_sequence_number": 4})
    log = capfd.readouterr().err
    assert "2 frame(s) lost in transport before reaching /reliable/image" in log
    assert "already reliable" in log and "reliability:=reliable" not in log


def test_backwards_stamps_and_a_second_publisher_are_said(nodes, spin_until, sequence, capfd):
    node, harness = nodes.dac(), nodes.harness()
    both = [node, harness.node]
    assert harness.wait_connected(both, dac_node=node)
    for k in range(5):  # every stamp earlier than the one before
        msg = frame_msg(sequence.frames[k], 30 - k)
        assert harness.send(
            both, msg, expect_pairs=0, processed=lambda: node.stats.processed == k + 1
        )
    assert (
        node.stats.resets == 4 and node.matcher.resets_in_a_row == 4 and not harness.correspondences
    )
    log = capfd.readouterr().err
    assert "matcher reset: time went backwards by 0.033 s" in log
    assert "frames in a row reset the matcher, so no pairs are produced" in log
    second = nodes.plain("second_camera").create_publisher(Image, "image", RELIABLE)
    assert spin_until(both, lambda: node._publishers_warned >= 2)
    assert (
        "2 publishers on /image: their frames are matched against each other"
        in capfd.readouterr().err
    )
    del second


def test_integer_values_for_double_parameters_are_accepted_and_wrong_types_named(nodes, spin_until):
    node = nodes.dac("typed", **{"dac.alpha_initial": 1, "max_rate": 2})
    assert node.get_parameter("dac.alpha_initial").value == 1.0
    assert node.get_parameter("dac.alpha_initial").type_ == Parameter.Type.DOUBLE
    assert node.matcher.config.dac.alpha[0] == 1.0 and node.get_parameter("max_rate").value == 2.0
    assert node.set_parameters([Parameter("dac.rho_final", value=12)])[0].successful
    assert node.get_parameter("dac.rho_final").value == 12.0
    with pytest.raises(ValueError, match=r"susan.max_features must be an integer, got 300.5"):
        nodes.dac("bad", **{"susan.max_features": 300.5})


@pytest.mark.multiprocess
def test_dac_node_command_line_help_bad_parameters_and_signals(tmp_path, process_output):
    node_exe = os.path.join(os.path.dirname(sys.executable), "dac_node")
    shown = subprocess.run([node_exe, "--help"], capture_output=True, text=True, timeout=30)
    assert shown.returncode == 0 and shown.stdout.startswith("usage: dac_node")
    assert "susan.max_features (1000)" in shown.stdout and "listening" not in shown.stderr
    bad = subprocess.run(
        [node_exe, "--ros-args", "-p", "susan.max_features:=300.5"],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=tmp_path,
    )
    assert bad.returncode == 2, bad.stderr
    assert bad.stderr.strip().splitlines() == [
        "dac_node: error: invalid parameter: susan.max_features must be an integer, got 300.5"
    ]
    # a node setting outside its choices (issue 22, item 10: it once started on raw)
    bogus = subprocess.run(
        [node_exe, "--ros-args", "-p", "image_transport:=bogus"],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=tmp_path,
    )
    assert bogus.returncode == 2, bogus.stderr
    assert bogus.stderr.strip().splitlines() == [
        "dac_node: error: invalid parameter: image_transport='bogus' is not one of "
        "['raw', 'compressed']"
    ]
    # unknown names, a file for another node, a missing or malformed file (issue 25, 1-2)
    (tmp_path / "typo.yaml").write_text(
        "/**:\n  ros__parameters:\n    susan:\n      max_feature: 300\n"
    )
    (tmp_path / "other.yaml").write_text("dac:\n  ros__parameters:\n    max_rate: 1.0\n")
    (tmp_path / "broken.yaml").write_text("a: [b\n")
    for arguments, line in (
        (
            ["-p", "susan.max_feature:=300"],
            "dac_node: error: invalid parameter: unknown "
            "parameter 'susan.max_feature' (did you mean 'susan.max_features'?)",
        ),
        (
            ["--params-file", "typo.yaml"],
            "dac_node: error: invalid parameter: unknown "
            "parameter 'susan.max_feature' (did you mean 'susan.max_features'?)",
        ),
        (
            ["--params-file", "other.yaml"],
            "dac_node: error: invalid parameter: parameter "
            "file other.yaml has no section for /dac_node (its sections: dac); key it '/**:' "
            "or '/dac_node:'",
        ),
        (
            ["--params-file", "missing.yaml"],
            "dac_node: error: Failed to parse ROS "
            "arguments: Couldn't parse params file: '--params-file missing.yaml'. Error: Error "
            "opening YAML file",
        ),
        (
            ["--params-file", "broken.yaml"],
            "dac_node: error: Failed to parse ROS "
            "arguments: Couldn't parse params file: '--params-file broken.yaml'. Error: "
            "Sequences can only be values and not keys in params. Error at line 1",
        ),
    ):
        refused = subprocess.run(
            [node_exe, "--ros-args", *arguments],
            capture_output=True,
            text=True,
            timeout=60,
            cwd=tmp_path,
        )
        assert refused.returncode == 2, refused.stderr
        assert refused.stderr.strip().splitlines() == [line], refused.stderr
    # A signal right after start-up, the race that once gave an AttributeError traceback;
    # SIGTERM (docker stop, systemd) ends as cleanly as Ctrl-C, with the summary.
    for signum in (signal.SIGINT, signal.SIGINT, signal.SIGTERM):
        proc = subprocess.Popen(
            [node_exe, "--ros-args", "-r", "__ns:=/signals", "-p", "dac.alpha_initial:=1"],
            cwd=tmp_path,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        output = process_output(proc)
        assert output.wait_for("listening on"), output.text()
        proc.send_signal(signum)
        text = output.finish()
        assert proc.returncode == 0, text
        assert "summary: no pair processed" in text
        assert "Traceback" not in text and "Exception ignored" not in text


def test_statistics_line_rates_over_the_period_and_says_when_a_frame_is_long(monkeypatch):
    from dac_ros.node import runtime as node_module

    clock = [100.0]
    monkeypatch.setattr(node_module.time, "monotonic", lambda: clock[0])
    stats = node_module.FrameStats()
    assert stats.line().startswith("no pair processed yet; 0 received, 0 lost, 0 dropped")
    for _ in range(50):
        stats.received += 1
        stats.processed += 1
        stats.pairs += 1
        for values, value in (
            (stats.latency_ms, 20.0),
            (stats.process_ms, 15.0),
            (stats.matches, 200),
            (stats.occluded, 40),
            (stats.epochs, 4),
            (stats.priors, "stream"),
        ):
            values.append(value)
    stats.priors[0] = "coarse"
    stats.priors_rejected = 3
    clock[0] += 10.0
    line = stats.line()
    assert line.startswith("5.0 pairs/s over the last 10 s; last 50 pairs: latency p50 20.0")
    assert "epochs median 4, priors: 49 stream, 1 coarse (3 rejected since start);" in line
    stats.busy_since = clock[0]
    clock[0] += 42.0  # one frame has been taking 42 s: the line says so, and 0 pairs/s
    assert stats.line().startswith("busy on one frame for 42 s; 0.0 pairs/s over the last 42 s")


def test_image_markers_over_dds_match_the_correspondences(nodes, spin_until, sequence):
    from visualization_msgs.msg import ImageMarker

    from dac_ros.msg import Correspondences, OcclusionMaps

    node, client = nodes.dac("mk"), nodes.plain("marker_viewer")
    pub = client.create_publisher(Image, "/mk/image", RELIABLE)
    markers, results, maps = [], [], []
    client.create_subscription(ImageMarker, "/mk/dac_node/image_markers", markers.append, 10)
    client.create_subscription(Correspondences, "/mk/correspondences", results.append, 10)
    client.create_subscription(OcclusionMaps, "/mk/occlusion_maps", maps.append, 10)
    both = [node, client]
    assert spin_until(
        both,
        lambda: (
            pub.get_subscription_count() > 0
            and node.subscription.get_publisher_count() > 0
            and node.outputs.markers_pub.get_subscription_count() > 0
        ),
    )
    for t in range(2):
        pub.publish(frame_msg(sequence.frames[t], t))
        assert spin_until(both, lambda: node.stats.processed == t + 1)
    assert spin_until(both, lambda: len(markers) == 3 and results and maps)
    assert len(results[0].match_previous) > 100
    assert_markers_match(markers, results[0], maps[0])


def test_camera_info_adds_undistorted_normalised_keypoints(nodes, spin_until, sequence):
    from sensor_msgs.msg import CameraInfo

    from dac_ros.camera import CameraModel
    from dac_ros.msg import Correspondences

    node, client = nodes.dac("ci"), nodes.plain("calibrated_camera")
    images = client.create_publisher(Image, "/ci/image", RELIABLE)
    infos = client.create_publisher(CameraInfo, "/ci/camera_info", RELIABLE)
    results = []
    client.create_subscription(Correspondences, "/ci/correspondences", results.append, 10)
    both = [node, client]
    assert node.camera_info_topic == "/ci/camera_info"
    assert spin_until(
        both,
        lambda: (
            images.get_subscription_count() > 0
            and infos.get_subscription_count() > 0
            and node.subscription.get_publisher_count() > 0
        ),
    )
    # without camera_info: the fields stay empty
    for t in range(2):
        images.publish(frame_msg(sequence.frames[t], t))
        assert spin_until(both, lambda: node.stats.processed == t + 1 and len(results) == t)
    assert results[0].camera_model == "" and len(results[0].current_normalized_x) == 0
    info = CameraInfo(
        distortion_model="plumb_bob",
        width=640,
        height=480,
        k=[500.0, 0.0, 320.0, 0.0, 500.0, 240.0, 0.0, 0.0, 1.0],
        d=[-0.1, 0.01, 0.0, 0.0, 0.0],
    )
    info.header = frame_msg(sequence.frames[2], 2).header
    assert spin_until(
        both, lambda: (infos.publish(info), node.sensors.latest_camera)[1] is not None
    )
    images.publish(frame_msg(sequence.frames[2], 2))
    assert spin_until(both, lambda: len(results) == 2)
    corr = results[1]
    assert corr.camera_model == "plumb_bob"
    camera = CameraModel.from_camera_info(info)
    for side in ("previous", "current"):
        pixels = np.column_stack([getattr(corr, f"{side}_x"), getattr(corr, f"{side}_y")])
        normalised = np.column_stack(
            [getattr(corr, f"{side}_normalized_x"), getattr(corr, f"{side}_normalized_y")]
        )
        np.testing.assert_allclose(normalised, camera.normalise(pixels), atol=1e-6)
    # Issue 22, item 2: camera_infos that once stopped all output (D of length 3) or gave NaN
    # (NaN K) are refused; the valid one stays in use and frames go on being published.
    for t, bad in ((3, dict(d=[0.1, 0.0, 0.0])), (4, dict(k=[float("nan")] * 9))):
        fields = dict(
            distortion_model="plumb_bob", width=640, height=480, k=list(info.k), d=list(info.d)
        )
        broken = CameraInfo(**{**fields, **bad})
        broken.header = frame_msg(sequence.frames[t], t).header
        refused = node.sensors.camera_infos_refused + 1
        infos.publish(broken)
        assert spin_until(both, lambda: node.sensors.camera_infos_refused == refused)
        images.publish(frame_msg(sequence.frames[t], t))
        assert spin_until(both, lambda: len(results) == t)
        corr = results[t - 1]
        assert corr.camera_model == "plumb_bob" and len(corr.current_normalized_x) > 0
        pixels = np.column_stack([corr.current_x, corr.current_y])
        normalised = np.column_stack([corr.current_normalized_x, corr.current_normalized_y])
        np.testing.assert_allclose(normalised, camera.normalise(pixels), atol=1e-6)
    assert node.stats.failed == 0


# --- Issue 21: frames and settings that once crashed the matcher, signals in a long frame ---


def hostile_frames(seed: int = 0):
    """640x480 frames that give few or no features: dark (std ~4), flat, near-empty (one
    small bright square on black) and a low-texture gradient.
    """
    rng = np.random.default_rng(seed)
    dark = np.clip(rng.normal(12, 4, (480, 640)), 0, 255).astype(np.uint8)
    flat = np.full((480, 640), 128, np.uint8)
    near_empty = np.zeros((480, 640), np.uint8)
    near_empty[200:204, 300:305] = 255
    gradient = np.tile(np.linspace(40, 60, 640).astype(np.uint8), (480, 1))
    return [dark, flat, near_empty, gradient, cv2.GaussianBlur(dark, (0, 0), 3)]


@pytest.mark.parametrize("max_features", [50, 200, 300, 500, 700, 2000])
def test_dark_flat_and_near_empty_frames_between_good_ones(
    nodes, spin_until, sequence, max_features
):
    """Good pair, then hostile frames (each matched against the one before, over DDS), then
    good frames again, which must still be matched correctly.
    """
    node, harness = nodes.dac(**{"susan.max_features": max_features}), nodes.harness()
    both = [node, harness.node]
    assert harness.wait_connected(both, dac_node=node)
    good = sequence.frames
    t = 0
    assert harness.send_first(both, frame_msg(good[0], t), node)
    assert harness.send(both, frame_msg(good[1], t := t + 1), expect_pairs=1)
    for frame in hostile_frames(max_features):
        expected = len(harness.correspondences) + 1
        assert harness.send(both, frame_msg(frame, t := t + 1), expect_pairs=expected)
    first_good = len(harness.correspondences)
    for k in (2, 3, 4, 5):
        assert harness.send(both, frame_msg(good[k], t := t + 1), expect_pairs=first_good + k - 1)
    assert node.stats.failed == 0 and node.stats.rejected == 0
    hostile = harness.correspondences[1:first_good]
    assert all(len(c.match_previous) <= max_features for c in hostile)
    # once the automatic threshold's window holds good frames again (three of five), the
    # last pair (frames 4 -> 5 of the sequence) is matched as well as ever
    rates = check_messages(sequence, harness.correspondences[-1:], harness.maps[-1:], first_t=5)
    assert rates[0] >= 0.9 and len(harness.correspondences[-1].match_previous) >= 0.3 * min(
        max_features, 300
    )


def test_tiny_frames_between_good_ones_reset_and_match_empty(nodes, spin_until, sequence):
    """1x1 to 8x8 frames: a size change resets (no pair), two tiny frames of one size give
    an empty pair, and the good frames after them are matched again.
    """
    node, harness = nodes.dac(), nodes.harness()
    both = [node, harness.node]
    assert harness.wait_connected(both, dac_node=node)
    good = sequence.frames
    assert harness.send_first(both, frame_msg(good[0], 0), node)
    assert harness.send(both, frame_msg(good[1], 1), expect_pairs=1)
    assert harness.send_first(both, frame_msg(np.full((1, 1), 200, np.uint8), 2), node)
    assert harness.send_first(both, frame_msg(np.eye(8, dtype=np.uint8) * 255, 3), node)
    assert harness.send(both, frame_msg(np.eye(8, dtype=np.uint8)[::-1] * 255, 4), expect_pairs=2)
    assert harness.send_first(both, frame_msg(good[2], 5), node)
    assert harness.send(both, frame_msg(good[3], 6), expect_pairs=3)
    tiny, last = harness.correspondences[1], harness.correspondences[2]
    assert (tiny.image_width, tiny.image_height) == (8, 8) and len(tiny.previous_x) == 0
    assert len(tiny.match_previous) == 0 and tiny.reset_before
    assert last.reset_before and (last.image_width, last.image_height) == (640, 480)
    assert node.stats.resets == 3 and node.stats.failed == 0 and node.stats.rejected == 0
    assert check_messages(sequence, [last], [harness.maps[2]], first_t=3)[0] >= 0.9


def test_min_distance_100_set_at_runtime(nodes, spin_until, sequence):
    """Once exit -11: a few widely spaced features per frame."""
    node, harness = nodes.dac(), nodes.harness()
    both = [node, harness.node]
    assert harness.wait_connected(both, dac_node=node)
    client = harness.node.create_client(SetParameters, "/dac_node/set_parameters")
    result = call(
        both,
        spin_until,
        client,
        SetParameters.Request(
            parameters=[Parameter("susan.min_distance", value=100.0).to_parameter_msg()]
        ),
    )
    assert result.results[0].successful
    assert harness.send_first(both, frame_msg(sequence.frames[0], 0), node)
    for t in (1, 2, 3):
        assert harness.send(both, frame_msg(sequence.frames[t], t), expect_pairs=t)
    counts = [len(c.previous_x) for c in harness.correspondences]
    assert all(5 <= n <= 48 for n in counts), counts  # 640 x 480 at 100 px spacing
    assert check_messages(sequence, harness.correspondences, harness.maps)[-1] >= 0.8


@pytest.mark.parametrize("size", [(1920, 1080), (3840, 2160), (4096, 2160)])
def test_large_frames_are_matched(nodes, spin_until, size):
    """4096 x 2160 (the default image.max_pixels) once crashed on the second frame and
    3840 x 2160 hung; 1920 x 1080 with max_features 300 crashed dac_bag.
    """
    width, height = size
    from skimage.data import astronaut

    gray = cv2.resize(cv2.cvtColor(astronaut(), cv2.COLOR_RGB2GRAY), (width, height))
    node = nodes.dac(**{"susan.max_features": 300 if width < 3000 else 1000, "time_budget": 0.0})
    harness = nodes.harness()
    both = [node, harness.node]
    assert harness.wait_connected(both, dac_node=node)
    assert harness.send_first(both, frame_msg(gray, 0), node)
    for t in (1, 2):
        shifted = np.roll(gray, 3 * t, axis=1)
        assert harness.send(both, frame_msg(shifted, t), expect_pairs=t, timeout=120)
    last = harness.correspondences[-1]
    assert (last.image_width, last.image_height) == (width, height)
    dx = (
        np.array(last.current_x)[list(last.match_current)]
        - np.array(last.previous_x)[list(last.match_previous)]
    )
    assert len(dx) >= 200 and np.mean(np.abs(dx - 3) <= 1.5) >= 0.9


SLOW = [
    "-p",
    "susan.max_features:=20000",
    "-p",
    "dac.max_epochs:=1000",
    "-p",
    "dac.stop_when_stalled:=false",
    "-p",
    "time_budget:=0.0",
    "-p",
    "prior.mode:=cold",
]


def slow_frame(t: int) -> np.ndarray:
    """1280 x 960: with SLOW (a cold start: with the motion prior this 2 px shift converges
    in a few epochs), one pair takes about a minute of DAC here.
    """
    from skimage.data import astronaut

    gray = cv2.resize(cv2.cvtColor(astronaut(), cv2.COLOR_RGB2GRAY), (1280, 960))
    return np.roll(gray, 2 * t, axis=1)


@pytest.mark.multiprocess
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_dac_node_stops_promptly_while_a_long_frame_is_matched(
    ros_context, spin_until, tmp_path, process_output, signum
):
    node_exe = os.path.join(os.path.dirname(sys.executable), "dac_node")
    proc = subprocess.Popen(
        [
            node_exe,
            "--ros-args",
            "-r",
            "__ns:=/slow",
            "-r",
            "image:=/slow/image",
            "-p",
            "stats_period:=0.0",
            "--log-level",
            "slow.dac_node:=debug",
            "-p",
            "qos_overrides./slow/image.subscription.reliability:=reliable",
            *SLOW,
        ],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    output = process_output(proc)
    harness = Harness(ros_context, spin_until, image_topic="/slow/image")
    try:
        assert spin_until(
            [harness.node], lambda: harness.pub.get_subscription_count() >= 1, timeout=30
        ), output.text()
        harness.pub.publish(frame_msg(slow_frame(0), 0))
        assert spin_until([harness.node], lambda: output.has("first image on"), timeout=60), (
            output.text()
        )
        harness.pub.publish(frame_msg(slow_frame(1), 1))
        # the second frame is in the worker (detection, then about a minute of DAC)
        assert (
            output.wait_for("processing a frame", timeout=60)
            and len([line for line in output.lines if "processing a frame" in line]) >= 1
        )
        deadline = time.monotonic() + 60
        while sum("processing a frame" in line for line in output.lines) < 2:
            assert time.monotonic() < deadline, output.text()
            output.wait_for("never", timeout=0.2)
        signalled = time.monotonic()
        proc.send_signal(signum)
        text = output.finish(timeout=30)
        stopped_after = time.monotonic() - signalled
    finally:
        if proc.poll() is None:
            proc.kill()
        harness.node.destroy_node()
    assert proc.returncode == 0, text
    assert "shutting down: frame 1 left unfinished, not published" in text, text
    assert "summary:" in text and "Traceback" not in text
    assert not harness.correspondences
    # the pair alone would take about a minute; a generous bound for a busy machine
    assert stopped_after < 20, stopped_after


@pytest.mark.multiprocess
def test_dac_bag_stops_promptly_while_a_long_frame_is_matched(tmp_path, process_output):
    source = write_image_bag(tmp_path / "slow", [slow_frame(t) for t in range(3)])
    params = tmp_path / "slow.yaml"
    params.write_text(
        "/**:\n  ros__parameters:\n    susan.max_features: 20000\n"
        "    dac.max_epochs: 1000\n    dac.stop_when_stalled: false\n"
        "    prior.mode: cold\n"
    )
    exe = os.path.join(os.path.dirname(sys.executable), "dac_bag")
    proc = subprocess.Popen(
        [
            exe,
            str(source),
            "--topic",
            "/camera/image_raw",
            "--out",
            str(tmp_path / "out"),
            "--params",
            str(params),
        ],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    output = process_output(proc)
    partial = tmp_path / "out.partial"
    try:
        deadline = time.monotonic() + 120
        while not (partial / "out").exists():  # writing: the first pair is being matched
            assert time.monotonic() < deadline and proc.poll() is None, output.text()
            output.wait_for("never", timeout=0.2)
        signalled = time.monotonic()
        proc.send_signal(signal.SIGINT)
        text = output.finish(timeout=30)
        stopped_after = time.monotonic() - signalled
    finally:
        if proc.poll() is None:
            proc.kill()
    assert "stopped early" in text and "Traceback" not in text, text
    assert "Stopped (interrupted)" in (partial / "PARTIAL.txt").read_text()
    assert stopped_after < 20, stopped_after


def test_dac_param_lists_gets_sets_describes_dumps_and_loads_a_running_nodes_parameters(
    nodes, spin_until, tmp_path
):
    node = nodes.dac()
    exe = os.path.join(os.path.dirname(sys.executable), "dac_param")

    def run(*arguments):
        proc = subprocess.Popen(
            [exe, *arguments], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
        assert spin_until([node], lambda: proc.poll() is not None, timeout=60)
        out, err = proc.communicate()
        return proc.returncode, out, err

    code, out, _ = run("list")
    assert code == 0 and "susan.max_features" in out.split() and "time_budget" in out.split()
    code, out, _ = run("get", "susan.max_features", "susan.mode")
    assert (code, out) == (0, "susan.max_features: 1000\nsusan.mode: full\n")
    code, out, _ = run("set", "susan.max_features", "300", "time_budget", "2")
    assert code == 0 and out == "susan.max_features: set to 300\ntime_budget: set to 2\n"
    assert node.get_parameter("susan.max_features").value == 300
    assert node.get_parameter("time_budget").value == 2.0  # an integer for a double
    code, _, err = run("set", "susan.mode", "harris")
    assert code == 1 and "nothing set: /dac_node refused: susan.mode='harris' is not one of" in err
    code, _, err = run("set", "susan.max_feature", "300")
    assert (
        code == 2
        and ("/dac_node has no parameter 'susan.max_feature' (did you mean 'susan.max_features'?)")
        in err
    )
    # a wrong type is said in words, before anything is sent
    code, _, err = run("set", "susan.max_features", "abc")
    assert code == 2 and "susan.max_features: expected an integer, got the string 'abc'" in err
    code, _, err = run("set", "pipeline.rescue_alignment", "0.5")
    assert code == 2 and "pipeline.rescue_alignment: expected a bool, got the double 0.5" in err
    # set is atomic: a refused second pair leaves the first unset too
    code, out, err = run("set", "susan.max_features", "500", "susan.mode", "harris")
    assert code == 1 and out == "" and "nothing set" in err
    assert node.get_parameter("susan.max_features").value == 300
    code, out, _ = run("describe", "susan.max_features", "attributes.names")
    assert code == 0
    first, second = out.split("Parameter name: ")[1:]
    assert first.startswith("susan.max_features\n  Type: an integer\n  Description: ")
    assert "  Range: 1 to " in first and first.endswith("  Read only: no\n")
    assert "Type: a list of strings" in second and second.endswith("  Read only: yes\n")
    # dump writes what --params-file and load take; load puts the values back, all at once
    code, out, _ = run("dump")
    dumped = yaml.safe_load(out)["/dac_node"]["ros__parameters"]
    assert code == 0 and dumped["susan"]["max_features"] == 300 and dumped["time_budget"] == 2.0
    dump = tmp_path / "dump.yaml"
    dump.write_text(out)
    node.set_parameters([Parameter("susan.max_features", value=123)])
    code, out, err = run("load", str(dump))
    assert code == 0, err
    assert "from " + str(dump) + " into /dac_node (" in out and "read-only at their value" in out
    assert node.get_parameter("susan.max_features").value == 300
    refused = tmp_path / "refused.yaml"
    refused.write_text(
        "/**:\n  ros__parameters:\n    susan:\n      max_features: 222\n"
        "    image_transport: compressed\n"
    )
    code, _, err = run("load", str(refused))
    assert code == 1 and "nothing loaded" in err and "image_transport" in err
    assert node.get_parameter("susan.max_features").value == 300
    keyed = tmp_path / "keyed.yaml"
    keyed.write_text("dac:\n  ros__parameters:\n    time_budget: 1.0\n")
    code, _, err = run("load", str(keyed))
    assert code == 2 and f"parameter file {keyed} has no section for /dac_node" in err
    # a relative --node is resolved in the namespace; a wrong one lists those that answer
    code, _, err = run("--timeout", "3", "get", "time_budget", "--ros-args", "-r", "__ns:=/x")
    assert code == 2 and "no node /x/dac_node answers parameter requests after 3 s" in err
    assert "nodes that do: " in err and "/dac_node" in err.split("nodes that do: ")[1]


def test_a_max_rate_change_takes_effect_at_once(nodes, spin_until, sequence):
    node, pub, both = rate_capped_camera(nodes, spin_until, "rate_change", 0.001)
    pub.publish(frame_msg(sequence.frames[0], 0))
    assert spin_until(both, lambda: node.stats.processed == 1)
    pub.publish(frame_msg(sequence.frames[1], 1))  # waits for the 1000 s the cap gives ...
    assert spin_until(both, lambda: node.slot.occupied)
    node.set_parameters([Parameter("max_rate", value=0.0)])
    assert spin_until(both, lambda: node.stats.processed == 2, timeout=30)  # ... until now


def test_periods_of_log_lines_and_diagnostics_have_lower_bounds(nodes):
    node = nodes.dac("periods")
    for name, tiny, least in (("diagnostics_period", 1e-6, 0.1), ("stats_period", 1e-6, 1.0)):
        (refused,) = node.set_parameters([Parameter(name, value=tiny)])
        assert not refused.successful
        assert refused.reason == f"{name}=1e-06 must be 0 (off) or at least {least:g}"
        (accepted,) = node.set_parameters([Parameter(name, value=least)])
        assert accepted.successful
    assert node._diagnostics_timer.timer_period_ns == 10**8
    with pytest.raises(ValueError, match=r"stats_period=0\.5 must be 0"):
        nodes.dac("periods_at_start", stats_period=0.5)


def test_use_sim_time_without_a_clock_is_said_and_diagnostics_go_on(nodes, spin_until, capfd):
    """ROS time stands still without /clock: the node's timers run on wall time, it warns in
    the log and on /diagnostics, and a /clock that arrives ends both.
    """
    from builtin_interfaces.msg import Time
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from rosgraph_msgs.msg import Clock

    node = nodes.dac("sim_time", use_sim_time=True, diagnostics_period=0.2, no_image_warning=0.0)
    listener = nodes.plain("sim_time_listener")
    statuses = []
    listener.create_subscription(DiagnosticArray, "/diagnostics", statuses.append, 50)
    clock = listener.create_publisher(Clock, "/clock", 10)

    def ours():
        return [s for a in statuses for s in a.status if s.name == node.diagnostic_name]

    log = []

    def warned_in_log():
        log.append(capfd.readouterr().err)
        return "use_sim_time is true but no /clock message has arrived in " in "".join(log)

    assert spin_until(
        [node, listener],
        lambda: any(s.level == DiagnosticStatus.WARN for s in ours()) and warned_in_log(),
        timeout=60,
    )
    warned = next(s for s in ours() if s.level == DiagnosticStatus.WARN)
    assert warned.message.startswith("use_sim_time: no /clock for ")
    assert len(ours()) >= 25  # every 0.2 s of wall time, ROS time standing still at 0
    assert "Publish /clock (dac_play --clock) or set use_sim_time:=false" in "".join(log)
    ticks = [0]

    def tick():
        ticks[0] += 1
        clock.publish(Clock(clock=Time(sec=100 + ticks[0])))
        return False

    seen = len(ours())
    spin_until([node, listener], lambda: tick() or len(ours()) > seen + 10, timeout=60)
    assert ours()[-1].level == DiagnosticStatus.OK, ours()[-1].message
