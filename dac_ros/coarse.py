"""The coarse pass: a motion prior for two frames that nothing else relates (the first pair
after a reset, a prior that failed), from DAC on both frames downscaled.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import cv2
import numpy as np

from .attributes import attributes_seen_from, compute_attributes, normalise_pair
from .config import PipelineConfig
from .dac import match
from .prior import (
    MotionPrior,
    fit_motion,
    scaled_homography,
)

#: The coarse pass needs frames of at least this many px on their shorter side.
COARSE_MIN_SIDE = 64


#: The coarse pass tries these camera rotations (deg) in turn until one gives a motion: the
#: patches tolerate about 10 degrees, so these cover +-37.
COARSE_ROTATIONS = (0.0, 15.0, -15.0, 30.0, -30.0)


def coarse_frame(gray: np.ndarray, prior) -> np.ndarray | None:
    """The frame downscaled for the coarse pass (None without priors: ``prior.mode`` cold)."""
    if prior.mode == "cold":
        return None
    return downscaled(gray, coarse_factor(gray.shape, prior.coarse_level))


def coarse_factor(shape: tuple[int, int], level: int) -> int:
    """2 ** level, lowered until the downscaled frame keeps COARSE_MIN_SIDE px (at least 1)."""
    factor = 2 ** int(level)
    while factor > 1 and min(shape) // factor < COARSE_MIN_SIDE:
        factor //= 2
    return factor


def downscaled(gray: np.ndarray, factor: int) -> np.ndarray:
    """``gray`` cut to a multiple of ``factor`` px and averaged over factor x factor blocks."""
    if factor == 1:
        return gray.copy()
    h, w = (gray.shape[0] // factor), (gray.shape[1] // factor)
    return cv2.resize(gray[: h * factor, : w * factor], (w, h), interpolation=cv2.INTER_AREA)


def coordinate_weight_per_px(config: PipelineConfig) -> float:
    """Attribute units per px of motion in the x, y columns (0 without them)."""
    attributes = config.attributes
    if "x" not in attributes.names:
        return 0.0
    return attributes.weights.get("x", attributes.coordinate_weight) / attributes.coordinate_scale


def coarse_motion(
    coarse1: np.ndarray,
    coarse2: np.ndarray,
    factor: int,
    config: PipelineConfig,
    *,
    deadline: float | None = None,
    cancel: Callable[[], bool] | None = None,
) -> MotionPrior | None:
    """The coarse pass: a motion prior for two unrelated frames from DAC on their versions
    downscaled by f = ``factor`` (:func:`downscaled`).

    SUSAN (``prior.coarse_features`` features, one threshold for both frames, spacing and
    smoothing divided by f), the pipeline's attributes and DAC's cold start with rho divided
    by f; a homography fitted to its matches (inliers within ``fit_threshold / f`` coarse px,
    at least 1) is scaled to the full frames (:func:`~dac_ros.prior.scaled_homography`), its
    uncertainty ``f * (residual + 1)`` px. When the fit fails the prior's check, frame 2 is
    described as turned about its centre by each angle of :data:`COARSE_ROTATIONS` in turn
    (:func:`~dac_ros.attributes.attributes_seen_from`) and matched again; None when no angle
    gives a motion.
    """
    settings = config.prior
    detector = replace(
        config.susan,
        max_features=settings.coarse_features,
        presmooth=config.susan.presmooth / factor,
        min_distance=config.susan.min_distance / factor,
        cell_size=config.susan.cell_size / factor,
    )
    threshold = None
    if detector.auto_threshold > 0:
        threshold = 0.5 * (detector.threshold_for(coarse1) + detector.threshold_for(coarse2))
    f1 = detector.detect(coarse1, t=threshold, deadline=deadline)
    f2 = detector.detect(coarse2, t=threshold, deadline=deadline)
    a1 = compute_attributes(coarse1, f1, config.attributes, deadline=deadline)
    a2 = compute_attributes(coarse2, f2, config.attributes, deadline=deadline)
    rho0, rho1 = config.dac.rho
    coarse_dac = replace(config.dac, rho=(max(rho0 / factor, 1.0), max(rho1 / factor, 1.0)))
    centre = (np.array(coarse2.shape[::-1], np.float64) - 1) / 2
    for angle in COARSE_ROTATIONS:
        seen2 = a2
        if angle:
            seen2 = attributes_seen_from(
                coarse2,
                f2,
                a2,
                _rotation_about(centre, angle),
                config.attributes,
                deadline=deadline,
            )
        z1, z2, _ = normalise_pair(a1, seen2, config.attributes, deadline=deadline)
        result = match(f1.xy, z1, f2.xy, z2, config=coarse_dac, deadline=deadline, cancel=cancel)
        i, j = result.matches[:, 0], result.matches[:, 1]
        fit = fit_motion(
            f1.xy[i],
            f2.xy[j],
            threshold=max(settings.fit_threshold / factor, 1.0),
            min_support=settings.min_support,
            min_inlier_ratio=settings.min_inlier_ratio,
            seed=config.dac.seed,
        )
        if fit is not None:
            return MotionPrior(
                scaled_homography(fit.homography, factor), factor * (fit.residual + 1.0), "coarse"
            )
        if result.stop_reason in ("deadline", "cancelled"):
            break
    return None


def _rotation_about(centre: np.ndarray, degrees: float) -> np.ndarray:
    """(3, 3): a rotation by ``degrees`` about ``centre`` (x, y px), as cv2 draws them."""
    return np.vstack(
        [
            cv2.getRotationMatrix2D((float(centre[0]), float(centre[1])), degrees, 1.0),
            [0.0, 0.0, 1.0],
        ]
    )
