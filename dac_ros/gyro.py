"""Gyro-aided prediction: the rotation between two frames from an IMU's angular velocity, and
the image motion it causes.

A reading beyond the paper (as the motion prior of :mod:`dac_ros.prior`), after the feature
trackers that use a gyro (msckf_vio's image processor, Kimera-VIO, SVO): the camera's rotation
between the frames' stamps is integrated from the gyro, and a rotation alone moves every
image point by the homography

    H = K R^T K^-1,   R = R_ci R_imu R_ci^T

where ``R_imu`` is the IMU's orientation at the second stamp relative to the first (body
rates integrated: ``R(t + dt) = R(t) exp([w dt]x)``), ``R_ci`` the rotation from the IMU's axes
to the camera's optical axes (x right, y down, z forward), and K the camera's intrinsics.
With lens distortion the points are undistorted, rotated and distorted again
(:func:`rotation_homography` fits the homography to that on a grid, so the prior stays one
homography, as :func:`~dac_ros.attributes.attributes_seen_from` takes it).

:class:`GyroBuffer` keeps the samples and says, for a pair of stamps, the rotation or why
there is none (no sample yet past the second frame, a gap, samples out of order): a pair never
gets a prediction from a stale rate.
"""

from __future__ import annotations

import bisect
import threading
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from .camera import CameraModel

__all__ = [
    "MAX_CLOCK_DISTANCE",
    "MAX_RATE",
    "GyroBuffer",
    "GyroConfig",
    "RotationEstimate",
    "rotation_from_rates",
    "rotation_homography",
    "skew_exp",
]


@dataclass(frozen=True)
class GyroConfig:
    """How gyro samples become a rotation.

    Attributes
    ----------
    time_offset : float
        s added to the IMU's stamps to give camera time (``t_camera = t_imu + time_offset``).
    camera_from_imu : (x, y, z, w)
        The rotation from the IMU's axes to the camera's optical axes, a unit quaternion
        (identity: the IMU reports in the camera's optical frame).
    max_gap : float
        The longest gap between two samples that is integrated across, s.
    uncertainty : float
        px: how far the rotation's prediction is taken to be off at first (no translation is
        known from the gyro); later pairs use the prediction errors measured, as the stream
        prior does.
    """

    time_offset: float = 0.0
    camera_from_imu: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)
    max_gap: float = 0.05
    uncertainty: float = 10.0

    def __post_init__(self) -> None:
        q = np.asarray(self.camera_from_imu, np.float64)
        if q.shape != (4,) or not np.all(np.isfinite(q)) or abs(np.linalg.norm(q) - 1) > 1e-3:
            raise ValueError(
                f"camera_from_imu must be a unit quaternion (x, y, z, w), got "
                f"{list(self.camera_from_imu)}"
            )
        if not self.max_gap > 0 or not self.uncertainty > 0:
            raise ValueError("max_gap and uncertainty must be > 0")
        if not np.isfinite(self.time_offset) or abs(self.time_offset) > 1.0:
            raise ValueError(f"time_offset must lie within +-1 s, got {self.time_offset!r}")

    @property
    def rotation(self) -> np.ndarray:
        """``R_ci`` (3, 3) from :attr:`camera_from_imu`."""
        x, y, z, w = np.asarray(self.camera_from_imu, np.float64) / np.linalg.norm(
            self.camera_from_imu
        )
        return np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
            ]
        )


def skew_exp(rotation_vector: np.ndarray) -> np.ndarray:
    """``exp([v]x)`` (3, 3): the rotation by ``|v|`` rad about ``v`` (Rodrigues)."""
    return cv2.Rodrigues(np.asarray(rotation_vector, np.float64).reshape(3, 1))[0]


def rotation_from_rates(times: np.ndarray, rates: np.ndarray, t0: float, t1: float) -> np.ndarray:
    """The orientation at ``t1`` relative to ``t0`` from body rates.

    Parameters
    ----------
    times : (M,) float
        Sample times, s, increasing, with ``times[0] <= t0 < t1 <= times[-1]``.
    rates : (M, 3) float
        Angular velocity in the body frame, rad/s.

    Returns
    -------
    (3, 3) float
        ``R_01`` with ``R(t1) = R(t0) R_01``: the product of ``exp([w dt]x)`` over the
        pieces between consecutive sample times (and t0, t1), w the mean of the rates at a
        piece's ends, the rates interpolated linearly at t0 and t1.
    """
    inner = (times > t0) & (times < t1)
    knots = np.concatenate([[t0], times[inner], [t1]])
    values = np.column_stack([np.interp(knots, times, rates[:, k]) for k in range(3)])
    rotation = np.eye(3)
    for k in range(len(knots) - 1):
        mean = 0.5 * (values[k] + values[k + 1])
        rotation = rotation @ skew_exp(mean * (knots[k + 1] - knots[k]))
    return rotation


@dataclass(frozen=True)
class RotationEstimate:
    """The camera's rotation between two frames: ``rotation`` (3, 3), ``R`` of the module
    docstring (camera at the second stamp relative to the first, optical axes), and the
    ``samples`` it was integrated from.
    """

    rotation: np.ndarray
    samples: int


#: rad/s: the largest angular velocity taken from a gyro (about 11 500 deg/s; MEMS gyros
#: measure up to 2000-4000 deg/s). A larger one is a corrupt sample, not a motion.
MAX_RATE = 200.0
#: s: how far a sample's stamp may lie from the camera's clock (the latest frame's stamp).
MAX_CLOCK_DISTANCE = 30.0


class GyroBuffer:
    """Gyro samples by time, thread-safe (the IMU callback adds, the worker reads).

    :meth:`add` takes a sample and returns None, or why it refused it (out of order, not
    finite, faster than :data:`MAX_RATE`, stamped more than :data:`MAX_CLOCK_DISTANCE` from
    the camera's clock); :meth:`rotation_between` gives a :class:`RotationEstimate` or the
    reason there is none. Samples older than ``keep`` s before the newest are dropped. A
    sample more than ``keep`` s before the newest is a jump of the IMU's clock (a bag played
    again, a sensor restarted, or one wrong stamp taken before any frame): the buffer starts
    again from it (counted in ``jumps``), so a single wrong stamp never refuses what follows.
    """

    def __init__(self, config: GyroConfig | None = None, keep: float = 5.0):
        self.config = config or GyroConfig()
        self.keep = keep
        self.jumps = 0  # restarts on a clock jump back
        self._times: list[float] = []  # camera time, s
        self._rates: list[tuple[float, float, float]] = []
        self._lock = threading.Lock()

    def __len__(self) -> int:
        return len(self._times)

    def add(
        self, stamp_ns: int, rate: Sequence[float], camera_clock_ns: int | None = None
    ) -> str | None:
        """Add one sample: its stamp (IMU clock, ns) and angular velocity (3,) rad/s;
        ``camera_clock_ns``, the latest frame's stamp, if one is known.
        """
        values = tuple(float(v) for v in rate)
        if len(values) != 3 or not all(np.isfinite(values)):
            return f"angular velocity {values} is not 3 finite numbers"
        if max(map(abs, values)) > MAX_RATE:
            return f"angular velocity {values} is beyond {MAX_RATE:g} rad/s"
        t = stamp_ns / 1e9 + self.config.time_offset
        if camera_clock_ns is not None and abs(t - camera_clock_ns / 1e9) > MAX_CLOCK_DISTANCE:
            return (
                f"sample at {stamp_ns / 1e9:.6f} s is {t - camera_clock_ns / 1e9:+.1f} s from "
                f"the camera's clock (more than {MAX_CLOCK_DISTANCE:g} s)"
            )
        with self._lock:
            if self._times and t < self._times[-1] - self.keep:
                self._times.clear()
                self._rates.clear()
                self.jumps += 1
            if self._times and t <= self._times[-1]:
                return (
                    f"sample at {stamp_ns / 1e9:.6f} s is not after the previous one "
                    f"({self._times[-1] - self.config.time_offset:.6f} s)"
                )
            self._times.append(t)
            self._rates.append(values)
            cut = bisect.bisect_left(self._times, t - self.keep)
            if cut > 0:
                del self._times[:cut], self._rates[:cut]
        return None

    def rotation_between(
        self, stamp1_ns: int, stamp2_ns: int
    ) -> tuple[RotationEstimate | None, str]:
        """The camera's rotation from frame stamp 1 to frame stamp 2 (camera clock, ns), or
        (None, why): no sample at or before the first stamp, none yet at or after the
        second, or a gap longer than ``max_gap`` between them.
        """
        t0, t1 = stamp1_ns / 1e9, stamp2_ns / 1e9
        if not t1 > t0:
            return None, "the frames' stamps do not increase"
        with self._lock:
            first = bisect.bisect_right(self._times, t0) - 1
            last = bisect.bisect_left(self._times, t1)
            if first < 0:
                return None, "no IMU sample at or before the previous frame"
            if last >= len(self._times):
                return None, "no IMU sample yet at or after the frame"
            times = np.array(self._times[first : last + 1])
            rates = np.array(self._rates[first : last + 1])
        gaps = np.diff(times)
        if gaps.size and gaps.max() > self.config.max_gap:
            return None, (
                f"a gap of {1e3 * gaps.max():.0f} ms in the IMU samples "
                f"(imu.max_gap {1e3 * self.config.max_gap:.0f} ms)"
            )
        imu = rotation_from_rates(times, rates, t0, t1)
        r_ci = self.config.rotation
        rotation = r_ci @ imu @ r_ci.T
        if not np.all(np.isfinite(rotation)):
            return None, "the rotation integrated from the IMU samples is not finite"
        return RotationEstimate(rotation, len(times)), ""


def rotation_homography(
    camera: CameraModel, rotation: np.ndarray, image_size: tuple[int, int]
) -> tuple[np.ndarray, float]:
    """The image motion of a pure rotation: (H (3, 3), fit residual px).

    Without distortion ``H = K R^T K^-1`` exactly (residual 0). With distortion a 9 x 7 grid
    over the ``image_size`` (width, height) frame is undistorted, rotated, distorted again
    (``cv2.projectPoints``, or the fisheye model's) and H fitted to it by least squares; the
    residual is the largest grid error.
    """
    k = np.asarray(camera.k, np.float64)
    h_exact = k @ rotation.T @ np.linalg.inv(k)
    if not camera.d.size or not np.any(camera.d):
        return h_exact / h_exact[2, 2], 0.0
    width, height = image_size
    grid = np.stack(
        np.meshgrid(np.linspace(0, width - 1, 9), np.linspace(0, height - 1, 7)), -1
    ).reshape(-1, 2)
    rays = np.column_stack([camera.normalise(grid), np.ones(len(grid))]) @ rotation
    ahead = rays[:, 2] > 1e-6
    rvec = tvec = np.zeros(3)
    if camera.model == "equidistant":
        projected = cv2.fisheye.projectPoints(
            rays[ahead].reshape(-1, 1, 3), rvec, tvec, k, camera.d.reshape(4, 1)
        )[0]
    else:
        projected = cv2.projectPoints(rays[ahead], rvec, tvec, k, camera.d)[0]
    projected = projected.reshape(-1, 2)
    if ahead.sum() < 8:
        return h_exact / h_exact[2, 2], float("inf")
    homography, _ = cv2.findHomography(grid[ahead], projected, 0)
    if homography is None:
        return h_exact / h_exact[2, 2], float("inf")
    mapped = cv2.perspectiveTransform(grid[ahead][None], homography)[0]
    return homography, float(np.linalg.norm(mapped - projected, axis=1).max())
