"""Frame-to-frame matching: SUSAN + attributes + DAC on each pair of consecutive frames.

:class:`FrameMatcher` keeps the previous frame's features and raw attribute vectors, so every
frame is detected and described exactly once. For each new frame it returns a
:class:`PairResult` (or ``None`` for the first frame after a reset). No ROS here: the node,
the bag tool and the CLI all call this.
"""

from __future__ import annotations

import os
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import cv2
import numpy as np

from . import susan
from .attributes import attributes_seen_from, compute_attributes, normalise_pair
from .budget import OverBudget, check
from .config import PipelineConfig, pipeline_config
from .dac import DacResult, match
from .image_codec import short_repr
from .prior import (
    MotionFit,
    MotionPrior,
    fit_motion,
    prediction_errors,
    scaled_homography,
    transformed,
    warm_dac_config,
)
from .refine import geometric_inliers

__all__ = ["FrameDetection", "FrameMatcher", "PairResult", "available_cores", "coarse_motion",
           "depends_on_history", "detect_frame", "match_images", "pipeline_threads"]

#: With ``max_time_gap`` 0 the limit follows the camera: this many median frame intervals ...
AUTO_GAP_PERIODS = 10.0
#: ... but never less than this, s (jitter of fast cameras is not a time jump) ...
AUTO_GAP_MIN = 1.0
#: ... over the intervals of this many recent frames (until then, no limit).
INTERVAL_WINDOW = 30
#: With ``susan.auto_threshold``, a frame is detected with the median of the automatic
#: thresholds of the last this many frames since the last reset (itself included).
THRESHOLD_WINDOW = 5
#: Track ids: the track that starts at feature j of the frame with sequence number s has id
#: ``s * TRACK_ID_STRIDE + j + 1`` (0 is never an id), so ids are unique for as long as
#: sequence numbers are, and a run cut into pieces gives the same ids (see dac_ros.batch).
TRACK_ID_STRIDE = 1 << 24
#: Half side of the window searched around a track's predicted position, px.
RESCUE_RADIUS = 4
#: At most this share of ``susan.max_features`` is searched for by the track rescue per frame.
RESCUE_SHARE = 0.5
#: The stream prior's uncertainty: this many times the largest prediction error (90th
#: percentile over a pair's inliers, px) of the last PREDICTION_WINDOW pairs, plus
#: PREDICTION_MARGIN px: a camera that changes speed widens the next pair's search.
PREDICTION_GROWTH = 1.5
PREDICTION_WINDOW = 3
PREDICTION_MARGIN = 2.0
#: A prior is confirmed when the motion of its matches lies within this many times its
#: uncertainty of it (90th percentile at the inliers; with 1, twice as many stream priors were
#: re-matched on bench/node_speed.py's frames for the same matches).
PRIOR_TOLERANCE = 2.0
#: A refit prior (the motion the matches of a rejected prior agree on) has an uncertainty of
#: this many times the fit's residual plus PREDICTION_MARGIN.
REFIT_GROWTH = 2.0


def depends_on_history(config: PipelineConfig) -> bool:
    """Whether a pair's result depends on every frame before it, not only on the two frames
    and the frame intervals: with the stream prior (the previous pair's motion) or the track
    rescue (the tracks seen so far). A run cut into pieces then differs from a whole run."""
    return config.prior.mode == "stream" or config.rescue_threshold > 0


def new_track_ids(sequence: int, count: int) -> np.ndarray:
    """(count,) uint64 ids of tracks starting at features 0..count-1 of frame ``sequence``."""
    if count >= TRACK_ID_STRIDE:
        raise ValueError(f"{count} features in one frame: track ids allow {TRACK_ID_STRIDE - 1}")
    return np.uint64(sequence) * np.uint64(TRACK_ID_STRIDE) + np.arange(1, count + 1,
                                                                        dtype=np.uint64)


@dataclass(frozen=True)
class FrameDetection:
    """What :meth:`FrameMatcher.process` computes from a frame alone, done ahead of it
    (:meth:`FrameMatcher.detect_ahead`), e.g. on another thread while the pair before is
    matched.

    ``features`` are ``detector``'s on ``smoothed`` with threshold ``threshold``: the median
    the matcher's threshold window held when this detection was made, with this frame's own
    automatic threshold ``own_threshold`` added (None for both with a fixed t). ``process``
    uses them only if its window gives the same t and its detector settings are ``detector``;
    otherwise (a reset, changed settings, a frame booked in between) it detects again, so
    results never depend on whether a detection was done ahead.
    """

    gray: np.ndarray  # (H, W) uint8, the frame (not copied: it must not change)
    smoothed: np.ndarray  # (H, W) uint8, detector.presmoothed(gray)
    detector: susan.SusanConfig
    own_threshold: float | None
    threshold: float | None
    features: susan.SusanFeatures
    coarse: np.ndarray | None  # the frame downscaled for the coarse pass (None: no priors)
    coarse_level: int
    seconds: float  # the time the detection took


@dataclass(frozen=True)
class _Frame:
    gray_shape: tuple[int, int]
    features: susan.SusanFeatures
    attributes: np.ndarray  # raw, (N, d)
    stamp_ns: int | None
    sequence: int
    source: str | None = None
    track_ids: np.ndarray | None = None  # (N,) uint64
    track_lengths: np.ndarray | None = None  # (N,) uint32, frames seen, >= 1
    motion: np.ndarray | None = None  # (N, 2) px, displacement from the previous frame
    coarse: np.ndarray | None = None  # the frame downscaled for the coarse pass


def _empty_ids() -> np.ndarray:
    return np.zeros(0, np.uint64)


@dataclass(frozen=True)
class PairResult:
    """The matches between the previous and the current frame.

    ``keypoints1``/``keypoints2`` are (N, 2) float32 pixel positions (x = column, y = row) of
    the previous / current frame; ``dac`` holds matches (i into keypoints1, j into keypoints2),
    both occlusion maps, state variables, distances, epochs and the converged flag.
    With ``refine.model`` set, matches that disagree with the RANSAC model are removed from
    ``dac.matches`` (their features stay non-occluded: UNCONFIRMED in the messages) and counted
    in ``refined_out``. ``timings_ms`` has ``detect``, ``attributes``, ``match`` and ``total``
    for this pair (detection and attributes of the current frame only: the previous frame's
    are reused), and ``detect_ahead``: the time of the detection done ahead that this pair
    used (:meth:`FrameMatcher.detect_ahead`; 0 if none), not part of ``total``.

    Tracks: ``track_ids1``/``track_ids2`` (uint64, parallel to the keypoints) give each
    feature's track. A current feature matched to previous feature i continues i's track;
    any other current feature starts one (id: :data:`TRACK_ID_STRIDE`). ``track_ids1`` equal
    the ``track_ids2`` of the pair before unless ``reset_before``. ``track_lengths2``
    (uint32) counts the frames each current feature's track has been seen in, this one
    included.
    """

    keypoints1: np.ndarray
    keypoints2: np.ndarray
    dac: DacResult
    stamp1_ns: int | None  # capture times, integer nanoseconds (as in a ROS stamp)
    stamp2_ns: int | None
    sequence1: int
    sequence2: int
    image_size: tuple[int, int]  # (width, height)
    reset_before: bool
    refined_out: int = 0  # matches dropped by the optional geometric refinement
    timings_ms: dict = field(default_factory=dict)
    thresholds: tuple[float, float] = (0.0, 0.0)  # SUSAN t of the previous, current frame
    track_ids1: np.ndarray = field(default_factory=_empty_ids)
    track_ids2: np.ndarray = field(default_factory=_empty_ids)
    track_lengths2: np.ndarray = field(default_factory=lambda: np.zeros(0, np.uint32))
    prior: str = "none"  # the accepted matching's prior: stream, refit, coarse or none (cold)
    priors_rejected: int = 0  # priors tried first and dropped by the check

    @property
    def matches(self) -> np.ndarray:
        return self.dac.matches


class FrameMatcher:
    """Stateful matcher of consecutive gray frames.

    Parameters
    ----------
    config : PipelineConfig, optional
        Default: ``PipelineConfig()``, the defaults of every stage (also those of
        :data:`dac_ros.config.SETTINGS`).

    The matcher resets (forgets the previous frame) on :meth:`reset`, when the frame size or
    the frame's source (``frame_id``) changes, and when a frame's stamp goes backwards or
    jumps further than the time-gap limit (``config.max_time_gap`` s, or with 0
    :data:`AUTO_GAP_PERIODS` times the median of the last :data:`INTERVAL_WINDOW` frame
    intervals, at least :data:`AUTO_GAP_MIN` s); :attr:`last_reset_reason` says why, the next
    result has ``reset_before=True``, and :attr:`resets_in_a_row` counts frames that
    reset one after the other (each such frame gives no pair).

    With ``config.susan.auto_threshold`` each frame's SUSAN threshold is the median of the
    automatic thresholds of the last :data:`THRESHOLD_WINDOW` frames since the last reset, so
    a single flash or dark frame does not change it and a lasting change of contrast is
    followed within three frames.
    """

    def __init__(self, config: PipelineConfig | None = None):
        self.config = config or pipeline_config()
        self._previous: _Frame | None = None
        self._sequence = 0
        self._reset_pending = False
        self._intervals: deque[float] = deque(maxlen=INTERVAL_WINDOW)
        self._thresholds: deque[float] = deque(maxlen=THRESHOLD_WINDOW)
        self.last_reset_reason: str | None = None
        self.resets_in_a_row = 0
        self._last_stamp_ns: int | None = None  # of the newest frame seen, processed or not
        self._gyro_motion: np.ndarray | None = None  # the previous pair's gyro homography
        self._motion: MotionFit | None = None  # the previous pair's, per its interval ...
        self._motion_interval: float | None = None  # ... of this many s (None: unknown)
        self._prediction_errors: deque[float] = deque(maxlen=PREDICTION_WINDOW)
        self._gyro_errors: deque[float] = deque(maxlen=PREDICTION_WINDOW)  # the gyro prior's
        self._last_support = 0  # inliers of the previous pair's motion (0: none)
        # detect_ahead may run on another thread: it reads the threshold window under this
        self._threshold_lock = threading.Lock()
        self._last_booked: np.ndarray | None = None  # the frame whose threshold entered last
        #: Detections done ahead that :meth:`process` used, and those it had to redo.
        self.detections_used = 0
        self.detections_redone = 0

    def set_config(self, config: PipelineConfig) -> bool:
        """Use new settings from the next frame on; detection settings force a reset, since
        features detected differently are not comparable. Returns whether it reset."""
        structural = (config.susan != self.config.susan
                      or config.attributes != self.config.attributes)
        self.config = config
        if structural and self._previous is not None:
            self.reset("detection settings changed")
            return True
        return False

    def skip(self, stamp_ns: int | None) -> None:
        """Book a frame of the stream that is not processed (the node dropped it, or it ran
        over its time budget): the time-jump check and the frame intervals then follow the
        camera, so the gap to the next processed frame is not taken for a jump in time."""
        if stamp_ns is None or self._previous is None:
            return
        last = self._last_stamp_ns
        if last is not None and stamp_ns > last:
            self._intervals.append((stamp_ns - last) / 1e9)
            self._last_stamp_ns = stamp_ns

    def reset(self, reason: str = "requested") -> None:
        self._previous = None
        self._motion = self._motion_interval = self._gyro_motion = None
        self._prediction_errors.clear()
        self._gyro_errors.clear()
        self._last_support = 0
        with self._threshold_lock:
            self._thresholds.clear()
        self._reset_pending = True
        self.last_reset_reason = reason

    @property
    def has_previous(self) -> bool:
        return self._previous is not None

    @property
    def previous_stamp_ns(self) -> int | None:
        """The stamp of the frame the next one will be matched against (None: none)."""
        return self._previous.stamp_ns if self._previous is not None else None

    def time_gap_limit(self) -> float | None:
        """Seconds between consecutive stamps above which the matcher resets (None: none yet).

        ``config.max_time_gap`` when set; with 0 it follows the observed frame rate:
        ``max(AUTO_GAP_PERIODS * median interval, AUTO_GAP_MIN)``, None before two intervals
        are known (a 0.2 Hz camera then gets 50 s, a 30 Hz one 1 s).
        """
        if self.config.max_time_gap > 0:
            return self.config.max_time_gap
        if len(self._intervals) < 2:
            return None
        return max(AUTO_GAP_PERIODS * float(np.median(self._intervals)), AUTO_GAP_MIN)

    def _rescue(self, smoothed: np.ndarray, features: susan.SusanFeatures,
                prior: MotionPrior | None, deadline: float | None = None
                ) -> susan.SusanFeatures:
        """With ``config.rescue_threshold`` r > 0: the strongest corner at threshold r * t
        within :data:`RESCUE_RADIUS` px of where each track seen in the last two frames is
        expected (the stream prior's prediction, or without one its position plus its last
        displacement), unless a feature is already within 2 px there; at most
        :data:`RESCUE_SHARE` of ``max_features`` windows, the longest tracks first. These
        weaker corners come last and take the places of the weakest detections, so the frame
        keeps at most ``max_features`` features. ``smoothed`` is the frame after
        ``susan.presmooth``."""
        previous = self._previous
        factor = self.config.rescue_threshold
        config = self.config.susan
        if factor <= 0 or config.mode == "edges" or previous is None or previous.motion is None:
            return features  # (a reset, the size check included, clears previous)
        tracked = np.flatnonzero(previous.track_lengths >= 2)
        if not len(tracked):
            return features
        limit = config.max_features
        if limit is not None:
            longest_first = np.argsort(-previous.track_lengths[tracked].astype(np.int64),
                                       kind="stable")
            tracked = tracked[longest_first[:max(1, int(RESCUE_SHARE * limit))]]
        expected = previous.features.xy[tracked] + previous.motion[tracked]
        if prior is not None:
            expected = transformed(prior.homography, previous.features.xy[tracked])
        extra = susan.detect_near(smoothed, expected, radius=RESCUE_RADIUS,
                                  t=factor * features.threshold, g=config.g, mode=config.mode,
                                  subpixel=config.subpixel, avoid=features.xy,
                                  deadline=deadline)
        if not len(extra):
            return features
        if limit is not None:
            features = features.take(slice(0, max(0, limit - len(extra))))
        return susan.concatenate(features, extra)

    def _reset_reason(self, gray_shape, stamp_ns, source) -> str | None:
        previous = self._previous
        if previous is None:
            return None
        if gray_shape != previous.gray_shape:
            return (f"frame size changed from {previous.gray_shape[1]}x{previous.gray_shape[0]}"
                    f" to {gray_shape[1]}x{gray_shape[0]}")
        if source != previous.source:
            return f"frame_id changed from {short_repr(previous.source)} to {short_repr(source)}"
        last = self._last_stamp_ns if self._last_stamp_ns is not None else previous.stamp_ns
        if stamp_ns is not None and last is not None:
            step = (stamp_ns - last) / 1e9
            if step < 0:
                return f"time went backwards by {-step:.3f} s"
            gap = self.time_gap_limit()
            if gap is not None and step > gap:
                return f"time jumped forward by {step:.3f} s (> {gap:.3g} s)"
        return None

    def detect_ahead(self, gray: np.ndarray, *, after: FrameDetection | None = None,
                     deadline: float | None = None, worker=None) -> FrameDetection:
        """The detection :meth:`process` would do on ``gray`` if it came next, or next after
        the frame of ``after`` (see :class:`FrameDetection`); pass it to :meth:`process` with
        the same array.

        Safe to call from another thread while :meth:`process` runs, e.g. on ``after``'s frame:
        it reads the settings and the threshold window only, and counts ``after``'s
        threshold in whether or not that process call has booked it yet. ``worker``: a
        :class:`~dac_ros.detection_worker.DetectionWorker` that does the work in its own
        process (a thread of this one would hold up :meth:`process` on the GIL). The node and
        ``dac_bag`` detect each frame so (``threads``) while the pair before is matched.
        Raises ``ValueError`` for a frame that is not (H, W) uint8, and
        :class:`~dac_ros.budget.OverBudget` as process does (``RuntimeError`` if the worker
        fails).
        """
        gray = _checked_frame(gray)
        config = self.config
        window = None
        if config.susan.auto_threshold > 0:
            with self._threshold_lock:
                window = list(self._thresholds)
                pending = after is not None and after.gray is not self._last_booked
            if pending and after.own_threshold is not None:
                window.append(after.own_threshold)
        if worker is not None:
            budget = None if deadline is None else deadline - time.perf_counter()
            return worker.detect(gray, config, window, budget)
        return detect_frame(gray, config, window, deadline)

    def process(self, gray: np.ndarray, stamp_ns: int | None = None, *,
                source: str | None = None, deadline: float | None = None,
                cancel: Callable[[], bool] | None = None, sequence: int | None = None,
                describe: bool = True, detection: FrameDetection | None = None,
                gyro_homography: np.ndarray | None = None) -> PairResult | None:
        """Detect, describe and match a frame against the previous one.

        Parameters
        ----------
        gray : (H, W) uint8
        stamp_ns : int, optional
            Capture time in integer nanoseconds (a ROS stamp's ``sec * 10**9 + nanosec``,
            kept exactly), for the time-jump checks and the result.
        source : str, optional
            Where the frame comes from (the message's ``frame_id``): a change resets, since
            frames of two cameras are not consecutive.
        deadline : float, optional
            ``time.perf_counter()`` value by which the frame must be done. Every stage checks
            it (:mod:`dac_ros.budget`): if it passes before DAC, :class:`~dac_ros.budget.
            OverBudget` is raised and the frame is skipped (the matcher keeps its previous
            frame, as if this one had been dropped); if it passes in DAC, the pair is
            returned with DAC's matches so far and ``dac.stop_reason == "deadline"``.
        cancel : callable, optional
            Passed to :func:`dac.match`: once it returns True, DAC stops within a few ms and
            the pair is returned with ``dac.stop_reason == "cancelled"`` (for shutting down).
        sequence : int, optional
            The frame's sequence number in the results (``dac_bag``: its record index in the
            input topic); default: the count of frames this matcher processed before it.
        describe : bool
            False: only the bookkeeping (resets, frame intervals, sequence, the automatic
            threshold's window), no detection and
            no pair; a frame described after it gives no pair either. ``dac_ros.batch`` replays
            the frames before a chunk this way, so that the chunk's pairs equal a run's from
            the start.
        detection : FrameDetection, optional
            :meth:`detect_ahead`'s output for this ``gray`` (the same array): its features
            are used when they are what this call would detect (counted in
            :attr:`detections_used`), else detection is done again
            (:attr:`detections_redone`). Results are the same either way.
        gyro_homography : (3, 3) float, optional
            The image motion from the previous frame (:attr:`previous_stamp_ns`) to this one
            that the camera's rotation alone causes (:func:`dac_ros.gyro.rotation_homography`
            of the gyro's rotation): the pair's first prior, combined with the rest of the
            previous pair's motion (:meth:`_gyro_prior`); checked like any prior.

        Returns
        -------
        PairResult, or None when there is no previous frame (first frame, after a reset).

        Raises
        ------
        ValueError
            Not an (H, W) uint8 frame, or a stamp that is not integer nanoseconds.
        OverBudget
            The deadline passed before DAC; its ``stage`` says where.
        """
        start = time.perf_counter()
        gray = _checked_frame(gray)
        if detection is not None and detection.gray is not gray:
            raise ValueError("detection is of another frame: pass detect_ahead's frame array")
        if stamp_ns is not None and not isinstance(stamp_ns, (int, np.integer)):
            raise ValueError(f"stamp_ns must be integer nanoseconds, got {stamp_ns!r}")
        reason = self._reset_reason(gray.shape, stamp_ns, source)
        if reason is not None:
            self.reset(reason)
            self.resets_in_a_row += 1
        elif self._previous is not None:
            self.resets_in_a_row = 0
            if stamp_ns is not None and self._last_stamp_ns is not None:
                self._intervals.append((stamp_ns - self._last_stamp_ns) / 1e9)
        self._last_stamp_ns = stamp_ns
        number = self._sequence if sequence is None else int(sequence)
        self._sequence += 1
        previous = self._previous
        try:
            return self._describe_and_match(gray, stamp_ns, source, number, describe,
                                            deadline, cancel, start, detection,
                                            gyro_homography)
        except OverBudget:
            self._previous = previous  # the frame is skipped: the next one matches previous
            raise

    def _describe_and_match(self, gray, stamp_ns, source, number, describe, deadline, cancel,
                            start, detection, gyro_homography) -> PairResult | None:
        """:meth:`process`'s steps once the frame is accepted: detect (with the threshold
        window and the track rescue), describe, keep the frame, and match it against the
        previous one (with its prior), then refine and carry the tracks on."""
        if detection is not None and detection.detector != self.config.susan:
            self.detections_redone += 1  # made with other settings
            detection = None
        features, used_ahead = self._detect(gray, stamp_ns, describe, detection, deadline,
                                            gyro_homography)
        detected = time.perf_counter()
        attributes = (compute_attributes(gray, features, self.config.attributes,
                                         deadline=deadline) if describe else None)
        described = time.perf_counter()
        current = self._new_frame(gray, features, attributes, stamp_ns, number, source,
                                  detection if describe else None, describe)
        previous, self._previous = self._previous, current
        if previous is None:
            return None
        if features is None or previous.features is None:  # a replayed frame (describe)
            self._reset_pending = False  # as the pair a full run returns here would
            return None
        result, prior, rejected = self._match_pair(previous, current, gray, stamp_ns,
                                                   deadline, cancel, gyro_homography)
        result, refined_out = self._refined(result, previous, current)
        current = self._tracks_carried_on(result, previous, current)
        self._previous = current
        done = time.perf_counter()
        reset_before, self._reset_pending = self._reset_pending, False
        return PairResult(
            keypoints1=previous.features.xy, keypoints2=features.xy, dac=result,
            stamp1_ns=previous.stamp_ns, stamp2_ns=stamp_ns, sequence1=previous.sequence,
            sequence2=current.sequence, image_size=(gray.shape[1], gray.shape[0]),
            reset_before=reset_before, refined_out=refined_out,
            thresholds=(previous.features.threshold, features.threshold),
            track_ids1=previous.track_ids, track_ids2=current.track_ids,
            track_lengths2=current.track_lengths,
            prior=prior.source if prior is not None else "none", priors_rejected=rejected,
            timings_ms={"detect": 1e3 * (detected - start),
                        "attributes": 1e3 * (described - detected),
                        "match": 1e3 * (done - described), "total": 1e3 * (done - start),
                        "detect_ahead": 1e3 * detection.seconds if used_ahead else 0.0},
        )

    def _detect(self, gray, stamp_ns, describe, detection, deadline, gyro_homography
                ) -> tuple[susan.SusanFeatures | None, bool]:
        """The frame's features (None when not ``describe``; the automatic threshold's window
        is booked either way) and whether ``detection`` (done ahead) gave them: SUSAN at the
        window's threshold, then the track rescue at the pair's first prior."""
        detector = self.config.susan
        threshold = None
        if detection is not None:
            smoothed = detection.smoothed
        elif describe or detector.auto_threshold > 0:
            smoothed = detector.presmoothed(gray)  # once per frame, for all that follows
            check(deadline, "pre-smoothing")
        if detector.auto_threshold > 0:
            own = (detection.own_threshold if detection is not None
                   else detector.threshold_for(smoothed, presmoothed=True))
            with self._threshold_lock:
                self._thresholds.append(own)
                self._last_booked = gray
                threshold = float(np.median(self._thresholds))
        if not describe:
            return None, False
        used_ahead = detection is not None and detection.threshold == threshold
        if used_ahead:
            features = detection.features
            self.detections_used += 1
        else:
            self.detections_redone += detection is not None
            features = detector.detect(smoothed, t=threshold, presmoothed=True,
                                       deadline=deadline)
        last = self._previous.stamp_ns if self._previous is not None else None
        first_prior = (self._gyro_prior(gyro_homography, last, stamp_ns)
                       or self._stream_prior(last, stamp_ns))
        features = self._rescue(smoothed, features, first_prior, deadline)
        check(deadline, "track rescue")
        return features, used_ahead

    def _new_frame(self, gray, features, attributes, stamp_ns, number, source, detection,
                   describe) -> _Frame:
        """The frame as the matcher keeps it: its coarse level (for the coarse pass; the one
        ``detection`` made, if of this level), each feature starting a track of its own."""
        coarse = None
        if describe:
            ahead = (detection is not None and detection.coarse is not None
                     and detection.coarse_level == self.config.prior.coarse_level)
            coarse = detection.coarse if ahead else self._coarse_level(gray)
        frame = _Frame(gray.shape, features, attributes, stamp_ns, number, source,
                       coarse=coarse)
        if features is not None:
            frame = replace(frame, track_ids=new_track_ids(number, len(features)),
                            track_lengths=np.ones(len(features), np.uint32))
        return frame

    def _refined(self, result: DacResult, previous: _Frame, current: _Frame
                 ) -> tuple[DacResult, int]:
        """With ``refine.model``, the matches a RANSAC model accepts, and how many it
        dropped."""
        if self.config.refine_model == "none":
            return result, 0
        keep = geometric_inliers(previous.features.xy[result.matches[:, 0]],
                                 current.features.xy[result.matches[:, 1]],
                                 model=self.config.refine_model,
                                 threshold=self.config.refine_threshold,
                                 seed=self.config.dac.seed)
        return (replace(result, matches=result.matches[keep], distances=result.distances[keep]),
                int((~keep).sum()))

    @staticmethod
    def _tracks_carried_on(result: DacResult, previous: _Frame, current: _Frame) -> _Frame:
        """``current`` with each matched feature continuing its partner's track (id, length
        + 1) and its displacement from it (for the rescue's constant-velocity guess)."""
        track_ids, track_lengths = current.track_ids.copy(), current.track_lengths.copy()
        i, j = result.matches[:, 0], result.matches[:, 1]
        track_ids[j] = previous.track_ids[i]
        track_lengths[j] = previous.track_lengths[i] + 1
        motion = np.zeros((len(current.features), 2))
        motion[j] = current.features.xy[j] - previous.features.xy[i]
        return replace(current, track_ids=track_ids, track_lengths=track_lengths,
                       motion=motion)

    def _coarse_level(self, gray: np.ndarray) -> np.ndarray | None:
        return _coarse_frame(gray, self.config.prior)

    def _stream_prior(self, stamp1_ns: int | None, stamp2_ns: int | None
                      ) -> MotionPrior | None:
        """The previous pair's motion as the prior of the pair (stamps in ns): its
        homography once per interval of the previous pair that the new one spans (frames the
        caller skipped make it span more; more than 4, or a shorter one, give no prior), with
        the uncertainty of :data:`PREDICTION_GROWTH`."""
        if self.config.prior.mode != "stream" or self._motion is None:
            return None
        steps = 1
        if self._motion_interval and stamp1_ns is not None and stamp2_ns is not None:
            steps = int(round((stamp2_ns - stamp1_ns) / 1e9 / self._motion_interval))
            if not 1 <= steps <= 4:
                return None
        homography = np.linalg.matrix_power(self._motion.homography, steps)
        uncertainty = steps * (PREDICTION_GROWTH * max(self._prediction_errors, default=0.0)
                               + PREDICTION_MARGIN)
        return MotionPrior(homography / homography[2, 2], uncertainty, "stream")

    def _gyro_prior(self, gyro_homography: np.ndarray | None, stamp1_ns: int | None,
                    stamp2_ns: int | None) -> MotionPrior | None:
        """The gyro's prediction G of the pair, combined with the rest of the previous
        pair's motion: ``H = M G`` with ``M = H_prev G_prev^-1`` (what the rotation did not
        explain last time: translation, mostly), or ``G`` alone when the previous pair had
        no gyro or no motion. Uncertainty: ``prior.gyro_uncertainty``, or less once the gyro
        prior's own errors are measured (as the stream prior's)."""
        if gyro_homography is None or self.config.prior.mode == "cold":
            return None
        gyro = np.asarray(gyro_homography, np.float64)
        if gyro.shape != (3, 3) or not np.all(np.isfinite(gyro)) or gyro[2, 2] == 0:
            raise ValueError(f"gyro_homography must be a finite 3x3 matrix, got {gyro!r}")
        homography = gyro / gyro[2, 2]
        stream = self._stream_prior(stamp1_ns, stamp2_ns)
        if stream is not None and self._gyro_motion is not None:
            residual = self._motion.homography @ np.linalg.inv(self._gyro_motion)
            homography = residual @ homography
            homography /= homography[2, 2]
        uncertainty = self.config.prior.gyro_uncertainty
        if self._gyro_errors:  # capped: a gyro that predicts worse is wrong, not uncertain
            uncertainty = min(uncertainty, PREDICTION_GROWTH * max(self._gyro_errors)
                              + PREDICTION_MARGIN)
        return MotionPrior(homography, uncertainty, "gyro")

    def _prior_sources(self, stamp1_ns: int | None, stamp2_ns: int | None,
                       gyro_homography: np.ndarray | None = None):
        """The priors to try in order ("coarse": make it when its turn comes; None: cold)."""
        mode = self.config.prior.mode
        gyro = self._gyro_prior(gyro_homography, stamp1_ns, stamp2_ns)
        if gyro is not None:
            yield gyro
        stream = self._stream_prior(stamp1_ns, stamp2_ns)
        if stream is not None:
            yield stream
        if mode in ("stream", "coarse"):
            yield "coarse"
        yield None

    def _match_pair(self, previous: _Frame, current: _Frame, gray: np.ndarray,
                    stamp_ns: int | None, deadline, cancel, gyro_homography=None
                    ) -> tuple[DacResult, MotionPrior | None, int]:
        """DAC on the pair with the first prior that its own matches confirm.

        The priors, in order: the stream prior, the coarse pass, a cold start (always
        accepted). A prior is confirmed when enough matches agree with one homography
        (:func:`~dac_ros.prior.fit_motion`), at least ``min_support_kept`` times as many as
        in the previous pair, and that homography lies within :data:`PRIOR_TOLERANCE` times
        the prior's uncertainty of it (90th percentile at the inliers). A prior that is off
        by more, but whose matches still fit one motion, is replaced by that motion ("refit",
        once per pair) before the next source. Returns the result, the prior used and
        how many were rejected; keeps the fitted motion for the next pair's prior."""
        settings = self.config.prior
        candidates = deque(self._prior_sources(previous.stamp_ns, stamp_ns, gyro_homography))
        given = {c.source: c for c in candidates if isinstance(c, MotionPrior)}
        gyro, stream = given.get("gyro"), given.get("stream")
        rejected, refitted = 0, False
        while True:
            prior = candidates.popleft()
            if isinstance(prior, str):
                factor = _coarse_factor(gray.shape, settings.coarse_level)
                prior = coarse_motion(previous.coarse, current.coarse, factor, self.config,
                                      deadline=deadline, cancel=cancel)
                if prior is None:
                    continue
            result = self._dac(previous, current, gray, prior, deadline, cancel)
            i, j = result.matches[:, 0], result.matches[:, 1]
            p1, p2 = previous.features.xy[i], current.features.xy[j]
            fit = fit_motion(p1, p2, threshold=settings.fit_threshold,
                             min_support=settings.min_support,
                             min_inlier_ratio=settings.min_inlier_ratio, seed=self.config.dac.seed)
            if prior is None or result.stop_reason in ("deadline", "cancelled"):
                break
            if fit is not None:
                errors = prediction_errors(prior.homography, p1[fit.inliers], p2[fit.inliers])
                kept = fit.support >= settings.min_support_kept * self._last_support
                if kept and np.percentile(errors, 90) <= PRIOR_TOLERANCE * prior.uncertainty:
                    break
                if not refitted:
                    refitted = True
                    candidates.appendleft(MotionPrior(
                        fit.homography, REFIT_GROWTH * fit.residual + PREDICTION_MARGIN,
                        "refit"))
            rejected += 1
        self._keep_motion(fit, stream or prior, p1, p2, previous.stamp_ns, stamp_ns)
        if gyro is not None and fit is not None:
            errors = prediction_errors(gyro.homography, p1[fit.inliers], p2[fit.inliers])
            self._gyro_errors.append(float(np.percentile(errors, 90)))
        # The residual motion of the next gyro prior is measured against this pair's gyro
        # only when its prediction was right (a rejected gyro is not trusted to split it).
        accepted = prior is not None and prior.source == "gyro"
        self._gyro_motion = (np.asarray(gyro_homography, np.float64)
                             if accepted and self._motion is not None else None)
        return result, prior, rejected

    def _keep_motion(self, fit: MotionFit | None, prediction: MotionPrior | None, p1, p2,
                     stamp1_ns, stamp2_ns) -> None:
        """Remember the pair's motion for the next pair, and how far ``prediction`` (the
        stream prior if there was one, else the prior used) was from it at the inliers."""
        if fit is None or self.config.prior.mode != "stream":
            self._motion = self._motion_interval = None
            self._prediction_errors.clear()
            self._last_support = 0
            return
        self._last_support = fit.support
        if prediction is not None:
            errors = prediction_errors(prediction.homography, p1[fit.inliers], p2[fit.inliers])
            self._prediction_errors.append(float(np.percentile(errors, 90)))
        else:
            self._prediction_errors.append(fit.residual)
        self._motion = fit
        self._motion_interval = None
        if stamp1_ns is not None and stamp2_ns is not None and stamp2_ns > stamp1_ns:
            self._motion_interval = (stamp2_ns - stamp1_ns) / 1e9

    def _dac(self, previous: _Frame, current: _Frame, gray: np.ndarray,
             prior: MotionPrior | None, deadline, cancel) -> DacResult:
        """DAC on the pair: cold, or with image 2 described from image 1's geometry and the
        warm schedules (:mod:`dac_ros.prior`)."""
        attributes2, dac_config = current.attributes, self.config.dac
        if prior is not None:
            attributes2 = attributes_seen_from(gray, current.features, current.attributes,
                                               prior.homography, self.config.attributes,
                                               deadline=deadline)
            dac_config = warm_dac_config(dac_config, prior, self.config.prior,
                                         _coordinate_weight_per_px(self.config))
        z1, z2, _ = normalise_pair(previous.attributes, attributes2, self.config.attributes,
                                   deadline=deadline)
        return match(previous.features.xy, z1, current.features.xy, z2, config=dac_config,
                     deadline=deadline, cancel=cancel)


#: The coarse pass needs frames of at least this many px on their shorter side.
COARSE_MIN_SIDE = 64


def detect_frame(gray: np.ndarray, config: PipelineConfig, window: list[float] | None,
                 deadline: float | None = None) -> FrameDetection:
    """:meth:`FrameMatcher.detect_ahead`'s work, a function of its arguments only (so it runs
    in any process): presmooth, with ``config.susan.auto_threshold`` the frame's own threshold
    and t = the median of ``window`` (the thresholds of the frames before, oldest first) with
    it appended (at most :data:`THRESHOLD_WINDOW` of them), SUSAN, and the coarse level."""
    start = time.perf_counter()
    detector = config.susan
    smoothed = detector.presmoothed(gray)
    check(deadline, "pre-smoothing")
    own = threshold = None
    if detector.auto_threshold > 0:
        own = detector.threshold_for(smoothed, presmoothed=True)
        thresholds = deque(window or (), maxlen=THRESHOLD_WINDOW)
        thresholds.append(own)
        threshold = float(np.median(thresholds))
    features = detector.detect(smoothed, t=threshold, presmoothed=True, deadline=deadline)
    return FrameDetection(gray, smoothed, detector, own, threshold, features,
                          _coarse_frame(gray, config.prior), config.prior.coarse_level,
                          time.perf_counter() - start)


def _coarse_frame(gray: np.ndarray, prior) -> np.ndarray | None:
    """The frame downscaled for the coarse pass (None without priors: ``prior.mode`` cold)."""
    if prior.mode == "cold":
        return None
    return downscaled(gray, _coarse_factor(gray.shape, prior.coarse_level))


def available_cores() -> int:
    """CPU cores this process may run on (its affinity mask where the OS has one)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # macOS, Windows
        return os.cpu_count() or 1


def pipeline_threads(requested: int) -> int:
    """Threads a frame pipeline uses for a ``threads`` setting: 1, or 2 (detection of the next
    frame beside matching of the pair before: :meth:`FrameMatcher.detect_ahead`) when 2 or
    more are asked for; 0 = as many as :func:`available_cores`, at most 2."""
    if requested < 0:
        raise ValueError(f"threads must be >= 0, got {requested}")
    return min(requested or available_cores(), 2)


def _checked_frame(gray) -> np.ndarray:
    gray = np.asarray(gray)
    if gray.ndim != 2 or gray.dtype != np.uint8:
        raise ValueError(f"frame must be (H, W) uint8, got shape {gray.shape} dtype {gray.dtype}")
    return gray


def _coarse_factor(shape: tuple[int, int], level: int) -> int:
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
    return cv2.resize(gray[:h * factor, :w * factor], (w, h), interpolation=cv2.INTER_AREA)


def _coordinate_weight_per_px(config: PipelineConfig) -> float:
    """Attribute units per px of motion in the x, y columns (0 without them)."""
    attributes = config.attributes
    if "x" not in attributes.names:
        return 0.0
    return attributes.weights.get("x", attributes.coordinate_weight) / attributes.coordinate_scale


def coarse_motion(coarse1: np.ndarray, coarse2: np.ndarray, factor: int,
                  config: PipelineConfig, *,
                  deadline: float | None = None,
                  cancel: Callable[[], bool] | None = None) -> MotionPrior | None:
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
    detector = replace(config.susan, max_features=settings.coarse_features,
                       presmooth=config.susan.presmooth / factor,
                       min_distance=config.susan.min_distance / factor,
                       cell_size=config.susan.cell_size / factor)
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
            seen2 = attributes_seen_from(coarse2, f2, a2, _rotation_about(centre, angle),
                                         config.attributes, deadline=deadline)
        z1, z2, _ = normalise_pair(a1, seen2, config.attributes, deadline=deadline)
        result = match(f1.xy, z1, f2.xy, z2, config=coarse_dac, deadline=deadline,
                       cancel=cancel)
        i, j = result.matches[:, 0], result.matches[:, 1]
        fit = fit_motion(f1.xy[i], f2.xy[j], threshold=max(settings.fit_threshold / factor, 1.0),
                         min_support=settings.min_support,
                         min_inlier_ratio=settings.min_inlier_ratio, seed=config.dac.seed)
        if fit is not None:
            return MotionPrior(scaled_homography(fit.homography, factor),
                               factor * (fit.residual + 1.0), "coarse")
        if result.stop_reason in ("deadline", "cancelled"):
            break
    return None


#: The coarse pass tries these camera rotations (deg) in turn until one gives a motion: the
#: patches tolerate about 10 degrees, so these cover +-37.
COARSE_ROTATIONS = (0.0, 15.0, -15.0, 30.0, -30.0)


def _rotation_about(centre: np.ndarray, degrees: float) -> np.ndarray:
    """(3, 3): a rotation by ``degrees`` about ``centre`` (x, y px), as cv2 draws them."""
    return np.vstack([cv2.getRotationMatrix2D((float(centre[0]), float(centre[1])),
                                              degrees, 1.0), [0.0, 0.0, 1.0]])


def match_images(image1: np.ndarray, image2: np.ndarray, settings: dict | None = None, *,
                 config: PipelineConfig | None = None) -> PairResult:
    """Match two images as the node matches two consecutive frames.

    Parameters
    ----------
    image1, image2 : (H, W) or (H, W, 3|4) array
        Gray, BGR or BGRA (OpenCV's channel order), uint8, uint16 or float32, of one size;
        converted as the node converts frames (:func:`dac_ros.image_codec.decoded_to_gray`:
        luma, 16-bit data by ``image.bit_depth``).
    settings : dict, optional
        Flat settings by name (``{"susan.max_features": 300}``, see
        :data:`dac_ros.config.SETTINGS`); or pass a ready ``config``.

    Returns
    -------
    PairResult
        Keypoints of both images ((N, 2) float32 px, x = column, y = row), the matches and
        DAC's occlusion maps.

    Raises
    ------
    ValueError
        Images of different sizes or unsupported arrays, or an invalid setting.
    """
    from .image_codec import decoded_to_gray

    config = config or pipeline_config(settings)
    gray1, gray2 = (decoded_to_gray(np.asarray(image), bit_depth=config.decode.bit_depth)
                    for image in (image1, image2))
    if gray1.shape != gray2.shape:
        raise ValueError(f"images differ in size: {gray1.shape[1]}x{gray1.shape[0]} and "
                         f"{gray2.shape[1]}x{gray2.shape[0]}")
    matcher = FrameMatcher(config)
    matcher.process(gray1)
    return matcher.process(gray2)


def warm_up(config: PipelineConfig | None = None) -> float:
    """Run the pipeline once on a small textured pair so that the numba kernels are compiled
    (or loaded from their cache) before the first real frame. Returns the seconds it took."""
    start = time.perf_counter()
    rng = np.random.default_rng(0)
    texture = (rng.random((96, 128)) > 0.5).astype(np.uint8) * 200 + 20
    texture = np.kron(texture[:24, :32], np.ones((4, 4), np.uint8))
    matcher = FrameMatcher(config)
    matcher.process(texture, 0)
    matcher.process(np.roll(texture, 1, axis=1), 33_000_000)
    return time.perf_counter() - start
