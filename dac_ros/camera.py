"""Undistorted, normalised image coordinates from a camera model (``sensor_msgs/CameraInfo``
fields), for consumers that need rays rather than pixels (visual odometry, SfM).

No ROS here: :class:`CameraModel` holds the intrinsic matrix K, the distortion coefficients
D and the model's name as ``CameraInfo`` gives them (``k``, ``d``, ``distortion_model``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

__all__ = ["DISTORTION_LENGTHS", "MODELS", "CameraModel"]

#: ``CameraInfo.distortion_model`` names handled: OpenCV's radial-tangential model (k1, k2,
#: p1, p2[, k3, ...]) and the fisheye / equidistant model (k1..k4).
MODELS = ("plumb_bob", "rational_polynomial", "equidistant")
#: Distortion coefficient counts accepted per model (0: no distortion): plumb_bob k1, k2, p1,
#: p2, k3 (ROS; OpenCV also takes the first four), rational_polynomial k1, k2, p1, p2, k3, k4,
#: k5, k6, equidistant k1..k4.
DISTORTION_LENGTHS = {"plumb_bob": (0, 4, 5), "rational_polynomial": (0, 8), "equidistant": (0, 4)}


@dataclass(frozen=True)
class CameraModel:
    """A pinhole camera with distortion.

    Attributes
    ----------
    k : (3, 3) float
        Intrinsic matrix [[fx, 0, cx], [0, fy, cy], [0, 0, 1]], px.
    d : (n,) float
        Distortion coefficients in ``model``'s order (may be empty: no distortion).
    model : str
        One of :data:`MODELS`.
    """

    k: np.ndarray
    d: np.ndarray
    model: str

    @classmethod
    def from_camera_info(cls, msg: Any) -> CameraModel:
        """From a ``sensor_msgs/CameraInfo``-like object (``k``, ``d``, ``distortion_model``).

        Raises
        ------
        ValueError
            Unknown model; a K that is all zeros (an uncalibrated camera), not 3x3, not
            finite, or not of a pinhole camera's form ``[[fx, s, cx], [0, fy, cy], [0, 0,
            1]]`` with fx, fy > 0 (the skew s may be any number); distortion coefficients
            that are not finite or not as many as the model has (:data:`DISTORTION_LENGTHS`).
        """
        model = str(msg.distortion_model)
        if model not in MODELS:
            raise ValueError(f"distortion_model {model!r} is not one of {MODELS}")
        k = np.asarray(msg.k, np.float64).reshape(-1)
        if k.size != 9 or not k.any():
            raise ValueError(f"camera_info k must be 9 numbers, not all 0 (got {k.tolist()})")
        if not np.all(np.isfinite(k)):
            raise ValueError(f"camera_info k must be finite (got {k.tolist()})")
        if k[3] != 0 or k[6] != 0 or k[7] != 0 or k[8] != 1:
            raise ValueError(
                "camera_info k must be a pinhole matrix [fx, s, cx, 0, fy, cy, 0, 0, 1] "
                f"(got {k.tolist()})"
            )
        if not (k[0] > 0 and k[4] > 0):
            raise ValueError(
                f"camera_info k must have focal lengths fx = k[0] and fy = k[4] > 0 "
                f"(got fx {k[0]:g}, fy {k[4]:g})"
            )
        d = np.asarray(msg.d, np.float64).reshape(-1)
        lengths = DISTORTION_LENGTHS[model]
        if d.size not in lengths:
            counts = " or ".join(str(n) for n in lengths if n)
            raise ValueError(
                f"{model} needs {counts} distortion coefficients (or none), got {d.size}"
            )
        if not np.all(np.isfinite(d)):
            raise ValueError(f"camera_info d must be finite (got {d.tolist()})")
        return cls(k.reshape(3, 3), d, model)

    def normalise(self, xy: np.ndarray) -> np.ndarray:
        """Undistorted normalised coordinates of pixel positions.

        Parameters
        ----------
        xy : (N, 2) float
            Pixel positions (x = column, y = row) in the distorted image.

        Returns
        -------
        (N, 2) float64
            ``(X/Z, Y/Z)`` of each point's ray: ``K^-1 [u, v, 1]`` after removing the lens
            distortion (``cv2.undistortPoints``, or ``cv2.fisheye.undistortPoints`` for the
            equidistant model).
        """
        points = np.asarray(xy, np.float64).reshape(-1, 1, 2)
        if len(points) == 0:
            return np.zeros((0, 2))
        if self.model == "equidistant":
            d = self.d if self.d.size else np.zeros(4)
            out = cv2.fisheye.undistortPoints(points, self.k, d.reshape(4, 1))
        else:
            out = cv2.undistortPoints(points, self.k, self.d if self.d.size else None)
        return out.reshape(-1, 2)
