"""What the pipeline passes around: a frame's detection (:class:`FrameDetection`, done ahead
of matching when threads allow), a described frame (:class:`Frame`), a matched pair
(:class:`PairResult`) with its track ids, and the detection of one frame
(:func:`detect_frame`, a function of its arguments only, so it runs in any process).
"""

from __future__ import annotations

import os
import time
from collections import deque
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np

from . import susan
from .attributes import attributes_seen_from, compute_attributes, patch_source
from .budget import check
from .coarse import coarse_frame
from .config import PipelineConfig
from .dac import DacResult
from .detector import Detector
from .parallax import coherent_seen_from_first, parallax_field, placed_seen_from_first
from .prior import PriorSource
from .tracks import Alignment, AlignmentBasis, aligned_rescue
from .visibility import OCCLUDED, OUT_OF_VIEW

#: With ``susan.auto_threshold``, a frame is detected with the median of the automatic
#: thresholds of the last this many frames since the last reset (itself included).
THRESHOLD_WINDOW = 5


#: Track ids: the track that starts at feature j of the frame with sequence number s has id
#: ``s * TRACK_ID_STRIDE + j + 1`` (0 is never an id), so ids are unique for as long as
#: sequence numbers are, and a run cut into pieces gives the same ids (see dac_ros.bags.batch).
TRACK_ID_STRIDE = 1 << 24


def new_track_ids(sequence: int, count: int) -> np.ndarray:
    """(count,) uint64 ids of tracks starting at features 0..count-1 of frame ``sequence``."""
    if count >= TRACK_ID_STRIDE:
        raise ValueError(f"{count} features in one frame: track ids allow {TRACK_ID_STRIDE - 1}")
    return np.uint64(sequence) * np.uint64(TRACK_ID_STRIDE) + np.arange(
        1, count + 1, dtype=np.uint64
    )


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

    With the track rescue's alignment done ahead too (``rescued`` is not None: the detected
    features with those found again, :func:`~dac_ros.tracks.aligned_rescue`), ``basis`` is
    this frame's for the next one, ``alignment`` where the features were found, made from
    ``rescued_from`` (the frame before's basis: ``process`` uses the rescue only if that is
    its own, by identity, and its settings are ``config``) and ``gyro_homography``;
    ``attributes`` are the rescued features' raw attributes, ``aligned_attributes`` the same
    seen from the alignment's motion
    (:func:`~dac_ros.attributes.attributes_seen_from`: what DAC gets with the aligned prior;
    None without that motion).
    """

    gray: np.ndarray  # (H, W) uint8, the frame (not copied: it must not change)
    smoothed: np.ndarray  # (H, W) uint8, detector.presmoothed(gray)
    detector: Detector
    own_threshold: float | None
    threshold: float | None
    features: susan.SusanFeatures
    coarse: np.ndarray | None  # the frame downscaled for the coarse pass (None: no priors)
    coarse_level: int
    seconds: float  # the time the detection took
    rescued: susan.SusanFeatures | None = None
    basis: AlignmentBasis | None = None
    alignment: Alignment | None = None
    rescued_from: AlignmentBasis | None = None
    gyro_homography: np.ndarray | None = None
    stamp_ns: int | None = None
    attributes: np.ndarray | None = None
    aligned_attributes: np.ndarray | None = None
    config: PipelineConfig | None = None  # the settings of the rescue and the attributes


def _empty_ids() -> np.ndarray:
    return np.zeros(0, np.uint64)


@dataclass(frozen=True)
class Frame:
    """A frame as the matcher keeps it between pairs: its features, raw attribute vectors and
    tracks (see :meth:`~dac_ros.pipeline.FrameMatcher.process`).
    """

    gray_shape: tuple[int, int]
    features: susan.SusanFeatures | None  # None: a replayed frame (not described)
    attributes: np.ndarray | None  # raw, (N, d); None with features
    stamp_ns: int | None
    sequence: int
    source: str | None = None
    track_ids: np.ndarray = field(default_factory=_empty_ids)  # (N,) uint64
    track_lengths: np.ndarray = field(  # (N,) uint32, frames seen, >= 1
        default_factory=lambda: np.zeros(0, np.uint32)
    )
    coarse: np.ndarray | None = None  # the frame downscaled for the coarse pass
    # (N, d) raw, seen from the motion its alignment found (the "aligned" prior's), if known
    aligned_attributes: np.ndarray | None = None
    # (H, W) uint8, a copy of the frame: the next pair's occlusion maps look into it
    gray: np.ndarray | None = None

    def described(self) -> tuple[susan.SusanFeatures, np.ndarray]:
        """(features, raw attributes (N, d)) of a described frame; ValueError for a replayed
        one, which has neither.
        """
        if self.features is None or self.attributes is None:
            raise ValueError(f"frame {self.sequence} was replayed, not described")
        return self.features, self.attributes

    @property
    def xy(self) -> np.ndarray:
        """(N, 2) px: the described frame's feature positions (:meth:`described`)."""
        return self.described()[0].xy


@dataclass(frozen=True)
class PairResult:
    """The matches between the previous and the current frame.

    ``keypoints1``/``keypoints2`` are (N, 2) float32 pixel positions (x = column, y = row) of
    the previous / current frame; ``dac`` holds matches (i into keypoints1, j into keypoints2),
    both occlusion maps, state variables, distances, epochs and the converged flag.
    Matches that disagree with the alignment's local motion where DAC was given it (the
    parallax check: :func:`~dac_ros.pair_matching.parallax_checked`), those that do not move
    with their neighbours (``refine.coherence_px``:
    :func:`~dac_ros.pair_matching.coherence_checked`) and, with ``refine.model`` set, those
    that disagree with the RANSAC model are removed from
    ``dac.matches`` (their features stay non-occluded: UNCONFIRMED in the messages) and counted
    in ``refined_out``. ``timings_ms`` has ``detect``, ``attributes``, ``match`` and ``total``
    for this pair (detection and attributes of the current frame only: the previous frame's
    are reused), and ``detect_ahead``: the time of the detection done ahead that this pair
    used (:meth:`FrameMatcher.detect_ahead`; 0 if none), not part of ``total``.

    Occlusion maps: ``states1``/``states2`` (uint8, parallel to the keypoints) say what each
    feature is, as ``OcclusionMaps`` publishes it (:func:`dac_ros.visibility.pair_states`):
    MATCHED, UNCONFIRMED (visible, in no match), OCCLUDED (hidden by a nearer surface) or
    OUT_OF_VIEW; DAC's own maps (no winner inside the hypersphere) stay in ``dac``.

    Tracks: ``track_ids1``/``track_ids2`` (uint64, parallel to the keypoints) give each
    feature's track. A current feature matched to previous feature i continues i's track;
    any other current feature starts one (id: :data:`TRACK_ID_STRIDE`). ``track_ids1`` equal
    the ``track_ids2`` of the pair before unless ``reset_before``. ``track_lengths2``
    (uint32) counts the frames each current feature's track has been seen in, this one
    included.

    The track rescue's part: ``placements`` (P, 2) int64 ``(i, j)``, keypoints1[i] placed
    by the alignment as keypoints2[j] (:attr:`~dac_ros.tracks.Alignment.placed`; empty
    without the rescue). DAC decides which of them are matches; they are what a KLT front
    end would output before its checks (``bench/forward.py`` compares the two).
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
    refined_out: int = 0  # matches dropped by the parallax and coherence checks, the refinement
    timings_ms: dict[str, float] = field(default_factory=dict)
    thresholds: tuple[float, float] = (0.0, 0.0)  # SUSAN t of the previous, current frame
    track_ids1: np.ndarray = field(default_factory=_empty_ids)
    track_ids2: np.ndarray = field(default_factory=_empty_ids)
    track_lengths2: np.ndarray = field(default_factory=lambda: np.zeros(0, np.uint32))
    prior: PriorSource | Literal["none"] = "none"  # the accepted prior, or none (cold)
    priors_rejected: int = 0  # priors tried first and dropped by the check
    seeds: tuple[str, ...] = ()  # what placed the alignment's features: ("gyro",) or none
    states1: np.ndarray = field(default_factory=lambda: np.zeros(0, np.uint8))  # (N1,) uint8
    states2: np.ndarray = field(default_factory=lambda: np.zeros(0, np.uint8))  # (N2,) uint8
    placements: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), np.int64))

    @property
    def not_visible1(self) -> np.ndarray:
        """(N1,) bool: previous features not visible in the current frame (OCCLUDED or
        OUT_OF_VIEW).
        """
        return np.isin(self.states1, (OCCLUDED, OUT_OF_VIEW))

    @property
    def not_visible2(self) -> np.ndarray:
        """(N2,) bool: current features not visible in the previous frame."""
        return np.isin(self.states2, (OCCLUDED, OUT_OF_VIEW))

    @property
    def motion_prior(self) -> str:
        """Every prediction that went into the pair, "+"-joined in the order used: what
        placed the track rescue's features (``seeds``), then DAC's prior: "gyro+aligned",
        "aligned", "gyro", "refit", "coarse", "none" ... (``Correspondences.motion_prior``).
        """
        return "+".join((*self.seeds, self.prior))

    @property
    def matches(self) -> np.ndarray:
        """(M, 2) int64 ``(i, j)``: keypoints1[i] matched with keypoints2[j] (``dac.matches``)."""
        return self.dac.matches


def detect_frame(
    gray: np.ndarray,
    config: PipelineConfig,
    window: list[float] | None,
    deadline: float | None = None,
    *,
    rescue: bool = False,
    basis: AlignmentBasis | None = None,
    stamp_ns: int | None = None,
    gyro_homography: np.ndarray | None = None,
) -> FrameDetection:
    """:meth:`FrameMatcher.detect_ahead`'s work, a function of its arguments only (so it runs
    in any process): presmooth, with an adapting threshold (``susan.auto_threshold``) the
    frame's own threshold and t = the median of ``window`` (the thresholds of the frames
    before, oldest first) with it appended (at most :data:`THRESHOLD_WINDOW` of them), the
    detector, the coarse level, and with ``rescue`` the track rescue's alignment from
    ``basis`` (the frame before's; None: none), this frame stamped ``stamp_ns``, with
    ``gyro_homography`` (:func:`~dac_ros.tracks.aligned_rescue`), and the attributes of the
    features it gives.
    """
    start = time.perf_counter()
    detector = config.detector
    smoothed = detector.presmoothed(gray)
    check(deadline, "pre-smoothing")
    own = threshold = None
    if detector.adapts_threshold:
        own = detector.threshold_for(smoothed, presmoothed=True)
        thresholds = deque(window or (), maxlen=THRESHOLD_WINDOW)
        thresholds.append(own)
        threshold = float(np.median(thresholds))
    features = detector.detect(smoothed, t=threshold, presmoothed=True, deadline=deadline)
    coarse = coarse_frame(gray, config.prior)
    rescued = own_basis = alignment = attributes = aligned_attributes = None
    if rescue:
        rescued, own_basis, alignment = aligned_rescue(
            gray,
            smoothed,
            features,
            basis,
            config,
            stamp_ns=stamp_ns,
            gyro_homography=gyro_homography,
            deadline=deadline,
        )
        attributes, aligned_attributes = frame_attributes(
            gray, rescued, alignment, config, deadline
        )
    return FrameDetection(
        gray,
        smoothed,
        detector,
        own,
        threshold,
        features,
        coarse,
        config.prior.coarse_level,
        time.perf_counter() - start,
        rescued,
        own_basis,
        alignment,
        basis,
        gyro_homography,
        stamp_ns,
        attributes,
        aligned_attributes,
        config if rescue else None,
    )


def frame_attributes(
    gray: np.ndarray,
    features: susan.SusanFeatures,
    alignment: Alignment | None,
    config: PipelineConfig,
    deadline: float | None = None,
) -> tuple[np.ndarray, np.ndarray | None]:
    """The raw attributes of a frame's ``features`` and, where its track rescue's
    ``alignment`` found a motion (the "aligned" prior's), the same features seen from that
    motion (:func:`~dac_ros.attributes.attributes_seen_from`; else None), with coordinates
    corrected by the alignment's local motion where it shows parallax (``prior.parallax``:
    :func:`~dac_ros.parallax.placed_seen_from_first`), else those of the placements that move
    coherently off the homography by their own motion
    (:func:`~dac_ros.parallax.coherent_seen_from_first`). The frame is smoothed once for both
    (:func:`~dac_ros.attributes.patch_source`).
    """
    motion = alignment.motion if alignment is not None else None
    source = (
        patch_source(gray, config.attributes)
        if motion is not None and "patch" in config.attributes.names
        else None
    )
    attributes = compute_attributes(
        gray, features, config.attributes, deadline=deadline, patch_source=source
    )
    if motion is None:
        return attributes, None
    aligned = attributes_seen_from(
        gray,
        features,
        attributes,
        motion.homography,
        config.attributes,
        deadline=deadline,
        patch_source=source,
    )
    columns = config.attributes.column_names()
    field = (
        parallax_field(alignment, gray, config.parallax)
        if config.prior.parallax and {"x", "y"} <= set(columns)
        else None
    )
    if field is None:
        return attributes, aligned
    x, y = columns.index("x"), columns.index("y")
    if field.shows_parallax:
        assert alignment is not None  # (a field comes from one)
        seen = placed_seen_from_first(field, alignment, features.xy)
    else:
        seen = coherent_seen_from_first(field, features.xy, aligned[:, [x, y]])
    aligned[:, x] = seen[:, 0]
    aligned[:, y] = seen[:, 1]
    return attributes, aligned


def available_cores() -> int:
    """CPU cores this process may run on (its affinity mask where the OS has one)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # macOS, Windows
        return os.cpu_count() or 1


def pipeline_threads(requested: int) -> int:
    """Threads a frame pipeline uses for a ``threads`` setting: 1, or 2 (detection of the next
    frame beside matching of the pair before: :meth:`FrameMatcher.detect_ahead`) when 2 or
    more are asked for; 0 = as many as :func:`available_cores`, at most 2.
    """
    if requested < 0:
        raise ValueError(f"threads must be >= 0, got {requested}")
    return min(requested or available_cores(), 2)


def checked_frame(gray: object) -> np.ndarray:
    """``gray`` as an array, if it is (H, W) uint8; else ValueError."""
    gray = np.asarray(gray)
    if gray.ndim != 2 or gray.dtype != np.uint8:
        raise ValueError(f"frame must be (H, W) uint8, got shape {gray.shape} dtype {gray.dtype}")
    return gray


def carried_on(result: DacResult, previous: Frame, current: Frame) -> Frame:
    """``current`` with each matched feature continuing its partner's track (id, length
    + 1).
    """
    track_ids, track_lengths = current.track_ids.copy(), current.track_lengths.copy()
    i, j = result.matches[:, 0], result.matches[:, 1]
    track_ids[j] = previous.track_ids[i]
    track_lengths[j] = previous.track_lengths[i] + 1
    return replace(current, track_ids=track_ids, track_lengths=track_lengths)
