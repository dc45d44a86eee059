"""Predict, then match: DAC on a pair under the first motion prior that its own matches
confirm (the track rescue's alignment, the gyro's, the stream's, a refit of a rejected one,
the coarse pass, a cold start), the check of each match against its neighbours' motion,
and the optional geometric refinement of the result.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from dataclasses import replace

import cv2
import numpy as np

from .attributes import attributes_seen_from, normalise_pair
from .coarse import coarse_factor, coarse_motion, coordinate_weight_per_px
from .coherence import coherent
from .config import PipelineConfig
from .dac import DacResult, match
from .frames import Frame
from .motion_memory import PREDICTION_MARGIN, MotionMemory
from .parallax import agreeing, parallax_field
from .patches import half_asymmetry
from .prior import (
    MotionPrior,
    cold_dac_config,
    fit_motion,
    homography_jacobians,
    prediction_errors,
    warm_dac_config,
)
from .refine import HOMOGRAPHY_METHOD, geometric_inliers
from .tracks import Alignment

#: A prior is confirmed when the motion of its matches lies within this many times its
#: uncertainty of it (90th percentile at the inliers; with 1, twice as many stream priors were
#: re-matched on bench/node_speed.py's frames for the same matches).
PRIOR_TOLERANCE = 2.0
#: :func:`edge_checked`: a match between two detections may be this many times as asymmetric
#: as a placement of the track rescue.
DETECTED_ASYMMETRY_FACTOR = 2.0
#: A refit prior (the motion the matches of a rejected prior agree on) has an uncertainty of
#: this many times the fit's residual plus PREDICTION_MARGIN.
REFIT_GROWTH = 2.0


def match_pair(
    previous: Frame,
    current: Frame,
    gray: np.ndarray,
    stamp_ns: int | None,
    config: PipelineConfig,
    memory: MotionMemory,
    *,
    deadline: float | None = None,
    cancel: Callable[[], bool] | None = None,
    gyro_homography: np.ndarray | None = None,
    alignment: Alignment | None = None,
) -> tuple[DacResult, MotionPrior | None, int]:
    """DAC on the pair with the first prior that its own matches confirm.

    The priors, in order: the motion of the track rescue's ``alignment``
    (:func:`aligned_prior`, with ``prior.mode`` stream), the gyro's, the stream prior, the
    coarse pass, a cold start (always accepted). A prior is confirmed when enough matches
    agree with one homography (:func:`~dac_ros.prior.fit_motion`), at least
    ``min_support_kept`` times as many as in the previous pair, and that homography lies
    within :data:`PRIOR_TOLERANCE` times the prior's uncertainty of it (90th percentile at
    the inliers). A prior that is off by more, but whose matches still fit one motion, is
    replaced by that motion ("refit", once per pair) before the next source. Returns the
    result, the prior used and how many were rejected; keeps the fitted motion in
    ``memory`` for the next pair's prior.
    """
    settings = config.prior
    candidates = deque(memory.prior_sources(settings, previous.stamp_ns, stamp_ns, gyro_homography))
    aligned = aligned_prior(alignment) if settings.mode == "stream" else None
    if aligned is not None:
        candidates.appendleft(aligned)
    given = {c.source: c for c in candidates if isinstance(c, MotionPrior)}
    gyro, stream = given.get("gyro"), given.get("stream")
    rejected, refitted = 0, False
    while True:
        prior = candidates.popleft()
        if isinstance(prior, str):  # "coarse"
            prior = _coarse_prior(previous, current, gray, config, alignment, deadline, cancel)
            if prior is None:
                continue
        result = dac_on_pair(previous, current, gray, prior, config, deadline, cancel)
        i, j = result.matches[:, 0], result.matches[:, 1]
        p1, p2 = previous.xy[i], current.xy[j]
        fit = fit_motion(
            p1,
            p2,
            threshold=settings.fit_threshold,
            min_support=settings.min_support,
            min_inlier_ratio=settings.min_inlier_ratio,
        )
        if prior is None or result.stop_reason in ("deadline", "cancelled"):
            break
        if fit is not None:
            errors = prediction_errors(prior.homography, p1[fit.inliers], p2[fit.inliers])
            kept = fit.support >= settings.min_support_kept * memory.last_support
            if kept and np.percentile(errors, 90) <= PRIOR_TOLERANCE * prior.uncertainty:
                break
            if not refitted:
                refitted = True
                candidates.appendleft(
                    MotionPrior(
                        fit.homography, REFIT_GROWTH * fit.residual + PREDICTION_MARGIN, "refit"
                    )
                )
        rejected += 1
    memory.keep(settings, fit, stream or prior, p1, p2, previous.stamp_ns, stamp_ns)
    memory.keep_gyro(
        gyro, fit, prior is not None and prior.source == "gyro", gyro_homography, p1, p2
    )
    return result, prior, rejected


def _coarse_prior(
    previous: Frame,
    current: Frame,
    gray: np.ndarray,
    config: PipelineConfig,
    alignment: Alignment | None,
    deadline: float | None,
    cancel: Callable[[], bool] | None,
) -> MotionPrior | None:
    """The coarse pass's prior for the pair: the one the track rescue's search already found
    on it, else :func:`~dac_ros.coarse.coarse_motion` on the frames' coarse levels; None where
    it finds none or the frames have no coarse levels (``prior.mode`` cold).
    """
    if alignment is not None and alignment.coarse_searched:
        return alignment.coarse
    if previous.coarse is None or current.coarse is None:
        return None
    factor = coarse_factor(gray.shape, config.prior.coarse_level)
    return coarse_motion(
        previous.coarse, current.coarse, factor, config, deadline=deadline, cancel=cancel
    )


def aligned_prior(alignment: Alignment | None) -> MotionPrior | None:
    """The homography the track rescue's alignment agrees on (``alignment.motion``: fitted with
    the ``prior`` settings' threshold and support), uncertain by :data:`REFIT_GROWTH` times the
    fit's residual plus PREDICTION_MARGIN px, as a refit; None without an alignment or a fit.
    """
    if alignment is None or alignment.motion is None:
        return None
    fit = alignment.motion
    return MotionPrior(fit.homography, REFIT_GROWTH * fit.residual + PREDICTION_MARGIN, "aligned")


def dac_on_pair(
    previous: Frame,
    current: Frame,
    gray: np.ndarray,
    prior: MotionPrior | None,
    config: PipelineConfig,
    deadline: float | None = None,
    cancel: Callable[[], bool] | None = None,
) -> DacResult:
    """DAC on the pair: cold, or with image 2 described from image 1's geometry and the
    warm schedules (:mod:`dac_ros.prior`). With ``prior.mode`` cold the cold start is the
    method, and its delta ends at ``prior.cold_delta_final``
    (:func:`~dac_ros.prior.cold_dac_config`); as the last resort after every prior was
    rejected (a cut, unrelated frames) it keeps ``dac.delta_final``: there a wider sphere
    admits wrong matches (the camera picture against a brick wall: 13 instead of 1).
    """
    features2, attributes2 = current.described()
    dac_config = config.dac
    if prior is not None and prior.source == "aligned" and current.aligned_attributes is not None:
        attributes2 = current.aligned_attributes  # (seen from this very motion, done ahead)
    elif prior is not None:
        attributes2 = attributes_seen_from(
            gray,
            features2,
            current.described()[1],
            prior.homography,
            config.attributes,
            deadline=deadline,
        )
    if prior is not None:
        dac_config = warm_dac_config(
            dac_config, prior, config.prior, coordinate_weight_per_px(config)
        )
    elif config.prior.mode == "cold":
        dac_config = cold_dac_config(dac_config, config.prior)
    z1, z2, _ = normalise_pair(
        previous.described()[1], attributes2, config.attributes, deadline=deadline
    )
    return match(
        previous.xy,
        z1,
        current.xy,
        z2,
        config=dac_config,
        deadline=deadline,
        cancel=cancel,
    )


def parallax_checked(
    result: DacResult,
    previous: Frame,
    current: Frame,
    gray: np.ndarray,
    alignment: Alignment | None,
    prior: MotionPrior | None,
    config: PipelineConfig,
) -> tuple[DacResult, int]:
    """Where DAC was given the parallax correction (the aligned prior, ``prior.parallax``, an
    alignment that shows parallax: :func:`~dac_ros.parallax.parallax_field` of ``gray``, the
    current frame), the matches that agree with the alignment's local motion
    (:func:`~dac_ros.parallax.agreeing`: within :data:`~dac_ros.parallax.AGREE_PX` of its
    neighbours' median motion, the tolerance a placement has from them, or within
    :data:`~dac_ros.parallax.AFFINE_AGREE_PX` of their affine motion); and how many were
    dropped (their features stay non-occluded, as with the refinement). Otherwise ``result``
    and 0.

    The correction moves each feature's predicted position by its neighbours' motion, but
    DAC's delta-sphere weighs the coordinates with the appearance: a match can lie several
    px off the local motion when its patch is alike (docs/benchmarks.md, the motorcycle
    stereo pair with and without the check).
    """
    columns = config.attributes.column_names()
    if (
        prior is None
        or prior.source != "aligned"
        or current.aligned_attributes is None
        or not config.prior.parallax
        or not {"x", "y"} <= set(columns)
        or not len(result.matches)
    ):
        return result, 0
    field = parallax_field(alignment, gray, config.parallax)
    if field is None or alignment is None or not field.shows_parallax:
        return result, 0
    i, j = result.matches[:, 0], result.matches[:, 1]
    keep = agreeing(field, alignment, previous.xy[i], current.xy[j])
    return _kept(result, keep)


def coherence_checked(
    result: DacResult, previous: Frame, current: Frame, config: PipelineConfig
) -> tuple[DacResult, int]:
    """With ``refine.coherence_px``, the matches that move with their neighbours
    (:func:`~dac_ros.coherence.coherent`), and how many were dropped (their features stay
    non-occluded in DAC's map; the published maps say whether they are visible).
    """
    if not config.coherence_px or not len(result.matches):
        return result, 0
    keep = coherent(
        previous.xy[result.matches[:, 0]], current.xy[result.matches[:, 1]], config.coherence_px
    )
    return _kept(result, keep)


def edge_checked(
    result: DacResult,
    previous: Frame,
    current: Frame,
    gray: np.ndarray,
    config: PipelineConfig,
    placed: np.ndarray | None = None,
) -> tuple[DacResult, int]:
    """With ``refine.edge_asymmetry`` a > 0, the matches whose neighbourhoods correlate alike
    on opposite sides (:func:`~dac_ros.patches.half_asymmetry` <= a, each match's
    neighbourhood in ``gray`` sampled through the local linear part of the matches'
    homography, :func:`~dac_ros.prior.homography_jacobians`: a turn or a zoom of the frame
    changes no half), and how many were dropped. A match between two detections, each put to
    a pixel, may be up to :data:`DETECTED_ASYMMETRY_FACTOR` times as asymmetric: only the
    track rescue's placements (``placed``, (P, 2) ``(i, j)``: frame 1's feature i placed as
    frame 2's j) are put to a fraction of one, and half a pixel off a steep gradient one half
    correlates less than the other.

    A corner that a nearer surface's outline makes with the texture behind it (a
    T-junction) moves with neither surface: as they move apart it slides along the outline,
    and every check of its motion passes it, since its neighbours on both surfaces carry
    it somewhere near. One half of its neighbourhood correlates and the opposite one does
    not, where a match on one surface correlates alike on both sides. On the forward drive of
    ``bench/forward.py`` 82-91 % of DAC's wrong matches lay within 4 px of another surface
    (13 % of its matches lie there, 12-25 % of them wrong, against 0.2-0.5 % elsewhere); of
    those this check leaves, most moved as the surface beside: corners of a silhouette a
    pixel or two across its outline, which no half tells apart.
    """
    if not config.edge_asymmetry or not len(result.matches) or previous.gray is None:
        return result, 0
    sites = previous.xy[result.matches[:, 0]].astype(np.float64)
    moved = current.xy[result.matches[:, 1]].astype(np.float64)
    linear = None
    if len(sites) >= 4:
        homography, _ = cv2.findHomography(sites, moved, HOMOGRAPHY_METHOD, 3.0)
        if homography is not None:
            linear = homography_jacobians(homography, sites)
    limit = np.full(len(sites), DETECTED_ASYMMETRY_FACTOR * config.edge_asymmetry)
    if placed is not None and len(placed):
        width = len(current.xy)
        keys = np.asarray(placed, np.int64).reshape(-1, 2) @ np.array([width, 1])
        limit[np.isin(result.matches @ np.array([width, 1]), keys)] = config.edge_asymmetry
    keep = half_asymmetry(previous.gray, sites, gray, moved, linear) <= limit
    return _kept(result, keep)


def refined(
    result: DacResult, previous: Frame, current: Frame, config: PipelineConfig
) -> tuple[DacResult, int]:
    """With ``refine.model``, the matches a RANSAC model accepts, and how many it
    dropped.
    """
    if config.refine_model == "none":
        return result, 0
    keep = geometric_inliers(
        previous.xy[result.matches[:, 0]],
        current.xy[result.matches[:, 1]],
        model=config.refine_model,
        threshold=config.refine_threshold,
        seed=config.dac.seed,
    )
    return _kept(result, keep)


def _kept(result: DacResult, keep: np.ndarray) -> tuple[DacResult, int]:
    """``result`` with only its matches where ``keep`` (M,) bool, and how many were dropped
    (DAC's occlusion maps and states unchanged).
    """
    return (
        replace(result, matches=result.matches[keep], distances=result.distances[keep]),
        int((~keep).sum()),
    )
