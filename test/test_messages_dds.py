"""The custom messages and Image over real DDS: in one process and across two processes."""

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from dac_ros.image_codec import imgmsg_to_numpy
from dac_ros.ros_messages import numpy_to_imgmsg

pytestmark = pytest.mark.dds


def test_tests_run_against_the_installed_package():
    import dac_ros
    import dac_ros.msg

    assert "site-packages" in Path(dac_ros.__file__).parts
    assert {"Correspondences", "OcclusionMaps"} <= set(dir(dac_ros.msg))


def sample_correspondences():
    from builtin_interfaces.msg import Time
    from std_msgs.msg import Header

    from dac_ros.msg import Correspondences

    msg = Correspondences()
    msg.header = Header(stamp=Time(sec=12, nanosec=500), frame_id="camera_optical")
    msg.previous_stamp = Time(sec=12, nanosec=400)
    msg.previous_sequence, msg.current_sequence = 41, 42
    msg.image_width, msg.image_height = 640, 480
    msg.previous_x = [1.5, 10.0, 300.25]
    msg.previous_y = [2.5, 20.0, 400.75]
    msg.current_x = [2.0, 11.0]
    msg.current_y = [3.0, 21.0]
    msg.match_previous = [0, 1]
    msg.match_current = [0, 1]
    msg.match_distance = [0.125, 0.5]
    msg.epochs, msg.converged = 2, True
    return msg


def sample_occlusion_maps():
    from dac_ros.msg import OcclusionMaps

    source = sample_correspondences()
    msg = OcclusionMaps(header=source.header, previous_stamp=source.previous_stamp)
    msg.previous_sequence, msg.current_sequence = 41, 42
    msg.previous_x, msg.previous_y = source.previous_x, source.previous_y
    msg.current_x, msg.current_y = source.current_x, source.current_y
    msg.previous_state = [OcclusionMaps.MATCHED, OcclusionMaps.MATCHED, OcclusionMaps.OCCLUDED]
    msg.current_state = [OcclusionMaps.MATCHED, OcclusionMaps.MATCHED]
    msg.previous_winner = [0, 1, -1]
    msg.current_winner = [0, 1]
    return msg


def test_messages_and_image_in_one_process(ros_context, spin_until):
    import rclpy
    from rclpy.qos import QoSProfile
    from sensor_msgs.msg import Image

    from dac_ros.msg import Correspondences, OcclusionMaps

    pub_node = rclpy.create_node("pub", context=ros_context)
    sub_node = rclpy.create_node("sub", context=ros_context)
    qos = QoSProfile(depth=10)
    received = {}
    topics = {"image": Image, "correspondences": Correspondences, "occlusion_maps": OcclusionMaps}
    pubs = {name: pub_node.create_publisher(t, name, qos) for name, t in topics.items()}
    for name, msg_type in topics.items():
        sub_node.create_subscription(
            msg_type, name, lambda m, n=name: received.setdefault(n, m), qos
        )

    image = np.arange(48 * 64, dtype=np.uint16).reshape(48, 64)
    outgoing = {
        "image": numpy_to_imgmsg(image, "mono16"),
        "correspondences": sample_correspondences(),
        "occlusion_maps": sample_occlusion_maps(),
    }

    def publish_and_check():
        for name, pub in pubs.items():
            if name not in received:
                pub.publish(outgoing[name])
        return len(received) == len(topics)

    assert spin_until([pub_node, sub_node], publish_and_check, timeout=15)
    np.testing.assert_array_equal(imgmsg_to_numpy(received["image"]), image)
    assert received["correspondences"] == outgoing["correspondences"]
    assert received["occlusion_maps"] == outgoing["occlusion_maps"]
    pub_node.destroy_node()
    sub_node.destroy_node()


PUBLISHER = textwrap.dedent("""
    import sys, time
    import rclpy
    sys.path.insert(0, sys.argv[1])
    from test_messages_dds import sample_correspondences
    from dac_ros.msg import Correspondences
    rclpy.init()
    node = rclpy.create_node("remote_publisher")
    pub = node.create_publisher(Correspondences, "remote_correspondences", 10)
    deadline = time.monotonic() + 30
    while rclpy.ok() and time.monotonic() < deadline:
        pub.publish(sample_correspondences())
        rclpy.spin_once(node, timeout_sec=0.1)
    rclpy.shutdown()
""")


@pytest.mark.multiprocess
def test_correspondences_across_two_processes(ros_context, spin_until, tmp_path):
    import rclpy

    from dac_ros.msg import Correspondences

    proc = subprocess.Popen(
        [sys.executable, "-c", PUBLISHER, str(Path(__file__).parent)],
        env=dict(os.environ),
        cwd=tmp_path,
    )
    try:
        node = rclpy.create_node("local_subscriber", context=ros_context)
        received = []
        node.create_subscription(Correspondences, "remote_correspondences", received.append, 10)
        assert spin_until([node], lambda: received, timeout=25), (
            "nothing arrived from the other process"
        )
        assert received[0] == sample_correspondences()
        node.destroy_node()
    finally:
        proc.terminate()
        proc.wait(timeout=10)
