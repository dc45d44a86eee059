"""dac_node with an IMU over DDS: image + camera_info + sensor_msgs/Imu streams of a rotating
camera, the gyro prior used (Correspondences.motion_prior), and each IMU fault handled.
"""

import cv2
import numpy as np
import pytest
import rclpy
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CameraInfo, Image, Imu
from skimage import data

from dac_ros.ros_messages import numpy_to_imgmsg
from dac_ros.synthetic_sequence import make_rotation_sequence

pytestmark = pytest.mark.dds

RELIABLE = QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE)
START_NS = 100 * 10**9  # the stream's clock: frame t at 100 s + t / 10 s


@pytest.fixture(scope="module")
def camera():
    source = cv2.resize(data.astronaut()[..., 1], (1024, 768))
    return make_rotation_sequence(source, 7, seed=3)


def stamp_ns(seconds: float) -> int:
    return START_NS + round(seconds * 1e9)


def stamped(msg, ns: int):
    msg.header.stamp.sec, msg.header.stamp.nanosec = ns // 10**9, ns % 10**9
    msg.header.frame_id = "camera"
    return msg


class Stream:
    """A DacNode with the IMU on, and a client publishing images, camera_info and IMU
    samples, collecting the correspondences.
    """

    def __init__(self, context, spin_until, camera, namespace, rescue_alignment=False):
        from dac_ros.msg import Correspondences
        from dac_ros.node import DacNode

        overrides = {
            "stats_period": 0.0,
            "imu.enabled": True,
            f"qos_overrides./{namespace}/image.subscription.reliability": "reliable",
            f"qos_overrides./{namespace}/imu.subscription.reliability": "reliable",
        }
        if not rescue_alignment:
            # the gyro prior as the pair's prior (with the rescue's alignment, on by default,
            # the gyro seeds the alignment and the aligned motion comes first)
            overrides |= {"pipeline.rescue_alignment": False}
        self.node = DacNode(
            context=context,
            namespace=namespace,
            parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()],
        )
        self.client = rclpy.create_node("imu_client", context=context, namespace=namespace)
        self.images = self.client.create_publisher(Image, "image", RELIABLE)
        self.imu = self.client.create_publisher(Imu, "imu", RELIABLE)
        self.infos = self.client.create_publisher(CameraInfo, "camera_info", RELIABLE)
        self.results = []
        self.client.create_subscription(Correspondences, "correspondences", self.results.append, 10)
        self.spin_until, self.camera = spin_until, camera
        self.both = [self.node, self.client]
        self.sent_samples = 0
        assert spin_until(
            self.both,
            lambda: (
                self.images.get_subscription_count() > 0
                and self.imu.get_subscription_count() > 0
                and self.infos.get_subscription_count() > 0
                and self.node.subscription.get_publisher_count() > 0
                and self.node._imu_subscription.get_publisher_count() > 0
            ),
            30,
        )

    def send_info(self):
        info = CameraInfo(
            distortion_model="plumb_bob",
            width=640,
            height=480,
            k=self.camera.k.ravel().tolist(),
            d=[],
        )
        stamped(info, START_NS)
        assert self.spin_until(
            self.both,
            lambda: (self.infos.publish(info), self.node.sensors.latest_camera)[1] is not None,
        )

    def send_samples(self, until_s: float, skip=lambda t: False, restarts: bool = False):
        """IMU samples up to ``until_s`` (stream seconds, not yet sent, not skipped); wait
        until the node holds them all (only them, if the buffer ``restarts`` at the first).
        """
        times, rates = self.camera.gyro_times, self.camera.gyro_rates
        wanted = [k for k in range(len(times)) if times[k] <= until_s]
        before = 0 if restarts else len(self.node.sensors.gyro_buffer)
        for k in wanted[self.sent_samples :]:
            if skip(times[k]):
                continue
            msg = Imu()
            msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z = map(
                float, rates[k]
            )
            self.imu.publish(stamped(msg, stamp_ns(times[k])))
        expected = before + sum(not skip(times[k]) for k in wanted[self.sent_samples :])
        self.sent_samples = len(wanted)
        assert self.spin_until(
            self.both, lambda: len(self.node.sensors.gyro_buffer) >= expected, 30
        )

    def send_frame(self, t: int):
        msg = stamped(
            numpy_to_imgmsg(self.camera.sequence.frames[t], "mono8"),
            stamp_ns(self.camera.frame_times[t]),
        )
        processed = self.node.stats.processed + 1
        pairs = len(self.results) + (t > 0)
        self.images.publish(msg)
        assert self.spin_until(
            self.both,
            lambda: self.node.stats.processed == processed and len(self.results) == pairs,
            60,
        )

    def close(self):
        self.node.stop()
        self.node.destroy_node()
        self.client.destroy_node()


def correct_share(camera, t, corr):
    p1 = np.column_stack([corr.previous_x, corr.previous_y])[list(corr.match_previous)]
    p2 = np.column_stack([corr.current_x, corr.current_y])[list(corr.match_current)]
    return camera.sequence.correct(t - 1, p1, p2).mean()


def test_image_imu_and_camera_info_streams_give_gyro_priors(ros_context, spin_until, camera, capfd):
    stream = Stream(ros_context, spin_until, camera, "gyro_ok")
    try:
        stream.send_frame(0)  # no camera_info yet: the next pair goes without the gyro
        stream.send_samples(camera.frame_times[1] + 0.02)
        stream.send_frame(1)
        stream.send_info()
        for t in range(2, 7):
            stream.send_samples(camera.frame_times[t] + 0.02)
            stream.send_frame(t)
        priors = [corr.motion_prior for corr in stream.results]
        assert priors[0] != "gyro" and priors[1:] == ["gyro"] * 5, priors
        assert stream.node.stats.gyro == {"used": 5, "fallbacks": 1, "refused": 0}
        for t, corr in enumerate(stream.results, start=1):
            assert correct_share(camera, t, corr) >= 0.93
        assert "priors: 5 gyro" in stream.node.stats.prior_counts()
    finally:
        stream.close()
    log = capfd.readouterr().err
    assert "a pair without the gyro: no camera_info on /gyro_ok/camera_info" in log
    assert "gyro: 5 pairs predicted, 1 without it" in log  # the summary


def test_messages_say_what_predicted_each_pair_and_why_dac_stopped(
    ros_context, spin_until, camera, monkeypatch
):
    """With the defaults and an IMU: a pair whose rescue the gyro placed says
    "gyro+aligned", one without IMU samples "aligned"; DAC ends after its scheduled epoch
    ("max_epochs", not converged), and a pair the time budget cuts says "deadline".
    """
    from types import SimpleNamespace

    from dac_ros.kernels import som_driver

    stream = Stream(ros_context, spin_until, camera, "said", rescue_alignment=True)
    try:
        stream.send_info()
        for t in range(3):
            stream.send_samples(camera.frame_times[t] + 0.02)
            stream.send_frame(t)
        stream.send_frame(3)  # no IMU sample at or after it: the gyro cannot say
        # DAC's clock only (detection's is another module's): DAC finds its deadline passed
        monkeypatch.setattr(som_driver, "time", SimpleNamespace(perf_counter=lambda: float("inf")))
        stream.send_samples(camera.frame_times[4] + 0.02)
        stream.send_frame(4)
        monkeypatch.undo()
        said = [(c.motion_prior, c.stop_reason, c.converged) for c in stream.results]
        assert said == [
            ("gyro+aligned", "max_epochs", False),
            ("gyro+aligned", "max_epochs", False),
            ("aligned", "max_epochs", False),
            ("gyro+aligned", "deadline", False),
        ], said
        assert stream.node.stats.over_budget == 1
        assert stream.node.stats.gyro == {"used": 3, "fallbacks": 1, "refused": 0}
        assert len(stream.results[2].match_previous) > 300
    finally:
        stream.close()


def test_imu_faults_leave_the_pair_without_the_gyro_and_are_said(
    ros_context, spin_until, camera, capfd
):
    stream = Stream(ros_context, spin_until, camera, "gyro_faults")
    times = camera.frame_times
    try:
        stream.send_info()
        stream.send_samples(times[0] + 0.02)
        stream.send_frame(0)
        stream.send_samples(times[1] + 0.02)
        stream.send_frame(1)  # whole: gyro
        # Missing: no sample yet at or after frame 2's stamp.
        stream.send_samples(times[2] - 0.03)
        stream.send_frame(2)
        # A gap of 70 ms inside the interval of frame 3.
        stream.send_samples(times[3] + 0.02, skip=lambda s: times[2] + 0.01 < s < times[2] + 0.08)
        stream.send_frame(3)
        # Out of order: a sample older than the last one is refused, counted.
        refused = stream.node.stats.gyro["refused"] + 1
        late = Imu()
        stream.imu.publish(stamped(late, stamp_ns(times[2])))
        assert spin_until(stream.both, lambda: stream.node.stats.gyro["refused"] == refused)
        stream.send_samples(times[4] + 0.02)
        stream.send_frame(4)  # whole again: gyro
        priors = [corr.motion_prior for corr in stream.results]
        assert priors[0] == "gyro" and priors[3] == "gyro", priors
        assert priors[1] != "gyro" and priors[2] != "gyro", priors
        assert stream.node.stats.gyro == {"used": 2, "fallbacks": 2, "refused": 1}
        for t, corr in enumerate(stream.results, start=1):
            assert correct_share(camera, t, corr) >= 0.9  # the fallback priors still match
    finally:
        stream.close()
    log = capfd.readouterr().err
    assert "a pair without the gyro: no IMU sample yet at or after the frame" in log
    assert "ignoring an IMU sample on /gyro_faults/imu: sample at 100.2" in log


def imu_sample(ns: int, rate=(0.0, 0.0, 0.0)) -> Imu:
    msg = Imu()
    msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z = rate
    return stamped(msg, ns)


def test_one_wrong_stamp_or_absurd_rate_never_disables_the_gyro(
    ros_context, spin_until, camera, capfd
):
    stream = Stream(ros_context, spin_until, camera, "gyro_hostile")
    times, sensors = camera.frame_times, stream.node.sensors
    try:
        stream.send_info()
        # Before any frame: a sample stamped 31 years ahead is taken (no camera clock yet) ...
        stream.imu.publish(imu_sample(START_NS + 31 * 365 * 86400 * 10**9))
        assert spin_until(stream.both, lambda: len(sensors.gyro_buffer) == 1)
        # ... and the true samples after it restart the buffer instead of being refused.
        stream.send_samples(times[0] + 0.02, restarts=True)
        assert sensors.gyro_buffer.jumps == 1
        stream.send_frame(0)
        stream.send_samples(times[1] + 0.02)
        # With the camera's clock known: far stamps and absurd rates are refused themselves.
        ahead = stamp_ns(times[1] + 3600.0)
        stream.imu.publish(imu_sample(ahead))
        stream.imu.publish(imu_sample(stamp_ns(times[1] + 0.021), (1e308, 0.0, 0.0)))
        assert spin_until(stream.both, lambda: stream.node.stats.gyro["refused"] == 2)
        for t in range(1, 5):
            stream.send_frame(t)
            stream.send_samples(times[t + 1] + 0.02)
        priors = [corr.motion_prior for corr in stream.results]
        assert priors == ["gyro"] * 4, priors
        assert stream.node.stats.gyro == {"used": 4, "fallbacks": 0, "refused": 2}
        assert stream.node.stats.processed == 5
    finally:
        stream.close()
    log = capfd.readouterr().err
    assert "the IMU clock on /gyro_hostile/imu jumped back to" in log  # (refusals: test_gyro)
