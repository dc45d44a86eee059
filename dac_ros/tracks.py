"""Tracks from pair to pair: each matched feature continues its partner's track, and features
of tracks the detector lost are placed where the tracks are found again (the rescue).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from typing import NamedTuple

import cv2
import numpy as np

from . import susan
from .budget import check
from .config import PipelineConfig
from .dac import DacResult
from .frames import Frame
from .kernels.susan_kernels import near_any, spaced_after
from .prior import MotionPrior, transformed

#: Half side of the window searched for a weaker corner around a track's predicted position, px.
RESCUE_RADIUS = 4
#: At most this share of ``susan.max_features`` is searched for weaker corners per frame.
RESCUE_SHARE = 0.5
#: A rescued feature is dropped when it lies closer than this to a feature of the frame, px.
RESCUE_SPACING = 2.0
#: The alignment of the rescue (pyramidal Lucas-Kanade): window side, px; pyramid levels above
#: the frame (each halves it: motions up to about ``(ALIGNMENT_WINDOW / 2) * 2**levels`` px
#: away from the prediction are found); the longest distance, px, from the track's position
#: in the previous frame to where the alignment from the found position back lands, and the
#: pyramid levels of that way back: it starts at the origin, so a right position needs none
#: (measured on bench/quality.py and bench/tracks.py: 0 levels and 0.3 px gave as many right
#: positions as 3 levels and 1 px, fewer wrong ones, in a quarter of the way back's time).
ALIGNMENT_WINDOW = 15
ALIGNMENT_LEVELS = 3
ALIGNMENT_ROUND_TRIP = 0.3
ALIGNMENT_CHECK_LEVELS = 0
_ALIGNMENT_STOP = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 20, 0.03)


class Alignment(NamedTuple):
    """Where the rescue's alignment found the previous frame's features: ``origins`` (M, 2)
    px in the previous frame, ``found`` (M, 2) px in this one (only those found).
    """

    origins: np.ndarray
    found: np.ndarray


def rescued(
    gray: np.ndarray,
    smoothed: np.ndarray,
    features: susan.SusanFeatures,
    previous: Frame | None,
    priors: Sequence[MotionPrior],
    config: PipelineConfig,
    deadline: float | None = None,
) -> tuple[susan.SusanFeatures, Alignment | None]:
    """The frame's detected ``features`` with the features of ``previous`` (the frame before)
    found again, in two optional steps, and where step 2 found them (None without it).

    Each feature of ``previous`` is expected where the first of ``priors`` (the pair's gyro
    and stream priors, in that order, as far as there are any) predicts it, or without one
    at its position plus its last displacement (0 for a feature not matched in the pair
    before; in the first pair, with no pair before, at its position).

    1. The corner search (``config.rescue_threshold`` r > 0), for the tracks (features of
       ``previous`` matched in the pair before it): the strongest SUSAN corner at threshold
       r * t within :data:`RESCUE_RADIUS` px of where a track is expected, unless a detection
       is within :data:`RESCUE_SPACING` px of it, for at most :data:`RESCUE_SHARE` of
       ``max_features`` tracks, the longest first.
    2. The alignment (``config.rescue_alignment``), for every feature of ``previous``, the
       longest tracks first: its neighbourhood aligned to this frame (:func:`aligned_positions`,
       starting at the expectation; those not found are aligned again from the next
       prediction, if any, so a wrong gyro does not lose the tracks). A feature is placed
       where it lands, with the SUSAN values of that pixel (:func:`~dac_ros.susan.features_at`),
       unless an earlier placed feature or a corner of step 1 is within :data:`RESCUE_SPACING`
       px; a detection that close to a placed feature is dropped as the same corner (its
       track goes on at the aligned position, without the detector's jitter). So a track in
       view does not depend on the detector finding its corner again; DAC matches the placed
       features like any other, and their attributes decide.

    The added features come after the detections and take the places of the weakest ones,
    so the frame keeps at most ``max_features`` features. ``gray`` is the frame, ``smoothed``
    the frame after ``susan.presmooth`` (the detector's); the alignment reads ``gray`` and
    ``previous.gray``, unsmoothed (smoothed frames align worse: on ``bench/quality.py``'s
    pairs 12-57 % of the positions within 1 px of the truth, against 83-92 %).
    """
    detector = config.susan
    if (
        (config.rescue_threshold <= 0 and not config.rescue_alignment)
        or detector.mode == "edges"
        or previous is None
    ):
        return features, None  # (a reset, the size check included, clears previous)
    longest_first = np.argsort(-previous.track_lengths.astype(np.int64), kind="stable")
    origins = previous.features.xy[longest_first].astype(np.float64)
    predictions = [transformed(prior.homography, origins) for prior in priors]
    last_motion = 0.0 if previous.motion is None else previous.motion[longest_first]
    predictions.append(origins + last_motion)
    usable = np.all(np.isfinite(predictions[0]), axis=1)
    longest_first, origins = longest_first[usable], origins[usable]
    predictions = [prediction[usable] for prediction in predictions]
    expected = predictions[0]
    extra, alignment = susan.SusanFeatures.empty(features.threshold), None
    limit = detector.max_features
    tracked = previous.track_lengths[longest_first] >= 2
    if config.rescue_threshold > 0 and tracked.any():
        searched = slice(None) if limit is None else slice(0, max(1, int(RESCUE_SHARE * limit)))
        extra = susan.detect_near(
            smoothed,
            expected[tracked][searched],
            radius=RESCUE_RADIUS,
            t=config.rescue_threshold * features.threshold,
            g=detector.g,
            mode=detector.mode,
            subpixel=detector.subpixel,
            avoid=features.xy,
            avoid_distance=RESCUE_SPACING,
            deadline=deadline,
        )
    if config.rescue_alignment and previous.gray is not None and len(origins):
        check(deadline, "track rescue")
        found = np.full_like(origins, np.nan)
        for prediction in predictions:
            lost = np.flatnonzero(np.isnan(found[:, 0]) & np.all(np.isfinite(prediction), axis=1))
            found[lost] = aligned_positions(previous.gray, gray, origins[lost], prediction[lost])
        known = np.all(np.isfinite(found), axis=1)
        alignment = Alignment(origins[known], found[known])
        placed = found[known]
        placed = placed[susan.inside_mask_border(placed, smoothed.shape, detector.mode)]
        placed = _unoccupied(placed, extra.xy)
        same_corner = near_any(features.xy.astype(np.float64), placed, RESCUE_SPACING)
        features = features.take(~same_corner)
        extra = susan.concatenate(
            extra,
            susan.features_at(
                smoothed, placed, t=features.threshold, g=detector.g, mode=detector.mode
            ),
        )
    if not len(extra):
        return features, alignment
    if limit is not None:
        extra = extra.take(slice(0, limit))
        features = features.take(slice(0, max(0, limit - len(extra))))
    return susan.concatenate(features, extra), alignment


def aligned_positions(
    before: np.ndarray, now: np.ndarray, origins: np.ndarray, expected: np.ndarray
) -> np.ndarray:
    """(N, 2) float64: where the neighbourhoods of ``origins`` (N, 2) in ``before`` are in
    ``now`` (x, y, px), NaN where not found.

    Pyramidal Lucas-Kanade (``cv2.calcOpticalFlowPyrLK``, :data:`ALIGNMENT_WINDOW`,
    :data:`ALIGNMENT_LEVELS`) starting at ``expected``, then from the found position back to
    ``before``, starting at the origin (:data:`ALIGNMENT_CHECK_LEVELS`): a position counts
    when both runs converge and the way back lands within :data:`ALIGNMENT_ROUND_TRIP` px of
    its origin (the forward-backward check). ``before``
    and ``now`` are uint8 frames of one size.
    """
    found = np.full((len(origins), 2), np.nan)
    if not len(origins):
        return found
    start = np.ascontiguousarray(origins, np.float32).reshape(-1, 1, 2)
    guess = np.ascontiguousarray(expected, np.float32).reshape(-1, 1, 2)
    forward, status = _lucas_kanade(before, now, start, guess, ALIGNMENT_LEVELS)
    backward, status_back = _lucas_kanade(now, before, forward, start, ALIGNMENT_CHECK_LEVELS)
    round_trip = np.linalg.norm(backward.reshape(-1, 2) - start.reshape(-1, 2), axis=1)
    good = (status.ravel() == 1) & (status_back.ravel() == 1)
    good &= round_trip <= ALIGNMENT_ROUND_TRIP
    found[good] = forward.reshape(-1, 2)[good]
    return found


def _lucas_kanade(
    before: np.ndarray, now: np.ndarray, start: np.ndarray, guess: np.ndarray, levels: int
) -> tuple[np.ndarray, np.ndarray]:
    """(N, 1, 2) float32 positions in ``now`` of the (N, 1, 2) ``start`` points of ``before``,
    searched from ``guess`` (not changed), and the (N, 1) status (1: converged).
    """
    found, status, _ = cv2.calcOpticalFlowPyrLK(
        before,
        now,
        start,
        guess.copy(),
        winSize=(ALIGNMENT_WINDOW, ALIGNMENT_WINDOW),
        maxLevel=levels,
        criteria=_ALIGNMENT_STOP,
        flags=cv2.OPTFLOW_USE_INITIAL_FLOW,
    )
    return np.asarray(found), np.asarray(status)


def _unoccupied(points: np.ndarray, occupied: np.ndarray) -> np.ndarray:
    """``points`` (N, 2), in order, without those closer than :data:`RESCUE_SPACING` px to a
    point of ``occupied`` (M, 2) or to an earlier point kept.
    """
    if not len(points):
        return points
    everything = np.concatenate([occupied, points]).astype(np.float64)
    kept = spaced_after(everything, len(occupied), RESCUE_SPACING)
    return points[kept - len(occupied)]


def carried_on(result: DacResult, previous: Frame, current: Frame) -> Frame:
    """``current`` with each matched feature continuing its partner's track (id, length
    + 1) and its displacement from it (for the rescue's constant-velocity guess).
    """
    track_ids, track_lengths = current.track_ids.copy(), current.track_lengths.copy()
    i, j = result.matches[:, 0], result.matches[:, 1]
    track_ids[j] = previous.track_ids[i]
    track_lengths[j] = previous.track_lengths[i] + 1
    motion = np.zeros((len(current.features), 2))
    motion[j] = current.features.xy[j] - previous.features.xy[i]
    return replace(current, track_ids=track_ids, track_lengths=track_lengths, motion=motion)
