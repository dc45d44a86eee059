"""What a stream of pairs remembers of its motion, to predict the next pair's (the stream and
gyro priors of :mod:`dac_ros.prior`).

:class:`MotionMemory` belongs to one :class:`~dac_ros.pipeline.FrameMatcher` and is used from
its :meth:`~dac_ros.pipeline.FrameMatcher.process` only (one thread).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterator

import numpy as np

from .prior import MotionFit, MotionPrior, PriorConfig, prediction_errors

#: The stream prior's uncertainty: this many times the largest prediction error (90th
#: percentile over a pair's inliers, px) of the last PREDICTION_WINDOW pairs, plus
#: PREDICTION_MARGIN px: a camera that changes speed widens the next pair's search.
PREDICTION_GROWTH = 1.5
PREDICTION_WINDOW = 3
PREDICTION_MARGIN = 2.0


class MotionMemory:
    """The previous pair's motion (a homography, per its frame interval), how far the recent
    predictions were from the motions found, and the gyro's share of the last motion.
    """

    def __init__(self) -> None:
        self.motion: MotionFit | None = None  # the previous pair's, per its interval ...
        self.motion_interval: float | None = None  # ... of this many s (None: unknown)
        self.last_support = 0  # inliers of the previous pair's motion (0: none)
        self._prediction_errors: deque[float] = deque(maxlen=PREDICTION_WINDOW)
        self._gyro_errors: deque[float] = deque(maxlen=PREDICTION_WINDOW)  # the gyro prior's
        self._gyro_motion: np.ndarray | None = None  # the previous pair's gyro homography

    def clear(self) -> None:
        """Forget everything (a reset, or a pair without a motion)."""
        self.motion = self.motion_interval = self._gyro_motion = None
        self._prediction_errors.clear()
        self._gyro_errors.clear()
        self.last_support = 0

    def stream_prior(
        self, settings: PriorConfig, stamp1_ns: int | None, stamp2_ns: int | None
    ) -> MotionPrior | None:
        """The previous pair's motion as the prior of the pair (stamps in ns): its
        homography once per interval of the previous pair that the new one spans (frames the
        caller skipped make it span more; more than 4, or a shorter one, give no prior), with
        the uncertainty of :data:`PREDICTION_GROWTH`.
        """
        if settings.mode != "stream" or self.motion is None:
            return None
        steps = 1
        if self.motion_interval and stamp1_ns is not None and stamp2_ns is not None:
            steps = round((stamp2_ns - stamp1_ns) / 1e9 / self.motion_interval)
            if not 1 <= steps <= 4:
                return None
        homography = np.linalg.matrix_power(self.motion.homography, steps)
        uncertainty = steps * (
            PREDICTION_GROWTH * max(self._prediction_errors, default=0.0) + PREDICTION_MARGIN
        )
        return MotionPrior(homography / homography[2, 2], uncertainty, "stream")

    def gyro_prior(
        self,
        settings: PriorConfig,
        gyro_homography: np.ndarray | None,
        stamp1_ns: int | None,
        stamp2_ns: int | None,
    ) -> MotionPrior | None:
        """The gyro's prediction G of the pair, combined with the rest of the previous
        pair's motion: ``H = M G`` with ``M = H_prev G_prev^-1`` (what the rotation did not
        explain last time: translation, mostly), or ``G`` alone when the previous pair had
        no gyro or no motion. Uncertainty: ``prior.gyro_uncertainty``, or less once the gyro
        prior's own errors are measured (as the stream prior's).
        """
        if gyro_homography is None or settings.mode == "cold":
            return None
        gyro = np.asarray(gyro_homography, np.float64)
        if gyro.shape != (3, 3) or not np.all(np.isfinite(gyro)) or gyro[2, 2] == 0:
            raise ValueError(f"gyro_homography must be a finite 3x3 matrix, got {gyro!r}")
        homography = gyro / gyro[2, 2]
        stream = self.stream_prior(settings, stamp1_ns, stamp2_ns)
        if stream is not None and self.motion is not None and self._gyro_motion is not None:
            residual = self.motion.homography @ np.linalg.inv(self._gyro_motion)
            homography = residual @ homography
            homography /= homography[2, 2]
        uncertainty = settings.gyro_uncertainty
        if self._gyro_errors:  # capped: a gyro that predicts worse is wrong, not uncertain
            uncertainty = min(
                uncertainty, PREDICTION_GROWTH * max(self._gyro_errors) + PREDICTION_MARGIN
            )
        return MotionPrior(homography, uncertainty, "gyro")

    def prior_sources(
        self,
        settings: PriorConfig,
        stamp1_ns: int | None,
        stamp2_ns: int | None,
        gyro_homography: np.ndarray | None = None,
    ) -> Iterator[MotionPrior | str | None]:
        """The priors to try in order: the gyro's, the stream's, "coarse" (make it when its
        turn comes), None (a cold start).
        """
        gyro = self.gyro_prior(settings, gyro_homography, stamp1_ns, stamp2_ns)
        if gyro is not None:
            yield gyro
        stream = self.stream_prior(settings, stamp1_ns, stamp2_ns)
        if stream is not None:
            yield stream
        if settings.mode in ("stream", "coarse"):
            yield "coarse"
        yield None

    def keep(
        self,
        settings: PriorConfig,
        fit: MotionFit | None,
        prediction: MotionPrior | None,
        p1: np.ndarray,
        p2: np.ndarray,
        stamp1_ns: int | None,
        stamp2_ns: int | None,
    ) -> None:
        """Remember the pair's motion for the next pair, and how far ``prediction`` (the
        stream prior if there was one, else the prior used) was from it at the inliers
        (``p1``, ``p2``: the matched positions, (M, 2) px).
        """
        if fit is None or settings.mode != "stream":
            self.motion = self.motion_interval = None
            self._prediction_errors.clear()
            self.last_support = 0
            return
        self.last_support = fit.support
        if prediction is not None:
            errors = prediction_errors(prediction.homography, p1[fit.inliers], p2[fit.inliers])
            self._prediction_errors.append(float(np.percentile(errors, 90)))
        else:
            self._prediction_errors.append(fit.residual)
        self.motion = fit
        self.motion_interval = None
        if stamp1_ns is not None and stamp2_ns is not None and stamp2_ns > stamp1_ns:
            self.motion_interval = (stamp2_ns - stamp1_ns) / 1e9

    def keep_gyro(
        self,
        gyro: MotionPrior | None,
        fit: MotionFit | None,
        accepted: bool,
        gyro_homography: np.ndarray | None,
        p1: np.ndarray,
        p2: np.ndarray,
    ) -> None:
        """After :meth:`keep`: how far the gyro prior was from the motion found, and the
        pair's gyro homography as the base of the next gyro prior's residual motion, only
        when the gyro prior was ``accepted`` (a rejected gyro is not trusted to split it).
        """
        if gyro is not None and fit is not None:
            errors = prediction_errors(gyro.homography, p1[fit.inliers], p2[fit.inliers])
            self._gyro_errors.append(float(np.percentile(errors, 90)))
        self._gyro_motion = (
            np.asarray(gyro_homography, np.float64)
            if accepted and self.motion is not None
            else None
        )
