"""Tracks from pair to pair: each matched feature continues its partner's track, and corners
of tracks the detector lost are searched for where the tracks are expected (the rescue).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from . import susan
from .config import PipelineConfig
from .dac import DacResult
from .frames import Frame
from .prior import MotionPrior, transformed

#: Half side of the window searched around a track's predicted position, px.
RESCUE_RADIUS = 4
#: At most this share of ``susan.max_features`` is searched for by the track rescue per frame.
RESCUE_SHARE = 0.5


def rescued(
    smoothed: np.ndarray,
    features: susan.SusanFeatures,
    previous: Frame | None,
    prior: MotionPrior | None,
    config: PipelineConfig,
    deadline: float | None = None,
) -> susan.SusanFeatures:
    """The frame's ``features`` with the corners of lost tracks added.

    With ``config.rescue_threshold`` r > 0: the strongest corner at threshold r * t within
    :data:`RESCUE_RADIUS` px of where each track seen in the last two frames is expected (the
    stream prior's prediction, or without one its position plus its last displacement, from
    ``previous``, the frame before), unless a feature is already within 2 px there; at most
    :data:`RESCUE_SHARE` of ``max_features`` windows, the longest tracks first. These weaker
    corners come last and take the places of the weakest detections, so the frame keeps at most
    ``max_features`` features. ``smoothed`` is the frame after ``susan.presmooth``.
    """
    factor = config.rescue_threshold
    detector = config.susan
    if factor <= 0 or detector.mode == "edges" or previous is None or previous.motion is None:
        return features  # (a reset, the size check included, clears previous)
    tracked = np.flatnonzero(previous.track_lengths >= 2)
    if not len(tracked):
        return features
    limit = detector.max_features
    if limit is not None:
        longest_first = np.argsort(-previous.track_lengths[tracked].astype(np.int64), kind="stable")
        tracked = tracked[longest_first[: max(1, int(RESCUE_SHARE * limit))]]
    expected = previous.features.xy[tracked] + previous.motion[tracked]
    if prior is not None:
        expected = transformed(prior.homography, previous.features.xy[tracked])
    extra = susan.detect_near(
        smoothed,
        expected,
        radius=RESCUE_RADIUS,
        t=factor * features.threshold,
        g=detector.g,
        mode=detector.mode,
        subpixel=detector.subpixel,
        avoid=features.xy,
        deadline=deadline,
    )
    if not len(extra):
        return features
    if limit is not None:
        features = features.take(slice(0, max(0, limit - len(extra))))
    return susan.concatenate(features, extra)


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
