"""``dac_node``: SUSAN + DAC on consecutive frames of an image topic.

Subscribes ``image`` (``sensor_msgs/Image``; with ``transport:=compressed``,
``<image>/compressed`` as ``sensor_msgs/CompressedImage``), publishes ``correspondences``
(``dac_ros/Correspondences``), ``occlusion_maps`` (``dac_ros/OcclusionMaps``) and, while
someone subscribes, ``~/debug_image`` (bgr8). Service ``~/reset`` (``std_srvs/Trigger``).

Threading: the subscription callback only stores the newest message (keep-latest, depth 1,
overwritten frames are counted as dropped); a worker thread converts, processes and
publishes, so latency never grows when processing is slower than the camera.
"""

from __future__ import annotations

import sys
import threading
import time
from collections import deque

import numpy as np
import rclpy
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
    SetParametersResult,
)
from rclpy.exceptions import InvalidParameterValueException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from rclpy.qos_overriding_options import QoSOverridingOptions
from sensor_msgs.msg import CompressedImage, Image
from std_srvs.srv import Trigger

from dac_ros.msg import Correspondences, OcclusionMaps

from .config import SETTINGS, pipeline_config
from .image_codec import compressed_to_gray, imgmsg_to_gray, numpy_to_imgmsg
from .overlay import draw_matches
from .pipeline import FrameMatcher, warm_up
from .ros_messages import pair_to_messages

NODE_PARAMETERS = (
    ("transport", "raw", "Input transport: raw (sensor_msgs/Image on image) or compressed "
     "(sensor_msgs/CompressedImage on <image>/compressed)", None, True),
    ("max_rate", 0.0, "Processing rate cap, Hz (0 = unlimited); frames beyond are dropped",
     (0.0, 1000.0), False),
    ("no_image_warning", 5.0, "Warn when no image arrived for this long, s (0 = never)",
     (0.0, 3600.0), False),
    ("stats_period", 10.0, "Period of the statistics log line, s (0 = never)", (0.0, 3600.0),
     False),
)


def _stamp_seconds(stamp) -> float:
    return stamp.sec + 1e-9 * stamp.nanosec


def _descriptor(name, default, description, value_range, read_only):
    descriptor = ParameterDescriptor(name=name, description=description, read_only=read_only)
    if isinstance(default, bool):
        descriptor.type = ParameterType.PARAMETER_BOOL
    elif isinstance(default, int):
        descriptor.type = ParameterType.PARAMETER_INTEGER
        if value_range is not None:
            descriptor.integer_range = [IntegerRange(from_value=int(value_range[0]),
                                                     to_value=int(value_range[1]), step=1)]
    elif isinstance(default, float):
        descriptor.type = ParameterType.PARAMETER_DOUBLE
        if value_range is not None:
            descriptor.floating_point_range = [FloatingPointRange(
                from_value=float(value_range[0]), to_value=float(value_range[1]), step=0.0)]
    elif isinstance(default, list):
        descriptor.type = ParameterType.PARAMETER_STRING_ARRAY
    else:
        descriptor.type = ParameterType.PARAMETER_STRING
    return descriptor


class FrameStats:
    """Rolling per-frame figures for the statistics line and the shutdown summary."""

    def __init__(self, window: int = 300):
        self.latency_ms = deque(maxlen=window)
        self.process_ms = deque(maxlen=window)
        self.matches = deque(maxlen=window)
        self.occluded = deque(maxlen=window)
        self.received = self.processed = self.pairs = self.dropped = self.rejected = 0
        self.started = time.monotonic()

    def line(self) -> str:
        elapsed = max(time.monotonic() - self.started, 1e-9)
        if not self.latency_ms:
            return (f"{self.received} frames received, {self.dropped} dropped, "
                    f"{self.rejected} rejected, no pair processed yet")
        lat = np.percentile(self.latency_ms, [50, 95])
        return (f"{self.processed / elapsed:.1f} fps processed, latency p50 {lat[0]:.1f} ms "
                f"p95 {lat[1]:.1f} ms, processing median {np.median(self.process_ms):.1f} ms, "
                f"matches median {np.median(self.matches):.0f}, occluded median "
                f"{np.median(self.occluded):.0f}; {self.received} received, {self.pairs} pairs, "
                f"{self.dropped} dropped, {self.rejected} rejected")


class DacNode(Node):
    """Thin adapter: message -> gray -> FrameMatcher -> messages."""

    def __init__(self, **kwargs):
        super().__init__("dac_node", **kwargs)
        for name, default, description, value_range, read_only in NODE_PARAMETERS:
            self.declare_parameter(name, default,
                                   _descriptor(name, default, description, value_range, read_only))
        for s in SETTINGS:
            value_range = None if s.low is None else (s.low, s.high)
            description = s.description + (f" (one of: {', '.join(s.choices)})" if s.choices else "")
            self.declare_parameter(s.name, s.default, _descriptor(
                s.name, s.default, description, value_range, s.read_only))
        config = pipeline_config(self._pipeline_values())  # raises on a bad start value
        self.add_on_set_parameters_callback(self._on_set_parameters)

        started = time.perf_counter()
        warm_up(config)  # compile/load the numba kernels before the first frame
        self.get_logger().debug(f"warm-up took {time.perf_counter() - started:.2f} s")
        self.matcher = FrameMatcher(config)
        self._pending_config = None
        self.stats = FrameStats()
        self._slot = None
        self._slot_lock = threading.Condition()
        self._stopping = False
        self._last_frame_time = None
        self._last_reject_log = 0.0
        self._reset_requested = None
        self._previous_stamp = None

        transport = self.get_parameter("transport").value
        if transport not in ("raw", "compressed"):
            raise ValueError(f"transport must be 'raw' or 'compressed', got {transport!r}")
        base = self.resolve_topic_name("image")
        self.input_topic = base if transport == "raw" else base + "/compressed"
        self._compressed = transport == "compressed"
        overrides = QoSOverridingOptions.with_default_policies()
        # A fresh profile: rclpy writes QoS overrides into the profile object it is given, and
        # qos_profile_sensor_data is shared by every node of the process.
        sensor_qos = QoSProfile(history=qos_profile_sensor_data.history,
                                depth=qos_profile_sensor_data.depth,
                                reliability=qos_profile_sensor_data.reliability,
                                durability=qos_profile_sensor_data.durability)
        subscription = self.create_subscription(
            CompressedImage if self._compressed else Image, self.input_topic, self._on_image,
            sensor_qos, qos_overriding_options=overrides)
        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.correspondences_pub = self.create_publisher(
            Correspondences, "correspondences", reliable, qos_overriding_options=overrides)
        self.occlusion_pub = self.create_publisher(
            OcclusionMaps, "occlusion_maps", reliable, qos_overriding_options=overrides)
        self.debug_pub = self.create_publisher(Image, "~/debug_image", reliable,
                                               qos_overriding_options=overrides)
        self.create_service(Trigger, "~/reset", self._on_reset)
        self._watchdog_started = time.monotonic()
        self.create_timer(1.0, self._watchdog)
        self._last_stats = time.monotonic()
        self._worker = threading.Thread(target=self._work, name="dac_worker", daemon=True)
        self._worker.start()
        qos = self._input_qos = subscription.qos_profile
        self.get_logger().info(
            f"listening on {self.input_topic} ({'CompressedImage' if self._compressed else 'Image'},"
            f" {qos.reliability.name.lower()}, depth {qos.depth});"
            f" publishing {self.resolve_topic_name('correspondences')},"
            f" {self.resolve_topic_name('occlusion_maps')}, "
            f"{self.resolve_topic_name('~/debug_image')}")

    # --- parameters -----------------------------------------------------------------
    def _pipeline_values(self, changes=None) -> dict:
        values = {s.name: self.get_parameter(s.name).value for s in SETTINGS}
        values.update(changes or {})
        if "attributes.names" in values:
            values["attributes.names"] = list(values["attributes.names"])
        return values

    def _on_set_parameters(self, parameters) -> SetParametersResult:
        changes = {p.name: p.value for p in parameters}
        try:
            config = pipeline_config(self._pipeline_values(
                {k: v for k, v in changes.items() if k in {s.name for s in SETTINGS}}))
        except ValueError as error:
            return SetParametersResult(successful=False, reason=str(error))
        self._pending_config = config  # applied by the worker before the next frame
        return SetParametersResult(successful=True)

    # --- input ------------------------------------------------------------------------
    def _on_image(self, msg) -> None:
        self._last_frame_time = time.monotonic()
        with self._slot_lock:
            self.stats.received += 1
            if self._slot is not None:
                self.stats.dropped += 1
            self._slot = (msg, time.monotonic())
            self._slot_lock.notify()

    def _on_reset(self, request, response):
        self._reset_requested = "~/reset service"
        response.success = True
        response.message = "matcher will reset before the next frame"
        return response

    def _watchdog(self) -> None:
        limit = self.get_parameter("no_image_warning").value
        since = self._last_frame_time or self._watchdog_started
        if limit > 0 and time.monotonic() - since > limit:
            self.get_logger().warning(
                f"no images received after {time.monotonic() - since:.0f} s on {self.input_topic}"
                f" (subscription QoS: {self._input_qos.reliability.name.lower()},"
                f" {self._input_qos.durability.name.lower()}: a best-effort subscription accepts"
                " reliable and best-effort publishers, a reliable one only reliable ones;"
                " check the topic name, type and ROS_DOMAIN_ID)",
                throttle_duration_sec=max(limit, 1.0))
        period = self.get_parameter("stats_period").value
        if period > 0 and time.monotonic() - self._last_stats >= period:
            self._last_stats = time.monotonic()
            self.get_logger().info(self.stats.line())

    # --- worker -----------------------------------------------------------------------
    def _work(self) -> None:
        last_start = 0.0
        while True:
            with self._slot_lock:
                while self._slot is None and not self._stopping:
                    self._slot_lock.wait(timeout=0.5)
                rate = self.get_parameter("max_rate").value
                not_before = last_start + 1.0 / rate if rate > 0 else 0.0
                # Frames arriving during this wait overwrite the slot (counted as dropped).
                while not self._stopping and time.monotonic() < not_before:
                    self._slot_lock.wait(timeout=not_before - time.monotonic())
                if self._stopping:
                    return
                item, self._slot = self._slot, None
            last_start = time.monotonic()
            try:
                self._process(*item)
            except Exception as error:  # the node never dies on input
                self.get_logger().error(f"frame processing failed: {error!r}")

    def _process(self, msg, received_at: float) -> None:
        if self._pending_config is not None:
            config, self._pending_config = self._pending_config, None
            self.matcher.set_config(config)
            if self.matcher.last_reset_reason == "detection settings changed":
                self.get_logger().warning("detection settings changed: matcher reset")
        if self._reset_requested:
            self.matcher.reset(self._reset_requested)
            self.get_logger().info(f"matcher reset ({self._reset_requested})")
            self._reset_requested = None
        bit_depth = self.matcher.config.bit_depth
        try:
            if self._compressed:
                gray = compressed_to_gray(msg, bit_depth=bit_depth)
            else:
                gray = imgmsg_to_gray(msg, bit_depth=bit_depth)
        except ValueError as error:
            self.stats.rejected += 1
            now = time.monotonic()
            if now - self._last_reject_log > 2.0:
                self._last_reject_log = now
                sizes = ("" if self._compressed else
                         f", {getattr(msg, 'width', '?')}x{getattr(msg, 'height', '?')}"
                         f" step {getattr(msg, 'step', '?')}, {len(msg.data)} bytes")
                encoding = getattr(msg, "format" if self._compressed else "encoding", "?")
                self.get_logger().warning(
                    f"skipping image on {self.input_topic} (encoding {encoding!r}{sizes}): {error}"
                    f" [{self.stats.rejected} rejected so far]")
            return
        stamp = _stamp_seconds(msg.header.stamp)
        had_previous = self.matcher.has_previous
        result = self.matcher.process(gray, stamp)
        self.stats.processed += 1
        if result is None:
            if had_previous:
                self.get_logger().warning(f"matcher reset: {self.matcher.last_reset_reason}")
            self._previous_stamp = msg.header.stamp
            return
        correspondences, maps = pair_to_messages(result, msg.header, self._previous_stamp)
        self._previous_stamp = msg.header.stamp
        self.correspondences_pub.publish(correspondences)
        self.occlusion_pub.publish(maps)
        if self.debug_pub.get_subscription_count() > 0:
            canvas = draw_matches(gray, result.keypoints1, result.keypoints2, result.matches,
                                  result.dac.occluded1, result.dac.occluded2)
            self.debug_pub.publish(numpy_to_imgmsg(canvas, "bgr8", msg.header))
        self.stats.pairs += 1
        self.stats.latency_ms.append(1e3 * (time.monotonic() - received_at))
        self.stats.process_ms.append(result.timings_ms["total"])
        self.stats.matches.append(len(result.matches))
        self.stats.occluded.append(int(result.dac.occluded1.sum() + result.dac.occluded2.sum()))

    def stop(self) -> None:
        with self._slot_lock:
            self._stopping = True
            self._slot_lock.notify()
        self._worker.join(timeout=5.0)
        summary = "summary: " + self.stats.line()
        if self.context.ok():
            self.get_logger().info(summary)
        else:  # after Ctrl-C / SIGTERM the context is gone, and with it /rosout
            print(f"[dac_node] {summary}", file=sys.stderr)


def main(args=None) -> int:
    rclpy.init(args=args)
    node = None
    try:
        node = DacNode()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ValueError, InvalidParameterValueException) as error:  # bad start-up parameter
        print(f"dac_node: invalid parameter: {error}", file=sys.stderr)
        return 2
    except Exception:
        if rclpy.ok():
            raise
        # Ctrl-C / SIGTERM arrived during start-up: rclpy's handler already shut the context
        # down, so creating the executor failed. That is a clean shutdown.
    finally:
        if node is not None:
            node.stop()
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
