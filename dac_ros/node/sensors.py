"""The node's camera_info and IMU inputs: the intrinsics of each frame and the camera's
rotation between frames from the gyro.

:class:`SensorInputs` is fed from the executor's callbacks (:meth:`~SensorInputs.on_camera_info`,
:meth:`~SensorInputs.on_imu`) and read from the worker thread (:meth:`~SensorInputs.camera_for`,
:meth:`~SensorInputs.gyro_rotation`): the camera cache is a dict replaced entry by entry (each
step atomic under the GIL) and :class:`~dac_ros.gyro.GyroBuffer` locks its own samples.
"""

from __future__ import annotations

from ..camera import CameraModel
from ..gyro import GyroBuffer, GyroConfig

#: camera_info messages kept for matching by stamp.
CAMERA_CACHE = 30


def gyro_config_from(value) -> GyroConfig | None:
    """The gyro's settings from the ``imu.*`` parameters (``value(name)`` reads one), or None
    with ``imu.enabled`` false; ValueError names a bad one.
    """
    if not value("imu.enabled"):
        return None
    x, y, z, w = (float(value(f"imu.camera_from_imu.{axis}")) for axis in "xyzw")
    try:
        return GyroConfig(
            time_offset=value("imu.time_offset"),
            max_gap=value("imu.max_gap"),
            camera_from_imu=(x, y, z, w),
        )
    except ValueError as error:
        raise ValueError(f"imu: {error}") from None


def stamp_ns(msg) -> int:
    """A message's header stamp in integer nanoseconds."""
    return msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec


class SensorInputs:
    """camera_info by stamp (the last :data:`CAMERA_CACHE`) and, with a ``gyro`` config, the
    gyro's samples; ``counts`` (a dict of the node's statistics) gets "used", "fallbacks"
    and "refused" for the gyro. Warnings go to ``logger``, throttled.
    """

    def __init__(
        self,
        logger,
        camera_info_topic: str,
        gyro: GyroConfig | None = None,
        imu_topic: str | None = None,
        counts: dict | None = None,
    ):
        self._logger = logger
        self.camera_info_topic, self.imu_topic = camera_info_topic, imu_topic
        self._cameras: dict[int, CameraModel] = {}  # by stamp (ns)
        self.latest_camera: CameraModel | None = None
        self.camera_infos_refused = 0  # camera_info messages that failed validation
        self.gyro_buffer = GyroBuffer(gyro) if gyro is not None else None
        self._camera_clock_ns: int | None = None  # the latest frame's stamp
        self.counts = counts if counts is not None else {}
        if self.gyro_buffer is not None:
            self.counts.update(used=0, fallbacks=0, refused=0)

    def on_camera_info(self, msg) -> None:
        """Keep a valid camera_info by its stamp; refuse (counted, said) an invalid one."""
        try:
            camera = CameraModel.from_camera_info(msg)
        except ValueError as error:
            self.camera_infos_refused += 1
            kept = (
                "the last valid one stays in use"
                if self.latest_camera is not None
                else "no normalised coordinates until a valid one arrives"
            )
            self._logger.warning(
                f"ignoring camera_info on {self.camera_info_topic}: "
                f"{error}; {kept} [{self.camera_infos_refused} so far]",
                throttle_duration_sec=10.0,
            )
            return
        self._cameras[stamp_ns(msg)] = self.latest_camera = camera
        while len(self._cameras) > CAMERA_CACHE:
            self._cameras.pop(next(iter(self._cameras)))

    def on_imu(self, msg) -> None:
        """Keep the gyro sample (angular velocity, rad/s, at the message's stamp)."""
        if self.gyro_buffer is None:
            return
        rate = msg.angular_velocity
        jumps = self.gyro_buffer.jumps
        why = self.gyro_buffer.add(
            stamp_ns(msg), (rate.x, rate.y, rate.z), camera_clock_ns=self._camera_clock_ns
        )
        if self.gyro_buffer.jumps != jumps:
            self._logger.warning(
                f"the IMU clock on {self.imu_topic} jumped back to {stamp_ns(msg) / 1e9:.6f} s: "
                "the gyro's earlier samples are dropped and it starts again from this one",
                throttle_duration_sec=5.0,
            )
        if why is not None:
            self.counts["refused"] += 1
            self._logger.warning(
                f"ignoring an IMU sample on {self.imu_topic}: {why} "
                f"[{self.counts['refused']} so far]",
                throttle_duration_sec=5.0,
            )

    def camera_for(self, msg) -> CameraModel | None:
        """The camera_info of the image's stamp, else the latest one (fixed intrinsics)."""
        return self._cameras.get(stamp_ns(msg), self.latest_camera)

    def gyro_rotation(self, msg, camera: CameraModel | None, previous_stamp_ns: int | None):
        """The camera's rotation (3, 3) from the frame at ``previous_stamp_ns`` to ``msg``'s,
        from the gyro, or None (counted and said, throttled): no previous frame, no
        camera_info, or no whole IMU record of the interval
        (:meth:`~dac_ros.gyro.GyroBuffer.rotation_between`), so never a stale rate.
        """
        if self.gyro_buffer is None:
            return None
        self._camera_clock_ns = stamp_ns(msg)
        if previous_stamp_ns is None:
            return None
        why = None
        if camera is None:
            why = (
                f"no camera_info on {self.camera_info_topic}, so the IMU is not used "
                "(its rotation needs the intrinsics)"
            )
        else:
            estimate, why = self.gyro_buffer.rotation_between(previous_stamp_ns, stamp_ns(msg))
            if estimate is not None:
                self.counts["used"] += 1
                return estimate.rotation
        self.counts["fallbacks"] += 1
        self._logger.warning(
            f"a pair without the gyro: {why} [{self.counts['fallbacks']} so far]",
            throttle_duration_sec=5.0,
        )
        return None
