"""Frame-to-frame matching: SUSAN + attributes + DAC on each pair of consecutive frames.

:class:`FrameMatcher` keeps the previous frame's features and raw attribute vectors, so every
frame is detected and described exactly once. For each new frame it returns a
:class:`PairResult` (or ``None`` for the first frame after a reset). No ROS here: the node,
the bag tool and the CLI all call this.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import replace
from typing import Any, Protocol

import numpy as np

from . import susan
from .budget import OverBudget, check
from .coarse import (
    COARSE_MIN_SIDE,
    coarse_frame,
    coarse_motion,
    downscaled,
)
from .config import PipelineConfig, pipeline_config
from .dac import DacResult
from .frames import (
    THRESHOLD_WINDOW,
    TRACK_ID_STRIDE,
    Frame,
    FrameDetection,
    PairResult,
    available_cores,
    carried_on,
    checked_frame,
    detect_frame,
    frame_attributes,
    new_track_ids,
    pipeline_threads,
)
from .image_codec import short_repr
from .kernels.neighbours import local_median
from .kernels.patch_halves import half_correlations_of
from .kernels.susan_kernels import spaced
from .motion_memory import MotionMemory
from .pair_matching import (
    coherence_checked,
    edge_checked,
    match_pair,
    parallax_checked,
    refined,
)
from .prior import MotionPrior
from .tracks import Alignment, AlignmentBasis, aligned_rescue
from .visibility import VISIBLE_NCC, pair_states

__all__ = [
    "COARSE_MIN_SIDE",
    "THRESHOLD_WINDOW",
    "TRACK_ID_STRIDE",
    "FrameDetection",
    "FrameMatcher",
    "PairResult",
    "available_cores",
    "coarse_motion",
    "depends_on_history",
    "detect_frame",
    "downscaled",
    "match_images",
    "new_track_ids",
    "pipeline_threads",
    "warm_up",
]

#: With ``max_time_gap`` 0 the limit follows the camera: this many median frame intervals ...
AUTO_GAP_PERIODS = 10.0
#: ... but never less than this, s (jitter of fast cameras is not a time jump) ...
AUTO_GAP_MIN = 1.0
#: ... over the intervals of this many recent frames (until then, no limit).
INTERVAL_WINDOW = 30


class DetectsAhead(Protocol):
    """What detects a frame in another process for :meth:`FrameMatcher.detect_ahead`
    (:class:`~dac_ros.detection_worker.DetectionWorker`, which the core does not import).
    """

    def detect(
        self,
        gray: np.ndarray,
        config: Any,
        window: list[float] | None,
        budget: float | None = None,
        ahead: dict[str, Any] | None = None,
    ) -> Any: ...


def depends_on_history(config: PipelineConfig) -> bool:
    """Whether a pair's result depends on every frame before it, not only on the two frames
    and the frame intervals: with the stream prior (the previous pair's motion) or the track
    rescue (the tracks seen so far). A run cut into pieces then differs from a whole run.
    """
    return config.prior.mode == "stream" or config.rescue_alignment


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
        self._previous: Frame | None = None
        self._sequence = 0
        self._reset_pending = False
        self._intervals: deque[float] = deque(maxlen=INTERVAL_WINDOW)
        self._thresholds: deque[float] = deque(maxlen=THRESHOLD_WINDOW)
        self.last_reset_reason: str | None = None
        self.resets_in_a_row = 0
        self._last_stamp_ns: int | None = None  # of the newest frame seen, processed or not
        self._memory = MotionMemory()  # the recent pairs' motion, for the next pair's priors
        # detect_ahead may run on another thread: it reads the threshold window under this
        self._threshold_lock = threading.Lock()
        self._last_booked: np.ndarray | None = None  # the frame whose threshold entered last
        # the last frame's basis for the next one's alignment, and that frame's array (same lock)
        self._basis: AlignmentBasis | None = None
        self._basis_frame: np.ndarray | None = None
        #: Detections done ahead that :meth:`process` used, and those it had to redo; track
        #: rescues (alignments) done ahead that it used.
        self.detections_used = 0
        self.detections_redone = 0
        self.rescues_used = 0

    def set_config(self, config: PipelineConfig) -> bool:
        """Use new settings from the next frame on; detection settings force a reset, since
        features detected differently are not comparable. Returns whether it reset.
        """
        structural = (
            config.detector != self.config.detector or config.attributes != self.config.attributes
        )
        self.config = config
        if structural and self._previous is not None:
            self.reset("detection settings changed")
            return True
        return False

    def skip(self, stamp_ns: int | None) -> None:
        """Book a frame of the stream that is not processed (the node dropped it, or it ran
        over its time budget): the time-jump check and the frame intervals then follow the
        camera, so the gap to the next processed frame is not taken for a jump in time.
        """
        if stamp_ns is None or self._previous is None:
            return
        last = self._last_stamp_ns
        if last is not None and stamp_ns > last:
            self._intervals.append((stamp_ns - last) / 1e9)
            self._last_stamp_ns = stamp_ns

    def reset(self, reason: str = "requested") -> None:
        """Forget the previous frame, its tracks and motion; the next pair says why (``reason``)."""
        self._previous = None
        self._memory.clear()
        with self._threshold_lock:
            self._thresholds.clear()
            self._basis = self._basis_frame = None
        self._reset_pending = True
        self.last_reset_reason = reason

    @property
    def has_previous(self) -> bool:
        """Whether a frame is kept to match the next one against."""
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

    def _reset_reason(
        self, gray_shape: tuple[int, ...], stamp_ns: int | None, source: str | None
    ) -> str | None:
        previous = self._previous
        if previous is None:
            return None
        if gray_shape != previous.gray_shape:
            return (
                f"frame size changed from {previous.gray_shape[1]}x{previous.gray_shape[0]}"
                f" to {gray_shape[1]}x{gray_shape[0]}"
            )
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

    def detect_ahead(
        self,
        gray: np.ndarray,
        *,
        after: FrameDetection | None = None,
        deadline: float | None = None,
        worker: DetectsAhead | None = None,
        stamp_ns: int | None = None,
        gyro_homography: np.ndarray | None = None,
    ) -> FrameDetection:
        """The detection :meth:`process` would do on ``gray`` if it came next, or next after
        the frame of ``after`` (see :class:`FrameDetection`); pass it to :meth:`process` with
        the same array. With the track rescue's alignment (on corners) the alignment is done
        too, from ``after``'s frame, for a frame stamped ``stamp_ns`` with
        ``gyro_homography``: pass ``process`` the same ones, else it aligns again.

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
        gray = checked_frame(gray)
        config = self.config
        window = None
        with self._threshold_lock:
            # the matcher's own basis once it has done after's frame, else after's
            own = after is None or after.gray is self._basis_frame
            basis = self._basis if own or after is None else after.basis
            if config.detector.adapts_threshold:
                window = list(self._thresholds)
                pending = after is not None and after.gray is not self._last_booked
                if pending and after is not None and after.own_threshold is not None:
                    window.append(after.own_threshold)
        ahead: dict[str, Any] = {
            "rescue": rescues_ahead(config),
            "basis": basis,
            "stamp_ns": stamp_ns,
            "gyro_homography": gyro_homography,
        }
        if worker is None:
            return detect_frame(gray, config, window, deadline, **ahead)
        budget = None if deadline is None else deadline - time.perf_counter()
        detection = worker.detect(gray, config, window, budget, ahead)
        own_basis = detection.basis
        if own_basis is not None:  # (the worker does not send the frame back)
            own_basis = own_basis._replace(gray=gray.copy())
        return replace(detection, basis=own_basis, rescued_from=basis)

    def process(
        self,
        gray: np.ndarray,
        stamp_ns: int | None = None,
        *,
        source: str | None = None,
        deadline: float | None = None,
        cancel: Callable[[], bool] | None = None,
        sequence: int | None = None,
        describe: bool = True,
        detection: FrameDetection | None = None,
        gyro_homography: np.ndarray | None = None,
    ) -> PairResult | None:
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
            no pair; a frame described after it gives no pair either. ``dac_ros.bags.batch`` replays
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
            previous pair's motion (:meth:`~dac_ros.motion_memory.MotionMemory.gyro_prior`);
            checked like any prior.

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
        gray = checked_frame(gray)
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
        with self._threshold_lock:
            basis = self._basis, self._basis_frame
        try:
            return self._describe_and_match(
                gray,
                stamp_ns,
                source,
                number,
                describe,
                deadline,
                cancel,
                start,
                detection,
                gyro_homography,
            )
        except OverBudget:
            self._previous = previous  # the frame is skipped: the next one matches previous
            with self._threshold_lock:
                self._basis, self._basis_frame = basis
            raise

    def _describe_and_match(
        self,
        gray: np.ndarray,
        stamp_ns: int | None,
        source: str | None,
        number: int,
        describe: bool,
        deadline: float | None,
        cancel: Callable[[], bool] | None,
        start: float,
        detection: FrameDetection | None,
        gyro_homography: np.ndarray | None,
    ) -> PairResult | None:
        """:meth:`process`'s steps once the frame is accepted: detect (with the threshold
        window and the track rescue), describe, keep the frame, and match it against the
        previous one (with its prior), then refine and carry the tracks on.
        """
        if detection is not None and detection.detector != self.config.detector:
            self.detections_redone += 1  # made with other settings
            detection = None
        current, alignment, times = self._described(
            gray, stamp_ns, source, number, describe, deadline, detection, gyro_homography
        )
        times["start"] = start
        previous, self._previous = self._previous, current
        if previous is None:
            return None
        if current.features is None or previous.features is None:  # a replayed frame
            self._reset_pending = False  # as the pair a full run returns here would
            return None
        return self._matched(
            previous, current, gray, stamp_ns, deadline, cancel, gyro_homography, alignment, times
        )

    def _described(
        self,
        gray: np.ndarray,
        stamp_ns: int | None,
        source: str | None,
        number: int,
        describe: bool,
        deadline: float | None,
        detection: FrameDetection | None,
        gyro_homography: np.ndarray | None,
    ) -> tuple[Frame, Alignment | None, dict[str, Any]]:
        """The frame as the matcher keeps it (detected, with the track rescue, and described
        when ``describe``), the rescue's alignment, and when detection and description ended
        (``time.perf_counter()``; "ahead": the detection done ahead, s, if it was used).
        """
        features, used_ahead, alignment, ahead_rescue = self._detect(
            gray, stamp_ns, describe, detection, deadline, gyro_homography
        )
        detected = time.perf_counter()
        aligned_attributes = None
        if ahead_rescue is not None and ahead_rescue.attributes is not None:
            attributes = ahead_rescue.attributes  # (of these features: the rescue's)
            aligned_attributes = ahead_rescue.aligned_attributes
        elif describe and features is not None:
            attributes, aligned_attributes = frame_attributes(
                gray, features, alignment, self.config, deadline
            )
        else:
            attributes = None
        described = time.perf_counter()
        current = self._new_frame(
            gray,
            features,
            attributes,
            stamp_ns,
            number,
            source,
            detection if describe else None,
            describe,
        )
        if aligned_attributes is not None:
            current = replace(current, aligned_attributes=aligned_attributes)
        ahead = detection.seconds if used_ahead and detection is not None else 0.0
        return current, alignment, {"detected": detected, "described": described, "ahead": ahead}

    def _matched(
        self,
        previous: Frame,
        current: Frame,
        gray: np.ndarray,
        stamp_ns: int | None,
        deadline: float | None,
        cancel: Callable[[], bool] | None,
        gyro_homography: np.ndarray | None,
        alignment: Alignment | None,
        times: dict[str, Any],
    ) -> PairResult:
        """The pair of ``previous`` and ``current``: matched under its prior, checked for
        parallax, refined, the tracks carried on (``times``: :meth:`_described`'s, and the
        frame's "start").
        """
        result, prior, rejected = match_pair(
            previous,
            current,
            gray,
            stamp_ns,
            self.config,
            self._memory,
            deadline=deadline,
            cancel=cancel,
            gyro_homography=gyro_homography,
            alignment=alignment,
        )
        matched = result.matches
        result, checked_out = parallax_checked(
            result, previous, current, gray, alignment, prior, self.config
        )
        result, incoherent = coherence_checked(result, previous, current, self.config)
        result, straddling = edge_checked(
            result,
            previous,
            current,
            gray,
            self.config,
            None if alignment is None else alignment.placed,
        )
        result, refined_out = refined(result, previous, current, self.config)
        refined_out += checked_out + incoherent + straddling
        current = carried_on(result, previous, current)
        self._previous = current
        done = time.perf_counter()
        reset_before, self._reset_pending = self._reset_pending, False
        timings_ms = {
            "detect": 1e3 * (times["detected"] - times["start"]),
            "attributes": 1e3 * (times["described"] - times["detected"]),
            "match": 1e3 * (done - times["described"]),
            "total": 1e3 * (done - times["start"]),
            "detect_ahead": 1e3 * times["ahead"],
        }
        gyro_placed = (
            gyro_homography is not None
            and alignment is not None
            and len(alignment.found) > 0
            and prior is not None
            and prior.source != "gyro"
        )
        return _pair_result(
            previous,
            current,
            result,
            gray.shape,
            reset_before,
            refined_out,
            prior,
            rejected,
            timings_ms,
            seeds=("gyro",) if gyro_placed else (),
            visible_ncc=self.config.visible_ncc,
            dropped=_dropped(matched, result.matches),
            placements=None if alignment is None else alignment.placed,
        )

    def _detect(
        self,
        gray: np.ndarray,
        stamp_ns: int | None,
        describe: bool,
        detection: FrameDetection | None,
        deadline: float | None,
        gyro_homography: np.ndarray | None,
    ) -> tuple[susan.SusanFeatures | None, bool, Alignment | None, FrameDetection | None]:
        """The frame's features (None when not ``describe``; the automatic threshold's window
        is booked either way), whether ``detection`` (done ahead) gave them, the rescue's
        alignment, and ``detection`` if its rescue was used (then its attributes are these
        features'): SUSAN at the window's threshold, then the track rescue from the frame
        before's basis.
        """
        detector = self.config.detector
        threshold = None
        if detection is not None:
            smoothed = detection.smoothed
        elif describe or detector.adapts_threshold:
            smoothed = detector.presmoothed(gray)  # once per frame, for all that follows
            check(deadline, "pre-smoothing")
        if detector.adapts_threshold:
            own = detection.own_threshold if detection is not None else None
            if own is None:
                own = detector.threshold_for(smoothed, presmoothed=True)
            with self._threshold_lock:
                self._thresholds.append(own)
                self._last_booked = gray
                threshold = float(np.median(self._thresholds))
        if not describe:
            with self._threshold_lock:
                self._basis, self._basis_frame = None, gray
            return None, False, None, None
        used_ahead = detection is not None and detection.threshold == threshold
        if detection is not None and used_ahead:
            features = detection.features
            self.detections_used += 1
        else:
            self.detections_redone += detection is not None
            features = detector.detect(smoothed, t=threshold, presmoothed=True, deadline=deadline)
        basis = self._basis if self._previous is not None else None
        if (
            used_ahead
            and detection is not None
            and detection.rescued is not None
            and detection.rescued_from is basis
            and detection.config == self.config
            and _same_homography(detection.gyro_homography, gyro_homography)
            and detection.stamp_ns == stamp_ns
        ):
            features, basis, alignment = detection.rescued, detection.basis, detection.alignment
            ahead_rescue = detection
            self.rescues_used += 1
        else:
            ahead_rescue = None
            features, basis, alignment = aligned_rescue(
                gray,
                smoothed,
                features,
                basis,
                self.config,
                stamp_ns=stamp_ns,
                gyro_homography=gyro_homography,
                deadline=deadline,
            )
        check(deadline, "track rescue")
        with self._threshold_lock:
            self._basis, self._basis_frame = basis, gray
        return features, used_ahead, alignment, ahead_rescue

    def _new_frame(
        self,
        gray: np.ndarray,
        features: susan.SusanFeatures | None,
        attributes: np.ndarray | None,
        stamp_ns: int | None,
        number: int,
        source: str | None,
        detection: FrameDetection | None,
        describe: bool,
    ) -> Frame:
        """The frame as the matcher keeps it: its coarse level (for the coarse pass; the one
        ``detection`` made, if of this level), each feature starting a track of its own.
        """
        coarse = None
        if describe:
            ahead = (
                detection is not None
                and detection.coarse is not None
                and detection.coarse_level == self.config.prior.coarse_level
            )
            coarse = detection.coarse if detection is not None and ahead else None
            if coarse is None:
                coarse = self._coarse_level(gray)
        frame = Frame(
            gray.shape,
            features,
            attributes,
            stamp_ns,
            number,
            source,
            coarse=coarse,
            gray=gray.copy() if describe else None,
        )
        if features is not None:
            frame = replace(
                frame,
                track_ids=new_track_ids(number, len(features)),
                track_lengths=np.ones(len(features), np.uint32),
            )
        return frame

    def _coarse_level(self, gray: np.ndarray) -> np.ndarray | None:
        return coarse_frame(gray, self.config.prior)


def rescues_ahead(config: PipelineConfig) -> bool:
    """Whether a frame's track rescue can be done with its detection, ahead of the pair
    before: with the alignment, on corners (the rescue reads only the frame before's basis).
    """
    return config.rescue_alignment and config.detector.places_features


def _same_homography(a: np.ndarray | None, b: np.ndarray | None) -> bool:
    if a is None or b is None:
        return a is None and b is None
    return bool(np.array_equal(np.asarray(a), np.asarray(b)))


def _dropped(made: np.ndarray, kept: np.ndarray) -> np.ndarray:
    """(K, 2) the rows of ``made`` (M, 2) matches that are not in ``kept`` (each i once in
    both: the checks only remove matches).
    """
    return made[~np.isin(made[:, 0], kept[:, 0])]


def _pair_result(
    previous: Frame,
    current: Frame,
    result: DacResult,
    shape: tuple[int, ...],
    reset_before: bool,
    refined_out: int,
    prior: MotionPrior | None,
    rejected: int,
    timings_ms: dict[str, float],
    seeds: tuple[str, ...] = (),
    visible_ncc: float = VISIBLE_NCC,
    dropped: np.ndarray | None = None,
    placements: np.ndarray | None = None,
) -> PairResult:
    """The pair as :meth:`FrameMatcher.process` returns it, with its occlusion maps
    (:func:`~dac_ros.visibility.pair_states`; ``dropped``: DAC's matches the checks dropped)
    and the track rescue's ``placements`` ((P, 2) int64; None: none).
    """
    assert previous.gray is not None and current.gray is not None  # described frames
    states1, states2 = pair_states(
        previous.gray,
        current.gray,
        previous.xy,
        current.xy,
        result.matches,
        result.occluded1,
        result.occluded2,
        visible_ncc,
        dropped,
    )
    return PairResult(
        keypoints1=previous.xy,
        keypoints2=current.xy,
        dac=result,
        stamp1_ns=previous.stamp_ns,
        stamp2_ns=current.stamp_ns,
        sequence1=previous.sequence,
        sequence2=current.sequence,
        image_size=(shape[1], shape[0]),
        reset_before=reset_before,
        refined_out=refined_out,
        thresholds=(previous.described()[0].threshold, current.described()[0].threshold),
        track_ids1=previous.track_ids,
        track_ids2=current.track_ids,
        track_lengths2=current.track_lengths,
        prior=prior.source if prior is not None else "none",
        priors_rejected=rejected,
        timings_ms=timings_ms,
        seeds=seeds,
        states1=states1,
        states2=states2,
        placements=np.zeros((0, 2), np.int64) if placements is None else placements,
    )


def match_images(
    image1: np.ndarray,
    image2: np.ndarray,
    settings: dict[str, Any] | None = None,
    *,
    config: PipelineConfig | None = None,
) -> PairResult:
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
    gray1, gray2 = (
        decoded_to_gray(np.asarray(image), bit_depth=config.decode.bit_depth)
        for image in (image1, image2)
    )
    if gray1.shape != gray2.shape:
        raise ValueError(
            f"images differ in size: {gray1.shape[1]}x{gray1.shape[0]} and "
            f"{gray2.shape[1]}x{gray2.shape[0]}"
        )
    matcher = FrameMatcher(config)
    matcher.process(gray1)
    pair = matcher.process(gray2)
    assert pair is not None  # two frames of one size, no stamps: never a reset between
    return pair


def warm_up(
    config: PipelineConfig | None = None, progress: Callable[[str], None] | None = None
) -> float:
    """Run the pipeline once on a small textured pair so that the numba kernels are compiled
    (or loaded from their cache) before the first real frame. Returns the seconds it took.
    ``progress`` is called with the name of each step done (faint texture, strong texture,
    parallax medians, feature spacing, half neighbourhoods).
    """
    start = time.perf_counter()
    rng = np.random.default_rng(0)
    blocks = np.kron(rng.random((24, 32)) > 0.5, np.ones((4, 4), np.uint8)).astype(np.uint8)
    # a faint and a strong contrast: SUSAN's automatic threshold (about 6 and 32) takes the
    # vector kernel's look-up on the first, the scalar kernel on the second
    for step, texture in (
        ("faint texture", blocks * 40 + 100),
        ("strong texture", blocks * 200 + 20),
    ):
        matcher = FrameMatcher(config)
        matcher.process(texture, 0)
        matcher.process(np.roll(texture, 1, axis=1), 33_000_000)
        if progress is not None:
            progress(step)
    # the parallax field's neighbour medians (a pair that shows depth, e.g. stereo)
    local_median(np.zeros((1, 2)), np.zeros((2, 2)), np.zeros((2, 2)), 1, 1.0, True)
    if progress is not None:
        progress("parallax medians")
    # SUSAN's spacing (susan.min_distance > 0): else its first frame compiles it, over budget
    spaced(np.zeros((1, 2), np.int64), np.zeros(1, np.int64), 1.0, -1)
    if progress is not None:
        progress("feature spacing")
    # the half neighbourhoods' correlations (refine.edge_asymmetry, the occlusion maps' edges)
    half_correlations_of(np.zeros((1, 3, 3)), np.zeros((1, 3, 3)))
    if progress is not None:
        progress("half neighbourhoods")
    return time.perf_counter() - start
