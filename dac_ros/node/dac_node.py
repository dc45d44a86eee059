"""``dac_node``: SUSAN + DAC on consecutive frames of an image topic (its managed variant,
``dac_lifecycle_node``, is :mod:`dac_ros.node.lifecycle`).

Subscribes ``image`` (``sensor_msgs/Image``; with ``image_transport:=compressed``,
``<image>/compressed`` as ``sensor_msgs/CompressedImage``), publishes ``correspondences``
(``dac_ros/Correspondences``), ``occlusion_maps`` (``dac_ros/OcclusionMaps``) and, while
someone subscribes, ``~/debug_image`` (bgr8). Service ``~/reset`` (``std_srvs/Trigger``).

Threading: the subscription callback only stores the message in a :class:`LatestSlot`
(keep-latest by default: ``queue_depth`` 1, an overwritten frame is counted as dropped; with a
larger ``queue_depth`` that many wait in order, the oldest dropped beyond); a worker thread
converts, processes and publishes, so latency never grows beyond ``queue_depth`` frames when
processing is slower than the camera.
With ``threads`` >= 2 a second thread takes the newest message, decodes it and has its
features detected in a worker process (:class:`~dac_ros.detection_worker.DetectionWorker`,
:meth:`FrameMatcher.detect_ahead`) while the worker thread matches the pair before, and hands
it over (:class:`Handoff`, depth 1: it waits for the worker thread, so no detection is
wasted). Results equal one thread's for the same frames.
"""

from __future__ import annotations

import threading
import time
from dataclasses import replace

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from rclpy.qos_overriding_options import QoSOverridingOptions
from rclpy.subscription import Subscription
from sensor_msgs.msg import CameraInfo, CompressedImage, Image, Imu
from std_srvs.srv import Trigger

from ..budget import OverBudget
from ..config import (
    NODE_SETTINGS,
    SETTINGS,
    PipelineConfig,
    check_value,
    pipeline_config,
    unknown_names,
)
from ..detection_worker import DetectionWorker
from ..diagnostics import HealthMonitor, diagnostic_array
from ..kernel_cache import compiling_notice, uncached_kernels
from ..live_view import LiveView, is_loopback
from ..pipeline import pipeline_threads, warm_up
from ..ros_messages import MessageMatcher
from . import hints
from .outputs import NodeOutputs
from .parameters import (
    PIPELINE_NAMES,
    UnknownParameter,
    declare_settings,
    pipeline_values,
    validated_change,
)
from .runtime import FrameStats, Handoff, LatestSlot
from .sensors import SensorInputs, gyro_config_from, stamp_ns


class DacNode(Node):
    """Thin adapter: image message -> :class:`MessageMatcher` -> published messages.

    The plain node configures and activates itself in the constructor. Its set-up is in the
    steps a managed node takes one by one (:class:`DacLifecycleNode`): the constructor declares
    the parameters (unconfigured); :meth:`_configure` validates them, warms the kernels up and
    creates the publishers, ``~/reset`` and the ``/diagnostics`` timer (inactive);
    :meth:`_activate` subscribes and starts the worker threads (active); :meth:`_deactivate`
    and :meth:`_cleanup` undo them.

    ``announce=False`` leaves the "listening on" line to a later :meth:`announce` call;
    ``start=False`` leaves configuring and activating to :meth:`start` (``main`` compiles the
    kernels in between, watching for a signal). Other keyword arguments go to
    ``rclpy.node.Node``.
    """

    def __init__(self, *, announce: bool = True, start: bool = True, **kwargs):
        super().__init__("dac_node", **kwargs)
        #: The parameter names given to this node (-p, --params-file), before declaring.
        self.parameter_overrides_given = declare_settings(self)
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        self.frames: MessageMatcher | None = None  # None while unconfigured
        self.active = False
        self.subscription: Subscription | None = None
        self._stats_timer = self._diagnostics_timer = None
        self._threads: list[threading.Thread] = []
        transport = self.get_parameter("image_transport").value
        self._compressed = transport == "compressed"
        base = self.resolve_topic_name("image")
        self.input_topic = base + "/compressed" if self._compressed else base
        # The image's sibling camera_info (image_transport's convention), optional.
        self.camera_info_topic = base.rsplit("/", 1)[0] + "/camera_info"
        if start:
            self.start()
            if announce:
                self.announce()

    def start(self) -> None:
        """Configure and activate (what the constructor does unless ``start=False``)."""
        self._configure()
        self._activate()

    def pipeline_settings(self) -> PipelineConfig:
        """The pipeline's settings from the parameters (``ValueError`` naming a bad one)."""
        return pipeline_config(self._pipeline_values())

    def _create_output(self, msg_type, topic: str, qos):
        """A publisher of the node's outputs (a managed node's publish only while active)."""
        return self.create_publisher(
            msg_type, topic, qos, qos_overriding_options=self._qos_overrides
        )

    def _configure(self) -> None:
        """Unconfigured -> inactive: settings validated (``ValueError`` naming the bad one),
        kernels warmed up, matcher, publishers, ``~/reset``, ``/diagnostics``. Every setting
        is validated before anything starts, and a live view started is closed again if the
        configuration fails after it, so a refused configure leaves nothing listening.
        """
        config = self.pipeline_settings()  # raises on a bad value
        for s in NODE_SETTINGS:  # e.g. image_transport's choices, which rclpy does not check
            check_value(s, self.get_parameter(s.name).value)
        gyro_config = gyro_config_from(lambda name: self.get_parameter(name).value)
        self.live_view: LiveView | None = None
        try:
            self._start_configured(config, gyro_config)
        except BaseException:
            if self.live_view is not None:
                self.live_view.close()
                self.live_view = None
            raise

    def _start_configured(self, config: PipelineConfig, gyro_config) -> None:
        """What :meth:`_configure` starts once every setting is valid."""
        if self.get_parameter("live_view.enabled").value:
            self.live_view = view = LiveView(
                self.input_topic,
                self.get_fully_qualified_name(),
                host=self.get_parameter("live_view.host").value,
                port=self.get_parameter("live_view.port").value,
                trail_length=self.get_parameter("live_view.trail_length").value,
                max_clients=self.get_parameter("live_view.max_clients").value,
            )
            self.get_logger().info(
                f"live view on {view.url} (Foxglove: Open connection, Foxglove "
                f"WebSocket); channels {view.image.topic()}, "
                f"{view.annotations.topic()}, {view.statistics.topic()}"
            )
            if not is_loopback(view.host):
                self.get_logger().warning(
                    f"the live view listens on {view.host}, beyond loopback, with no "
                    "authentication or TLS: anyone who can reach it sees the camera. Keep "
                    "live_view.host at 127.0.0.1 and tunnel to it (ssh -L) where you can"
                )
        started = time.perf_counter()
        missing = uncached_kernels()  # none after main's start-up; a new setting may need some
        if missing:
            self.get_logger().info(compiling_notice(missing))
        warm_up(config)  # compile/load the numba kernels before the first frame
        self.get_logger().debug(f"warm-up took {time.perf_counter() - started:.2f} s")
        self.frames = MessageMatcher(config)
        self._pending_config: PipelineConfig | None = None
        self.stats = FrameStats()
        self.health = HealthMonitor(FrameStats.COUNTERS)
        self._dropped_stamps: list[int] = []  # callback -> worker: for matcher.skip
        self._dropped_lock = threading.Lock()
        self._reset_requested: str | None = None  # why, from the ~/reset service
        self._first_frame_logged = False
        self.imu_topic = None
        if gyro_config is not None:
            self.stats.gyro = {}
            self.imu_topic = self.resolve_topic_name("imu")
        self.sensors = SensorInputs(
            self.get_logger(), self.camera_info_topic, gyro_config, self.imu_topic, self.stats.gyro
        )
        self._qos_overrides = QoSOverridingOptions.with_default_policies()
        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.outputs = NodeOutputs(self._create_output, reliable, self.live_view)
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self._reset_service = self.create_service(Trigger, "~/reset", self._on_reset)
        self._restart_diagnostics_timer()
        #: Threads of the frame pipeline (1, or 2 with the detection thread).
        self.threads = pipeline_threads(self.get_parameter("threads").value)
        self.detection_worker = DetectionWorker() if self.threads > 1 else None

    def _activate(self) -> None:
        """Inactive -> active: subscribed, the worker threads started, the matcher fresh (no
        frame from before a deactivation is matched with one after it).
        """
        if self.matcher.has_previous:
            self.matcher.reset("activated after an inactive period")
        self._last_frame_time: float | None = None
        self._last_publication: int | None = None  # publisher sequence number of the last message
        self._publishers_warned = 1
        self._watchdog_started = time.monotonic()
        self._ros_time_seen: int | None = None
        self._ros_time_since = self._watchdog_started
        self.health.reset()
        # A fresh profile: rclpy writes QoS overrides into the profile object it is given, and
        # qos_profile_sensor_data is shared by every node of the process.
        sensor_qos = QoSProfile(
            history=qos_profile_sensor_data.history,
            depth=qos_profile_sensor_data.depth,
            reliability=qos_profile_sensor_data.reliability,
            durability=qos_profile_sensor_data.durability,
        )
        self.slot = LatestSlot(self.get_parameter("queue_depth").value, self._frame_dropped)
        self.handoff = Handoff() if self.threads > 1 else None
        self._stopping = threading.Event()
        self._threads = [threading.Thread(target=self._work, name="dac_worker", daemon=True)]
        if self.handoff is not None:
            self._threads.append(
                threading.Thread(target=self._detect_ahead, daemon=True, name="dac_detection")
            )
        for thread in self._threads:
            thread.start()
        self.subscription = subscription = self.create_subscription(
            CompressedImage if self._compressed else Image,
            self.input_topic,
            self._on_image,
            sensor_qos,
            qos_overriding_options=self._qos_overrides,
        )
        self._camera_subscription = self.create_subscription(
            CameraInfo,
            self.camera_info_topic,
            self.sensors.on_camera_info,
            QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT),
        )
        self._imu_subscription = None
        if self.sensors.gyro_buffer is not None:
            imu_qos = QoSProfile(
                history=qos_profile_sensor_data.history,
                depth=200,
                reliability=qos_profile_sensor_data.reliability,
                durability=qos_profile_sensor_data.durability,
            )
            self._imu_subscription = self.create_subscription(
                Imu, "imu", self.sensors.on_imu, imu_qos, qos_overriding_options=self._qos_overrides
            )
        self._watchdog_timer = self.create_timer(1.0, self._watchdog, clock=self.wall_clock)
        self._restart_stats_timer()
        self._input_qos = subscription.qos_profile
        self.active = True

    def _stop_threads(self) -> None:
        """End the worker threads: a frame in DAC stops within a few ms (``cancel``), one in
        detection when its kernel returns (the kernels run without the GIL, so this thread
        is not held up meanwhile).
        """
        self._stopping.set()
        self.slot.close()
        if self.handoff is not None:
            self.handoff.close()
        for thread in self._threads:
            thread.join(timeout=5.0)
        self._threads = []

    def _deactivate(self) -> None:
        """Active -> inactive: unsubscribed, the threads ended, the matcher reset."""
        self.active = False
        for entity in (self.subscription, self._camera_subscription, self._imu_subscription):
            if entity is not None:
                self.destroy_subscription(entity)
        self.subscription = None
        for timer in (self._watchdog_timer, self._stats_timer):
            if timer is not None:
                self.destroy_timer(timer)
        self._stats_timer = None
        self._stop_threads()
        with self._dropped_lock:
            self._dropped_stamps = []
        if self.matcher.has_previous:
            self.matcher.reset("deactivated")

    def _cleanup(self) -> None:
        """Inactive -> unconfigured: publishers, service, timers and the worker process gone."""
        if self._diagnostics_timer is not None:
            self.destroy_timer(self._diagnostics_timer)
            self._diagnostics_timer = None
        self.outputs.close(self._destroy_output)
        self.live_view = None
        self.destroy_publisher(self.diagnostics_pub)
        self.destroy_service(self._reset_service)
        if self.detection_worker is not None:
            self.detection_worker.close()
            self.detection_worker = None
        self.frames = None

    def _destroy_output(self, publisher) -> None:
        self.destroy_publisher(publisher)

    def announce(self) -> None:
        """Log the input (with its QoS after overrides) and the outputs."""
        qos = self._input_qos
        self.get_logger().info(
            f"listening on {self.input_topic} "
            f"({'CompressedImage' if self._compressed else 'Image'},"
            f" {qos.reliability.name.lower()}, depth {qos.depth});"
            f" publishing {self.resolve_topic_name('correspondences')},"
            f" {self.resolve_topic_name('occlusion_maps')},"
            f" {self.resolve_topic_name('~/debug_image')} and"
            f" {self.resolve_topic_name('~/image_markers')} (these two while subscribed);"
            f" {self.threads} thread{'s' if self.threads > 1 else ''}"
            + (
                " (the next frame detected in a worker process beside matching)"
                if self.threads > 1
                else ""
            )
        )

    @property
    def matcher(self):
        """The core :class:`~dac_ros.pipeline.FrameMatcher`."""
        return self.pipeline.matcher

    @property
    def pipeline(self) -> MessageMatcher:
        """The messages' pipeline (decoding, matching, messages); only while configured."""
        if self.frames is None:
            raise RuntimeError("dac_node is not configured")
        return self.frames

    # --- parameters -----------------------------------------------------------------
    def _pipeline_values(self, changes=None) -> dict:
        return pipeline_values(self, changes)

    def _validate_parameters(self, parameters) -> SetParametersResult:
        """On-set callback: refuse a change (with the reason) that gives no valid config."""
        return validated_change(self, parameters)

    def set_parameters_atomically(self, parameter_list):
        """rclpy's, with unknown names refused by name and with the closest one (the
        parameter services call this; rclpy's own reason would say "undeclared
        parameter(s): []").
        """
        unknown = [p.name for p in parameter_list if not self.has_parameter(p.name)]
        if unknown:
            raise UnknownParameter(
                f"unknown parameter {unknown_names(unknown, [s.name for s in SETTINGS])}"
            )
        return super().set_parameters_atomically(parameter_list)

    def _apply_parameters(self, parameters) -> None:
        """Post-set callback: the accepted values, for the worker before the next frame."""
        if self.frames is None:
            return  # unconfigured: the values are read when configuring
        if any(p.name in PIPELINE_NAMES for p in parameters):
            self._pending_config = pipeline_config(self._pipeline_values())
        if any(p.name == "max_rate" for p in parameters) and self.active:
            self.slot.wake()
        if any(p.name == "stats_period" for p in parameters) and self.active:
            self._restart_stats_timer()
        if any(p.name == "diagnostics_period" for p in parameters):
            self._restart_diagnostics_timer()

    def _periodic(self, timer, parameter: str, callback):
        """``timer`` replaced by one calling ``callback`` every ``parameter`` s (None for 0)."""
        if timer is not None:
            self.destroy_timer(timer)
        period = self.get_parameter(parameter).value
        return self.create_timer(period, callback, clock=self.wall_clock) if period > 0 else None

    def _restart_stats_timer(self) -> None:
        """The statistics line every ``stats_period`` s exactly (none for 0)."""
        self._stats_timer = self._periodic(self._stats_timer, "stats_period", self._log_stats)

    def _log_stats(self) -> None:
        self.get_logger().info(self.stats.line())

    def _restart_diagnostics_timer(self) -> None:
        """The ``/diagnostics`` status every ``diagnostics_period`` s (none for 0)."""
        self._diagnostics_timer = self._periodic(
            self._diagnostics_timer, "diagnostics_period", self.publish_diagnostics
        )

    @property
    def diagnostic_name(self) -> str:
        """The status name, as diagnostic_updater forms it: ``"<node name>: <task>"``."""
        return f"{self.get_name()}: feature matching"

    def publish_diagnostics(self) -> None:
        """One ``DiagnosticStatus`` on ``/diagnostics`` (see :mod:`dac_ros.diagnostics`)."""
        now = time.monotonic()
        since = (self._last_frame_time or self._watchdog_started) if self.active else now
        health = self.health.judge(
            self.stats,
            active=self.active,
            silent_for=now - since,
            silence_limit=self.get_parameter("no_image_warning").value,
            input_topic=self.input_topic,
            now=now,
        )
        view = getattr(getattr(self, "outputs", None), "live_view", None)
        if view is not None:
            health.values.update(view.gate.diagnostic_values())
        stalled = self.sim_time_stalled_for() if self.active else 0.0
        if stalled > hints.SIM_CLOCK_WARNING and health.level == DiagnosticStatus.OK:
            health = replace(
                health,
                level=DiagnosticStatus.WARN,
                message=f"use_sim_time: no /clock for {stalled:.0f} s; {health.message}",
            )
        self.diagnostics_pub.publish(
            diagnostic_array(
                health,
                name=self.diagnostic_name,
                hardware_id=self.input_topic,
                stamp=self.get_clock().now().to_msg(),
            )
        )

    # --- input ------------------------------------------------------------------------
    def _on_image(self, msg, info) -> None:
        now = time.monotonic()
        self._last_frame_time = now
        self.stats.received += 1
        lost = self._count_lost(info.get("publication_sequence_number"))
        self.slot.put((msg, now))  # a frame it pushes out: _frame_dropped
        if lost:
            reliable = self._input_qos.reliability == ReliabilityPolicy.RELIABLE
            self.get_logger().warning(
                hints.frames_lost(lost, self.stats.lost, self.input_topic, reliable),
                throttle_duration_sec=5.0,
            )

    def _count_lost(self, sequence: int | None) -> int:
        """Frames missing between this message and the previous one of the same publisher."""
        if not sequence:  # RMW without publication sequence numbers
            return 0
        previous, self._last_publication = self._last_publication, sequence
        if previous is None or sequence <= previous + 1:
            return 0  # first message, the next one, or a restarted publisher
        if self._input_publishers() > 1:
            return 0  # interleaved publishers: their numbers say nothing of each other
        self.stats.lost += sequence - previous - 1
        return sequence - previous - 1

    def _on_reset(self, request, response):
        self._reset_requested = "~/reset service"
        response.success = True
        response.message = "matcher will reset before the next frame"
        return response

    def image_topics_seen(self) -> str:
        """The image topics of the ROS graph, for the no-images warning."""
        wanted = "sensor_msgs/msg/CompressedImage" if self._compressed else "sensor_msgs/msg/Image"
        return hints.image_topics_seen(
            self.get_topic_names_and_types(),
            wanted,
            self.input_topic,
            self.get_fully_qualified_name(),
            self._compressed,
        )

    def _input_publishers(self) -> int:
        """Publishers of the input topic (0 while unsubscribed)."""
        return self.subscription.get_publisher_count() if self.subscription is not None else 0

    @property
    def wall_clock(self) -> Clock:
        """The steady clock the node's own timers run on (watchdog, statistics line,
        ``/diagnostics``): with ``use_sim_time`` and no ``/clock`` ROS time stands still, and
        a monitor must still hear from the node.
        """
        if getattr(self, "_wall_clock", None) is None:
            self._wall_clock = Clock(clock_type=ClockType.STEADY_TIME)
        return self._wall_clock

    def sim_time_stalled_for(self) -> float:
        """Seconds ROS time has stood still while ``use_sim_time`` is on (0 when it is off or
        moving): no ``/clock`` is arriving. Sampled by the watchdog every second.
        """
        clock = self.get_clock()
        if not getattr(clock, "ros_time_is_active", False):
            return 0.0
        now, ros_now = time.monotonic(), clock.now().nanoseconds
        if ros_now != self._ros_time_seen:
            self._ros_time_seen, self._ros_time_since = ros_now, now
        return now - self._ros_time_since

    def _watchdog(self) -> None:
        stalled = self.sim_time_stalled_for()
        if stalled > hints.SIM_CLOCK_WARNING:
            self.get_logger().warning(
                hints.no_clock(stalled, self._ros_time_seen or 0),
                throttle_duration_sec=10.0,
                throttle_time_source_type=self.wall_clock,
            )
        limit = self.get_parameter("no_image_warning").value
        since = self._last_frame_time or self._watchdog_started
        if limit > 0 and time.monotonic() - since > limit:
            self.get_logger().warning(
                hints.no_images(
                    time.monotonic() - since,
                    self.input_topic,
                    self._input_qos,
                    self.image_topics_seen(),
                ),
                throttle_duration_sec=max(limit, 1.0),
            )
        publishers = self._input_publishers()
        if publishers > self._publishers_warned:
            self.get_logger().warning(hints.many_publishers(publishers, self.input_topic))
        self._publishers_warned = max(publishers, 1)

    def _frame_dropped(self, item) -> None:
        """A frame the mailbox dropped (``(msg, arrival)``): counted, and its stamp booked
        with the matcher before the next frame (:meth:`_book_dropped`).
        """
        self.stats.dropped += 1
        with self._dropped_lock:
            self._dropped_stamps.append(stamp_ns(item[0]))

    # --- worker -----------------------------------------------------------------------
    def _next_message(self, last_start: float):
        """The next message (the oldest waiting; with ``max_rate``, the newest, once the rate
        allows a frame after one started at ``last_start``, the others dropped); None at
        shutdown.
        """

        def earliest() -> float:  # read again whenever max_rate changes while this waits
            rate = self.get_parameter("max_rate").value
            return last_start + 1.0 / rate if rate > 0 else 0.0

        return self.slot.take(earliest=earliest, newest=self.get_parameter("max_rate").value > 0)

    def _detect_ahead(self) -> None:
        """The detection thread (threads >= 2): decode and detect each message, hand it over.
        Whatever fails here (a bad image, the time budget) is left to the worker, which does
        the frame again and reports it as with one thread. The next message is taken once the
        worker has taken the one before (it then matches that one meanwhile): one frame ahead
        of the matching, not two, so a frame does not wait detected while a newer one comes.
        """
        last_start = 0.0
        after = None  # the detection the worker takes just before the next one
        while True:
            if self.handoff is None or not self.handoff.wait_taken():
                return
            item = self._next_message(last_start)
            if item is None:
                return
            last_start = time.monotonic()
            msg, received_at = item
            gray = detection = None
            budget = self.get_parameter("time_budget").value
            try:
                gray = self.pipeline.decode(msg)
                detection = self.matcher.detect_ahead(
                    gray,
                    after=after,
                    worker=self.detection_worker,
                    stamp_ns=stamp_ns(msg),
                    deadline=time.perf_counter() + budget if budget > 0 else None,
                )
            except (ValueError, OverBudget):
                pass
            except Exception as error:  # the node never dies on input
                self.get_logger().warning(
                    f"detection in the worker process failed ({error}); the frame is "
                    "detected with the matching instead",
                    throttle_duration_sec=10.0,
                )
            if self.handoff is None or not self.handoff.put((msg, received_at, gray, detection)):
                return
            after = detection

    def _work(self) -> None:
        last_start = 0.0
        while True:
            if self.handoff is not None:
                item = self.handoff.take()  # (msg, received_at, gray, detection)
            else:
                item = self._next_message(last_start)  # (msg, received_at)
            if item is None:
                return
            last_start = self.stats.busy_since = time.monotonic()
            try:
                self._process(*item)
            except Exception as error:  # the node never dies on input
                self.stats.failed += 1
                self.get_logger().error(
                    f"frame processing failed ({self.stats.failed} so far): {error!r}",
                    throttle_duration_sec=2.0,
                )
            finally:
                self.stats.busy_since = None

    def _apply_requests(self) -> None:
        """Settings changed and resets requested since the last frame take effect now."""
        if self._pending_config is not None:
            config, self._pending_config = self._pending_config, None
            if self.matcher.set_config(config):
                self.stats.resets += 1
                self.get_logger().warning(
                    f"detection settings changed: matcher reset [{self.stats.resets} resets so far]"
                )
        if self._reset_requested:
            self.stats.resets += int(self.matcher.has_previous)
            self.matcher.reset(self._reset_requested)
            self.get_logger().info(
                f"matcher reset ({self._reset_requested}) [{self.stats.resets} resets so far]"
            )
            self._reset_requested = None

    def _book_dropped(self, before_ns: int) -> None:
        """Book the frames dropped before the stamp ``before_ns`` (in time order) with the
        matcher; those after it (dropped while this frame waited) wait for the next one.
        """
        with self._dropped_lock:
            earlier = sorted(s for s in self._dropped_stamps if s < before_ns)
            self._dropped_stamps = [s for s in self._dropped_stamps if s >= before_ns]
        for stamp in earlier:
            self.matcher.skip(stamp)

    def _process(self, msg, received_at: float, gray=None, detection=None) -> None:
        self._apply_requests()
        self._book_dropped(stamp_ns(msg))
        self.get_logger().debug(
            f"processing a frame received {time.monotonic() - received_at:.3f} s ago"
        )
        budget = self.get_parameter("time_budget").value
        started = time.perf_counter()
        had_previous = self.matcher.has_previous
        camera = self.sensors.camera_for(msg)
        try:
            pair = self.pipeline.process(
                msg,
                deadline=started + budget if budget > 0 else None,
                cancel=self._stopping.is_set,
                camera=camera,
                gray=gray,
                detection=detection,
                rotation=self.sensors.gyro_rotation(msg, camera, self.matcher.previous_stamp_ns),
            )
        except ValueError as error:
            self._reject(msg, error)
            return
        except OverBudget as over:
            self.stats.processed += 1
            self.stats.over_budget += 1
            self.get_logger().warning(
                hints.skipped_over_budget(
                    time.perf_counter() - started, budget, over.stage, self.stats.over_budget
                ),
                throttle_duration_sec=2.0,
            )
            return
        if pair is not None and pair.result.dac.stop_reason == "cancelled":
            self.get_logger().info(
                f"shutting down: frame {pair.result.sequence2} left unfinished, not published"
            )
            return
        self.stats.processed += 1
        self._log_first_frame(msg)
        if pair is None:
            if had_previous:
                self._log_reset()
            return
        result = pair.result
        # Statistics and warnings first: whoever sees the messages sees them counted.
        self.stats.add_pair(result, 1e3 * (time.monotonic() - received_at))
        if result.dac.stop_reason == "deadline":
            self.stats.over_budget += 1
            self.get_logger().warning(
                hints.cut_over_budget(
                    result, time.perf_counter() - started, budget, self.stats.over_budget
                ),
                throttle_duration_sec=2.0,
            )
        self.outputs.publish(pair, self.pipeline, msg.header.frame_id, self.stats.latency_ms[-1])

    def _reject(self, msg, error: ValueError) -> None:
        self.stats.rejected += 1
        self.get_logger().warning(
            hints.rejected(msg, error, self.input_topic, self._compressed, self.stats.rejected),
            throttle_duration_sec=2.0,
        )

    def _log_first_frame(self, msg) -> None:
        if not self._first_frame_logged:
            self._first_frame_logged = True
            self.get_logger().info(hints.first_image(msg, self.input_topic, self._compressed))

    def _log_reset(self) -> None:
        self.stats.resets += 1
        in_a_row = self.matcher.resets_in_a_row
        text = hints.reset(self.matcher.last_reset_reason, in_a_row, self.stats.resets)
        if in_a_row >= 3:  # two call sites: rclpy throttles each on its own
            self.get_logger().warning(text, throttle_duration_sec=5.0)
        else:
            self.get_logger().warning(text, throttle_duration_sec=2.0)

    def stop(self, summary: bool = True) -> None:
        """End the worker threads and the worker process (whatever state the node is in), then
        log the summary, unless ``summary`` is False (a start-up that failed has nothing to
        sum up).
        """
        if self.active:
            self._deactivate()
        if self.frames is None:
            return
        if summary:
            self.get_logger().info("summary: " + self.summary())
        self._cleanup()

    def summary(self) -> str:
        """The counters and medians since configuring (the shutdown line)."""
        ahead = ""
        if self.threads > 1:
            ahead = (
                f"; detections ahead: {self.matcher.detections_used} used "
                f"({self.matcher.rescues_used} with the track rescue), "
                f"{self.matcher.detections_redone} redone"
            )
        return self.stats.summary() + ahead
