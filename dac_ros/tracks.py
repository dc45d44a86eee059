"""Tracks from pair to pair: each matched feature continues its partner's track, and features
of tracks the detector lost are placed where the tracks are found again (the rescue).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import cv2
import numpy as np

from . import susan
from .budget import check
from .coarse import searched_motion
from .config import PipelineConfig
from .detector import Detector
from .kernels.susan_kernels import near_any, spaced_after
from .prior import MotionFit, MotionPrior, PriorConfig, fit_motion, transformed
from .tuning import RescueConfig

#: The rescue's settings when none are given: ``rescue.*``.
DEFAULT_RESCUE = RescueConfig()
#: Points aligned between two checks of the frame's deadline (a frame of 1000 features is one
#: block: the pyramids are built once; 20 000 features at 4K are 10 blocks of 50-100 ms).
ALIGNMENT_BLOCK = 2048
_ALIGNMENT_STOP = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 20, 0.03)


class Alignment(NamedTuple):
    """Where the rescue's alignment found the previous frame's features: ``origins`` (M, 2)
    px in the previous frame, ``found`` (M, 2) px in this one (only those found), and
    ``motion``, the homography most of them agree on (:func:`~dac_ros.prior.fit_motion` with
    the ``prior.fit_*`` settings; None: no fit, or ``prior.mode`` is not "stream");
    ``coarse_searched``: the coarse pass ran on the pair (where nothing predicted the motion),
    and ``coarse`` is what it found (None: no motion); ``placed`` (P, 2) int64 ``(i, j)``:
    the previous frame's feature i (``basis.xy[i]``) is this frame's feature j (the
    features :func:`aligned_rescue` returns), placed where it was found (None: nothing
    placed, no rescue).
    """

    origins: np.ndarray
    found: np.ndarray
    motion: MotionFit | None = None
    coarse_searched: bool = False
    coarse: MotionPrior | None = None
    placed: np.ndarray | None = None


class AlignmentBasis(NamedTuple):
    """What the next frame's alignment takes from a frame, all known once the frame's own
    rescue is done: nothing of DAC's matches, so the next frame can be aligned (in the
    detection worker) while DAC matches this one.

    ``gray`` (H, W) uint8, the frame (a copy); ``xy`` (N, 2) float64 px, its features;
    ``ages`` (N,) uint32, the frames in a row each feature was found by the alignment, plus
    one (1: detected in this frame); ``displacement`` (N, 2) px, from where it was found from
    (0 for detections); ``motion`` (3, 3), the alignment's homography into this frame (None:
    none), over ``interval_s`` s of stamps (None: unknown); ``stamp_ns`` the frame's stamp;
    ``gyro`` the gyro's homography of that motion (None: none).
    """

    gray: np.ndarray
    xy: np.ndarray
    ages: np.ndarray
    displacement: np.ndarray
    motion: np.ndarray | None = None
    interval_s: float | None = None
    stamp_ns: int | None = None
    gyro: np.ndarray | None = None


def aligned_rescue(
    gray: np.ndarray,
    smoothed: np.ndarray,
    features: susan.SusanFeatures,
    basis: AlignmentBasis | None,
    config: PipelineConfig,
    *,
    stamp_ns: int | None = None,
    gyro_homography: np.ndarray | None = None,
    deadline: float | None = None,
) -> tuple[susan.SusanFeatures, AlignmentBasis | None, Alignment | None]:
    """The frame's detected ``features`` with the features of the frame before (``basis``:
    its :class:`AlignmentBasis`; None: no frame before) found again by the alignment
    (``config.rescue_alignment``), this frame's basis for the next one (None without the
    alignment), and where the alignment found them (None without a basis).

    Every feature of ``basis``, the longest found first (``ages``), is expected where
    :func:`predicted_motions` puts it, else at its position plus its last ``displacement``
    (no motion predicted: a sample of ``rescue.search_probe`` searched with
    ``rescue.search_window`` and ``search_levels``, the rest first started where the motion
    the sample agrees on puts them);
    its neighbourhood is aligned to this frame from there (:func:`aligned_positions`, with
    ``rescue.window``; those not found are aligned again from the next prediction, with
    ``rescue.retry_window``, so a wrong gyro does not lose the tracks; those still not found,
    once more from where the homography the found ones agree on puts them, where that is a new
    start: ``rescue.retry_same_px``; the settings are ``config.rescue``). Where they agree
    on none (no prediction and a motion beyond the pyramid's reach, or a wrong one;
    ``prior.mode`` stream), the coarse pass's motion
    (:func:`~dac_ros.coarse.searched_motion`, whatever the turn and shift) is the start of
    those not found. With nothing predicted, these last alignments run in this frame warped
    back by the motion (:func:`aligned_through`): the windows only shift, so a turn beyond
    about 10 degrees would lose them. A feature is placed where it lands, described by the
    detector there (:meth:`~dac_ros.detector.Detector.features_at`), unless one placed
    before is within ``rescue.spacing_px``; a detection that close to a placed feature is
    dropped as the same corner (its track goes on at the aligned position, without the
    detector's jitter). So a track in view does not depend on the detector finding its
    corner again; DAC matches the placed features like any other, and their attributes
    decide.

    The placed features come after the detections and take the places of the weakest ones,
    so the frame keeps at most ``max_features`` features. ``gray`` is the frame, ``smoothed``
    the frame as the detector reads it (``detector.presmoothed``); the alignment reads ``gray`` and
    ``basis.gray``, unsmoothed (smoothed frames align worse: on ``bench/quality.py``'s pairs
    12-57 % of the positions within 1 px of the truth, against 83-92 %). A function of its
    arguments only, so it runs in any process (:func:`~dac_ros.frames.detect_frame`).
    """
    detector = config.detector
    if not config.rescue_alignment or not detector.places_features:
        return features, None, None
    interval = None
    if basis is not None and basis.stamp_ns is not None and stamp_ns is not None:
        interval = (stamp_ns - basis.stamp_ns) / 1e9
    gyro = None if gyro_homography is None else _normalised(gyro_homography, "gyro_homography")
    if basis is None or not len(basis.xy):
        own = AlignmentBasis(
            gray.copy(),
            features.xy.astype(np.float64),
            np.ones(len(features), np.uint32),
            np.zeros((len(features), 2)),
            stamp_ns=stamp_ns,
            gyro=gyro,
            interval_s=interval,
        )
        nothing_found = Alignment(np.zeros((0, 2)), np.zeros((0, 2)))
        return features, own, None if basis is None else nothing_found
    check(deadline, "track rescue")
    longest_first = np.argsort(-basis.ages.astype(np.int64), kind="stable")
    search = _Search(basis.gray, gray, basis.xy[longest_first], config, deadline)
    motions = predicted_motions(basis, config.prior, stamp_ns, gyro)
    predictions = [transformed(motion, search.origins) for motion in motions]
    predictions.append(search.origins + basis.displacement[longest_first])
    deferred = search.from_predictions(predictions, len(motions))
    check(deadline, "track rescue")
    fit, coarse_searched, coarse = None, False, None
    if config.prior.mode == "stream":
        fit, coarse_searched, coarse = search.from_the_motion(predictions, deferred)
    if fit is not None:
        search.from_the_fit(fit, predictions, predicted=bool(motions))
    check(deadline, "track rescue")
    known = np.flatnonzero(np.all(np.isfinite(search.found), axis=1))
    features, ages, displacement, placed = _placed(
        features, smoothed, detector, search, known, basis.ages[longest_first], config.rescue
    )
    detected = len(features) - len(placed)
    alignment = Alignment(
        search.origins[known],
        search.found[known],
        fit,
        coarse_searched,
        coarse,
        np.column_stack([longest_first[placed], detected + np.arange(len(placed))]),
    )
    own = AlignmentBasis(
        gray.copy(),
        features.xy.astype(np.float64),
        ages,
        displacement,
        None if fit is None else fit.homography,
        interval,
        stamp_ns,
        gyro,
    )
    return features, own, alignment


def _placed(
    features: susan.SusanFeatures,
    smoothed: np.ndarray,
    detector: Detector,
    search: _Search,
    known: np.ndarray,
    ages: np.ndarray,
    rescue: RescueConfig,
) -> tuple[susan.SusanFeatures, np.ndarray, np.ndarray, np.ndarray]:
    """The frame's features with those ``search`` found (``known``: their indices) placed:
    each inside the detector's border and ``rescue.spacing_px`` from one placed before,
    a detection that close dropped as the same corner, the placed ones after the detections
    in the places of the weakest; with each feature's age (``ages``: the origins' tracks,
    + 1 once placed; 1 for a detection) and displacement (0 for a detection), px; and the
    indices into ``search.origins`` of those placed, in their order at the end.
    """
    origins, found = search.origins, search.found
    placed = known[detector.inside(found[known], smoothed.shape)]
    placed = placed[spaced_after(found[placed], 0, rescue.spacing_px)]
    same_corner = near_any(features.xy.astype(np.float64), found[placed], rescue.spacing_px)
    features = features.take(~same_corner)
    limit = detector.max_features
    if limit is not None:
        placed = placed[:limit]
        features = features.take(slice(0, max(0, limit - len(placed))))
    extra = detector.features_at(smoothed, found[placed], features.threshold)
    features = susan.concatenate(features, extra)
    detected = len(features) - len(placed)
    ages = np.concatenate([np.ones(detected, np.uint32), ages[placed] + np.uint32(1)])
    displacement = np.concatenate([np.zeros((detected, 2)), found[placed] - origins[placed]])
    return features, ages, displacement, placed


#: The wide search's rest, put off for the coarse pass: (indices, starts (K, 2) px, how).
_Deferred = tuple[np.ndarray, np.ndarray, dict[str, Any]]


class _Search:
    """The rescue's alignments of ``origins`` (M, 2) px of ``gray1`` into ``gray2``, step by
    step: ``found`` (M, 2) px holds where each was found (NaN: not yet), each step aligning
    those still lost.
    """

    def __init__(
        self,
        gray1: np.ndarray,
        gray2: np.ndarray,
        origins: np.ndarray,
        config: PipelineConfig,
        deadline: float | None,
    ) -> None:
        self.gray1, self.gray2, self.origins = gray1, gray2, origins
        self.config, self.deadline = config, deadline
        self.rescue = rescue = config.rescue
        checked = {"round_trip_px": rescue.round_trip_px, "check_levels": rescue.check_levels}
        self.predicted, self.retried, self.searched = (
            how | checked for how in (rescue.predicted, rescue.retried, rescue.searched)
        )
        self.found = np.full_like(origins, np.nan)
        #: The wide search's rest, left to :meth:`from_the_fit` when the probe's placements
        #: fitted a motion: (indices, starts (K, 2) px, how), as :data:`_Deferred`.
        self.rest: _Deferred | None = None

    def lost(self) -> np.ndarray:
        """Indices of the origins not found yet."""
        return np.flatnonzero(np.isnan(self.found[:, 0]))

    def align(self, index: np.ndarray, start: np.ndarray, how: dict[str, Any]) -> None:
        """Align ``origins[index]`` from ``start`` (len(index), 2) px: aligned_positions."""
        self.found[index] = aligned_positions(
            self.gray1, self.gray2, self.origins[index], start, **how, deadline=self.deadline
        )

    def align_through(self, index: np.ndarray, homography: np.ndarray) -> None:
        """Align ``origins[index]`` in ``gray2`` warped back by ``homography``
        (:func:`aligned_through`).
        """
        self.found[index] = aligned_through(
            self.gray1, self.gray2, self.origins[index], homography, self.retried, self.deadline
        )

    def fitted(self) -> MotionFit | None:
        return _fitted(self.origins, self.found, self.config)

    def from_predictions(self, predictions: list[np.ndarray], motions: int) -> _Deferred | None:
        """Each lost origin aligned from each prediction in turn (the first ``motions`` are
        predicted motions, the last the displacement ahead). The wide search (nothing predicted
        the motion) aligns a sample (``rescue.search_probe``) first: where the sample's
        placements fit a motion, the rest (:attr:`rest`) is left to :meth:`from_the_fit`,
        which starts it where that motion puts it (one pyramid level instead of
        ``search_levels``, and the points found there are not searched again); where they fit
        none, the rest is deferred to the coarse pass and returned as ``(index, start, how)``;
        else None.
        """
        deferred = None
        for k, prediction in enumerate(predictions):
            lost = np.flatnonzero(
                np.isnan(self.found[:, 0]) & np.all(np.isfinite(prediction), axis=1)
            )
            # the last prediction (no motion) searches wider, unless a motion found most
            # features already: those left are mostly hidden or changed, and a wider window
            # passes wrong ones
            unknown = k == motions and len(lost) > self.rescue.search_share * len(self.origins)
            how = self.searched if unknown else self.retried if k else self.predicted
            sample = self.rescue.search_probe
            if unknown and self.config.prior.mode == "stream" and len(lost) > 2 * sample:
                # a sample first: where its placements fit no motion, neither will the rest's
                # (the coarse pass comes next); each point is aligned on its own, so a split
                # changes no position
                probe = lost[:: len(lost) // sample]
                self.align(probe, prediction[probe], how)
                lost = np.setdiff1d(lost, probe)
                if self.fitted() is None:
                    deferred = lost, prediction[lost], how
                else:  # from_the_fit starts the rest where the probe's motion puts them
                    self.rest = lost, prediction[lost], how
                continue
            self.align(lost, prediction[lost], how)
        return deferred

    def from_the_motion(
        self, predictions: list[np.ndarray], deferred: _Deferred | None
    ) -> tuple[MotionFit | None, bool, MotionPrior | None]:
        """``prior.mode`` stream: the motion the found ones agree on, or where they agree on
        none (nothing predicted it, or not within the pyramid's reach), the coarse pass's
        (whatever the turn and shift), the lost ones aligned in ``gray2`` warped back by it
        (the windows, which only shift, need not turn); ``deferred``'s search otherwise.
        Returns (the fit or None, whether the coarse pass ran, its prior or None); the coarse
        start joins ``predictions``.
        """
        fit = None if deferred is not None else self.fitted()
        if fit is not None:
            return fit, False, None
        coarse_searched, coarse = searched_motion(
            self.gray1, self.gray2, self.config, deadline=self.deadline
        )
        if coarse is not None:
            predictions.append(transformed(coarse.homography, self.origins))
            self.align_through(self.lost(), coarse.homography)
        elif deferred is not None:  # the search's rest, as without the sample
            self.align(*deferred)
        return self.fitted(), coarse_searched, coarse

    def from_the_fit(
        self, fit: MotionFit, predictions: list[np.ndarray], *, predicted: bool
    ) -> None:
        """What the predictions missed, aligned again from where ``fit``'s motion puts it (a
        first pair's search: the features beyond its reach), unless a prediction started
        within ``rescue.retry_same_px`` of there; without a ``predicted`` motion, in ``gray2``
        warped back by it (the motion may turn the windows beyond their reach). The wide
        search's rest comes first (:meth:`_rest_of_the_search`).
        """
        warped_tried = self._rest_of_the_search(fit)
        lost = np.setdiff1d(self.lost(), warped_tried)
        start = transformed(fit.homography, self.origins[lost])
        tried = [
            np.hypot(*(start - prediction[lost]).T) < self.rescue.retry_same_px
            for prediction in predictions
        ]
        lost, start = lost[~np.any(tried, axis=0)], start[~np.any(tried, axis=0)]
        if predicted:
            self.align(lost, start, self.retried)
        else:
            self.align_through(lost, fit.homography)

    def _rest_of_the_search(self, fit: MotionFit) -> np.ndarray:
        """The wide search's rest (:attr:`rest`, left by :meth:`from_predictions`), aligned
        from where ``fit``'s motion puts it: at full resolution with the search's window where
        the motion only shifts a window (:func:`_only_shifts`; where one homography holds, the
        motion is known to a px or two there, and no pyramid level can slip), then those not
        found there with the pyramid and ``retry_window``; where it turns a window, in the
        frame warped back by it (:func:`aligned_through`); those still lost searched from
        where they were, as without the probe (parallax: the motion fits a part of the frame
        only), where the motion lands within the search's reach of there
        (``(window // 2) * 2 ** levels`` px). Returns the indices aligned in the frame warped back
        by the fit (:meth:`from_the_fit` need not try them there again).
        """
        if self.rest is None:
            return np.zeros(0, np.int64)
        index, starts, how = self.rest
        self.rest = None
        landing = transformed(fit.homography, self.origins[index])
        rescue = self.rescue
        shifted = _only_shifts(
            fit.homography, self.origins[index], rescue.search_window, rescue.shift_corner_px
        )
        self.align(index[shifted], landing[shifted], how | {"levels": 0})
        again = shifted & np.isnan(self.found[index, 0])
        self.align(index[again], landing[again], self.retried)
        turned = ~shifted & np.isnan(self.found[index, 0])
        self.align_through(index[turned], fit.homography)
        reach = (how["window"] // 2) * 2 ** how["levels"]
        lost = np.isnan(self.found[index, 0]) & (np.hypot(*(landing - starts).T) <= reach)
        self.align(index[lost], starts[lost], how)
        return index[~shifted]


def _only_shifts(
    homography: np.ndarray, points: np.ndarray, window: int, corner_px: float
) -> np.ndarray:
    """(P,) bool: at ``points`` (P, 2) px the ``homography``'s Jacobian J moves a ``window``
    px window's corners at most ``corner_px`` from where a shift puts them:
    ``(window / 2) * sqrt(2) * ||J - I||_2 <= corner_px`` (``rescue.shift_corner_px``).
    """
    h = np.asarray(homography, np.float64)
    w = points @ h[2, :2] + h[2, 2]
    with np.errstate(divide="ignore", invalid="ignore"):  # a point on H's horizon: w = 0
        p = transformed(h, points)
        jacobian = (h[:2, :2][None] - p[:, :, None] * h[2, :2][None, None, :]) / w[:, None, None]
    finite = np.all(np.isfinite(jacobian), axis=(1, 2))
    spread = np.full(len(points), np.inf)
    spread[finite] = np.linalg.norm(jacobian[finite] - np.eye(2), ord=2, axis=(1, 2))
    return (window / 2) * np.sqrt(2) * spread <= corner_px


def warped_back(gray: np.ndarray, homography: np.ndarray) -> np.ndarray:
    """``gray`` (H, W) seen in the other frame's geometry: ``out(q) = gray(H q)`` for the
    homography H (other frame px -> ``gray`` px), bilinear, 0 outside ``gray``.
    """
    return cv2.warpPerspective(
        gray,
        np.asarray(homography, np.float64),
        gray.shape[::-1],
        flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
        borderMode=cv2.BORDER_CONSTANT,
    )


def aligned_through(
    gray1: np.ndarray,
    gray2: np.ndarray,
    origins: np.ndarray,
    motion: np.ndarray,
    how: dict[str, Any],
    deadline: float | None = None,
) -> np.ndarray:
    """(M, 2) px in ``gray2``: :func:`aligned_positions` of ``origins`` (M, 2, px in
    ``gray1``) in ``gray2`` warped back by ``motion`` H (:func:`warped_back`), from the origins
    themselves, mapped forward by H; NaN where not found. The windows only shift, so this
    finds points under a turn or a scale change that ``aligned_positions`` from
    ``H origins`` misses.
    """
    found = aligned_positions(
        gray1, warped_back(gray2, motion), origins, origins, **how, deadline=deadline
    )
    return transformed(motion, found)


def _fitted(origins: np.ndarray, found: np.ndarray, config: PipelineConfig) -> MotionFit | None:
    """The homography most alignments agree on (``found``: NaN where not found), fitted with
    the ``prior.fit_*`` settings.
    """
    known = np.all(np.isfinite(found), axis=1)
    settings = config.prior
    return fit_motion(
        origins[known],
        found[known],
        threshold=settings.fit_threshold,
        min_support=settings.min_support,
        min_inlier_ratio=settings.min_inlier_ratio,
    )


def predicted_motions(
    basis: AlignmentBasis,
    settings: PriorConfig,
    stamp_ns: int | None,
    gyro: np.ndarray | None,
) -> list[np.ndarray]:
    """The (3, 3) homographies from ``basis``'s frame to the one stamped ``stamp_ns``.

    The alignment tries them in this order:

    - with a ``gyro`` homography (the camera's rotation, any ``prior.mode`` but cold):
      ``M G`` with ``M = H_basis G_basis^-1``, what the rotation did not explain of the
      motion into ``basis``'s frame (translation, mostly), or ``G`` alone without those;
    - with ``prior.mode`` stream: ``basis.motion``, once per interval of it that the new one
      spans (frames skipped make it span more; more than 4, or a shorter one, give none).

    Like the stream and gyro priors of :mod:`dac_ros.motion_memory`, but from the alignment's
    motion instead of DAC's.
    """
    stream = None
    if settings.mode == "stream" and basis.motion is not None:
        steps = 1
        if basis.interval_s and stamp_ns is not None and basis.stamp_ns is not None:
            steps = round((stamp_ns - basis.stamp_ns) / 1e9 / basis.interval_s)
        if 1 <= steps <= 4:
            stream = _normalised(np.linalg.matrix_power(basis.motion, steps))
    motions = []
    if gyro is not None and settings.mode != "cold":
        if stream is not None and basis.gyro is not None:
            gyro = _normalised(basis.motion @ np.linalg.inv(basis.gyro) @ gyro)
        motions.append(gyro)
    if stream is not None:
        motions.append(stream)
    return motions


def _normalised(homography: np.ndarray, name: str = "a homography") -> np.ndarray:
    """``homography`` (3, 3) float64 scaled to ``[2, 2] == 1``; ValueError naming it if it
    is not a finite 3 x 3 matrix.
    """
    h = np.asarray(homography, np.float64)
    if h.shape != (3, 3) or not np.all(np.isfinite(h)) or h[2, 2] == 0:
        raise ValueError(f"{name} must be a finite 3x3 matrix, got {homography!r}")
    return h / h[2, 2]


def aligned_positions(
    before: np.ndarray,
    now: np.ndarray,
    origins: np.ndarray,
    expected: np.ndarray,
    *,
    window: int = DEFAULT_RESCUE.window,
    levels: int = DEFAULT_RESCUE.levels,
    round_trip_px: float = DEFAULT_RESCUE.round_trip_px,
    check_levels: int = DEFAULT_RESCUE.check_levels,
    deadline: float | None = None,
) -> np.ndarray:
    """(N, 2) float64: where the neighbourhoods of ``origins`` (N, 2) in ``before`` are in
    ``now`` (x, y, px), NaN where not found.

    With a ``deadline`` the points are aligned :data:`ALIGNMENT_BLOCK` at a time, the
    deadline checked before each block (:class:`~dac_ros.budget.OverBudget`), so a frame of
    many features stops within a block's time; each point is aligned on its own, so the
    positions are the same.

    Pyramidal Lucas-Kanade (``cv2.calcOpticalFlowPyrLK``, a ``window`` px window, ``levels``
    pyramid levels) starting at ``expected``, then from the found position back to
    ``before``, starting at the origin (``check_levels``): a position counts when both runs
    converge and the way back lands within ``round_trip_px`` of its origin (the
    forward-backward check; defaults: :class:`~dac_ros.tuning.RescueConfig`'s). ``before``
    and ``now`` are uint8 frames of one size.
    """
    found = np.full((len(origins), 2), np.nan)
    if not len(origins):
        return found
    if deadline is not None:
        for block in range(0, len(origins), ALIGNMENT_BLOCK):
            check(deadline, "track rescue")
            part = slice(block, block + ALIGNMENT_BLOCK)
            found[part] = aligned_positions(
                before,
                now,
                origins[part],
                expected[part],
                window=window,
                levels=levels,
                round_trip_px=round_trip_px,
                check_levels=check_levels,
            )
        return found
    start = np.ascontiguousarray(origins, np.float32).reshape(-1, 1, 2)
    guess = np.ascontiguousarray(expected, np.float32).reshape(-1, 1, 2)
    forward, status = _lucas_kanade(before, now, start, guess, window, levels)
    backward, status_back = _lucas_kanade(now, before, forward, start, window, check_levels)
    round_trip = np.linalg.norm(backward.reshape(-1, 2) - start.reshape(-1, 2), axis=1)
    good = (status.ravel() == 1) & (status_back.ravel() == 1)
    good &= round_trip <= round_trip_px
    found[good] = forward.reshape(-1, 2)[good]
    return found


def _lucas_kanade(
    before: np.ndarray,
    now: np.ndarray,
    start: np.ndarray,
    guess: np.ndarray,
    window: int,
    levels: int,
) -> tuple[np.ndarray, np.ndarray]:
    """(N, 1, 2) float32 positions in ``now`` of the (N, 1, 2) ``start`` points of ``before``,
    searched from ``guess`` (not changed), and the (N, 1) status (1: converged).
    """
    found, status, _ = cv2.calcOpticalFlowPyrLK(
        before,
        now,
        start,
        guess.copy(),
        winSize=(window, window),
        maxLevel=levels,
        criteria=_ALIGNMENT_STOP,
        flags=cv2.OPTFLOW_USE_INITIAL_FLOW,
    )
    return np.asarray(found), np.asarray(status)
