"""The coarse pass: a motion prior for two frames that nothing else relates (the first pair
after a reset, a prior that failed), from DAC on both frames downscaled.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import replace
from typing import Any

import cv2
import numpy as np

from .attributes import compute_attributes, normalise_pair, oriented_patches, patch_source
from .config import PipelineConfig
from .dac import match
from .prior import (
    MotionPrior,
    PriorConfig,
    fit_motion,
    scaled_homography,
)
from .susan import SusanFeatures

#: The coarse pass needs frames of at least this many px on their shorter side.
COARSE_MIN_SIDE = 64


#: The search's DAC: no coordinates in its vectors, so nothing for the neighbourhood to carry
#: (rho 1 px: each input moves its winner alone), and one epoch (a second one adds no
#: matches that the homography fit needs).
SEARCH_RHO = 1.0
SEARCH_EPOCHS = 1
#: Frame 2 is described at these scales in turn (its patches read that much wider), until
#: one gives a motion: the patches tolerate a zoom of about 15 %, so these cover 0.7-1.45.
SEARCH_SCALES = (1.0, 1.25, 0.8)
#: The search's homography must explain at least this share of its matches, besides the
#: ``prior.min_support`` inliers any fit needs (DAC with the prior it gives is checked as any
#: pair's, :func:`dac_ros.pair_matching.match_pair`). On a periodic texture the search,
#: without coordinates, confuses the repeats: on ``bench/wide.py``'s brick pairs 18-25 % of
#: its matches were right, and 0.25 left every step beyond 100 px / 12 deg without a motion.
SEARCH_MIN_INLIER_RATIO = 0.15


def coarse_frame(gray: np.ndarray, prior: PriorConfig) -> np.ndarray | None:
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
    """The coarse pass: a motion prior for two unrelated frames, whatever their turn and
    shift, from DAC on their versions downscaled by f = ``factor`` (:func:`downscaled`).

    SUSAN (``prior.coarse_features`` features, one threshold for both frames, smoothing
    divided by f, no spacing and no fill: corners found at a lowered threshold are the weak
    ones of repeated texture, which the search confuses) finds the features, and DAC matches
    them described in turn:

    1. as the pipeline describes them (its attributes, coordinates included; rho divided by
       f): a small motion, and the coordinates tell repeated texture apart;
    2. by the patch alone, sampled in each feature's own direction
       (:func:`~dac_ros.attributes.oriented_patches`), so that neither a turn nor a shift
       of the camera changes the vector; frame 2's at each scale of :data:`SEARCH_SCALES`
       in turn (a zoom). Without coordinates the neighbourhood has nothing to carry: rho
       :data:`SEARCH_RHO`, :data:`SEARCH_EPOCHS` epoch.

    The first description whose matches a homography fits (inliers within
    ``fit_threshold / f`` coarse px, at least 1; at least ``min_support`` of them and
    ``min_inlier_ratio`` of the matches, :data:`SEARCH_MIN_INLIER_RATIO` in 2) gives the
    prior: that homography scaled to the full frames
    (:func:`~dac_ros.prior.scaled_homography`), its uncertainty ``f * (residual + 1)`` px.
    None when none does.
    """
    settings = config.prior
    detector = config.detector.coarse(factor, settings.coarse_features)
    threshold = None
    if detector.adapts_threshold:
        threshold = 0.5 * (detector.threshold_for(coarse1) + detector.threshold_for(coarse2))
    f1 = detector.detect(coarse1, t=threshold, deadline=deadline)
    f2 = detector.detect(coarse2, t=threshold, deadline=deadline)
    for (attributes, dac, min_inlier_ratio), (a1, a2) in _descriptions(
        coarse1, coarse2, f1, f2, factor, config, deadline
    ):
        z1, z2, _ = normalise_pair(a1, a2, attributes, deadline=deadline)
        result = match(f1.xy, z1, f2.xy, z2, config=dac, deadline=deadline, cancel=cancel)
        i, j = result.matches[:, 0], result.matches[:, 1]
        fit = fit_motion(
            f1.xy[i],
            f2.xy[j],
            threshold=max(settings.fit_threshold / factor, 1.0),
            min_support=settings.min_support,
            min_inlier_ratio=min_inlier_ratio,
        )
        if fit is not None:
            return MotionPrior(
                scaled_homography(fit.homography, factor), factor * (fit.residual + 1.0), "coarse"
            )
        if result.stop_reason in ("deadline", "cancelled"):
            break
    return None


def _descriptions(
    coarse1: np.ndarray,
    coarse2: np.ndarray,
    f1: SusanFeatures,
    f2: SusanFeatures,
    factor: int,
    config: PipelineConfig,
    deadline: float | None,
) -> Iterator[tuple[tuple[Any, ...], tuple[np.ndarray, np.ndarray]]]:
    """:func:`coarse_motion`'s descriptions of the features ``f1``, ``f2`` of the coarse
    frames, in turn: ((attributes, DAC settings, min inlier ratio), (attributes of frame 1,
    of frame 2)), the pipeline's along the axes first, then the oriented patches at each of
    :data:`SEARCH_SCALES`.
    """
    settings = config.prior
    rho0, rho1 = config.dac.rho
    along_axes = (
        config.attributes,
        replace(config.dac, rho=(max(rho0 / factor, 1.0), max(rho1 / factor, 1.0))),
        settings.min_inlier_ratio,
    )
    oriented = (
        replace(config.attributes, names=("patch",), weights={}),
        replace(
            config.dac,
            rho=(SEARCH_RHO, SEARCH_RHO),
            max_epochs=SEARCH_EPOCHS,
            spatial_columns=None,
        ),
        SEARCH_MIN_INLIER_RATIO,
    )
    yield (
        along_axes,
        (
            compute_attributes(coarse1, f1, config.attributes, deadline=deadline),
            compute_attributes(coarse2, f2, config.attributes, deadline=deadline),
        ),
    )
    described = oriented[0]
    source2 = patch_source(coarse2, described)
    a1 = oriented_patches(coarse1, f1, described, deadline=deadline)
    for scale in SEARCH_SCALES:
        a2 = oriented_patches(
            coarse2, f2, described, deadline=deadline, source=source2, scale=scale
        )
        yield oriented, (a1, a2)


def searched_motion(
    gray1: np.ndarray,
    gray2: np.ndarray,
    config: PipelineConfig,
    *,
    deadline: float | None = None,
) -> tuple[bool, MotionPrior | None]:
    """Whether :func:`coarse_motion` ran between the two frames at ``prior.coarse_level``
    (not where they are too small for it, :data:`COARSE_MIN_SIDE`), and the prior it found
    (its homography: ``gray1`` px -> ``gray2`` px; None: none). The pair's DAC takes that
    prior instead of running the pass again (:func:`dac_ros.pair_matching.match_pair`).
    """
    factor = coarse_factor(gray1.shape, config.prior.coarse_level)
    if min(gray1.shape) // factor < COARSE_MIN_SIDE:
        return False, None
    prior = coarse_motion(
        downscaled(gray1, factor), downscaled(gray2, factor), factor, config, deadline=deadline
    )
    return True, prior
