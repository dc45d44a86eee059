"""Motion priors: where image 1's features should be in image 2, before DAC matches them.

A reading beyond the paper. The paper starts each pair cold: each map is initialised from its
own image, the neighbourhood covers the image (rho 150 px) and the acceptance radius is wide,
so DAC has to find the motion as well as the matches. In a stream the motion of the previous
pair is known, and for two unrelated frames a coarse pass finds it cheaply
(:func:`dac_ros.pipeline.coarse_motion`). Given such a prior, a homography H (image 1 px ->
image 2 px) with an uncertainty u (px), the pipeline

1. describes image 2's features as seen from image 1's geometry
   (:func:`dac_ros.attributes.attributes_seen_from`): coordinates ``H^-1 p``, patches sampled
   through H's local Jacobian, so the rotation between the frames no longer changes them --
   this is NN21's initial weights at the inverse prediction, and the inputs NN12 learns from;
2. starts the schedules at the prior's uncertainty instead of the cold values
   (:func:`warm_dac_config`): ``rho_0 = rho_per_px * u``, ``delta_0 = hypot(
   delta_photometric, 2 w u)`` with w the coordinates' weight per px, both clipped between the
   floors and the cold start's initial values (rho's floor ``rho_final``), and end DAC after
   its first epoch with delta at the floor (``epochs_at_floor``: DAC's own stop criteria,
   the paper's agreement test among them, still end it earlier). The aligned prior (frame
   2's features are frame 1's found again by the track rescue's alignment, so most matches
   are known to within a pixel or two) has its own, shorter schedule: ``aligned_epochs``
   epochs (one) from ``delta_0 = hypot(aligned_delta_photometric, 2 w u)``.

DAC itself is unchanged: its stop test, delta-sphere, coupling and occlusion logic are the
paper's, and its matches are indices, so they need no mapping back. The prior is checked
after matching (:func:`fit_motion` on the matches: enough RANSAC inliers, a large enough
share of the matches) and dropped when it fails, and the pair matched again from the next
source (stream -> coarse pass -> cold start).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any, Literal, get_args

import numpy as np

from .dac import DacConfig
from .refine import RANSAC_CONFIDENCE, RANSAC_ITERATIONS, ransac_homography

__all__ = [
    "MODES",
    "MotionFit",
    "MotionPrior",
    "PriorConfig",
    "fit_motion",
    "scaled_homography",
    "warm_dac_config",
]

#: "stream": the previous pair's motion, a coarse pass when there is none; "coarse": a coarse
#: pass for every pair; "cold": every pair a cold start (the paper's way).
PriorMode = Literal["stream", "coarse", "cold"]
#: Where a prior comes from (:attr:`MotionPrior.source`).
PriorSource = Literal["aligned", "gyro", "stream", "refit", "coarse"]
MODES: tuple[PriorMode, ...] = get_args(PriorMode)


@dataclass(frozen=True)
class PriorConfig:
    """How the pipeline predicts the motion of a pair (see the module docstring).

    Attributes
    ----------
    mode : {"stream", "coarse", "cold"}
    coarse_level : int
        The coarse pass matches the frames downscaled by ``2 ** coarse_level``.
    coarse_features : int
        Features per frame in the coarse pass.
    min_support : int
        RANSAC inliers a motion needs (px threshold ``fit_threshold``) ...
    min_inlier_ratio : float
        ... and the share of the pair's matches they must be ...
    min_support_kept : float
        ... and the share of the previous pair's inliers (a stream prior that lost more is
        taken for wrong); otherwise the prior that gave the matches is rejected.
    fit_threshold : float
        Inlier distance of the homography fits, px.
    rho_per_px, rho_final, delta_photometric : float
        The warm schedules (module docstring); ``rho_final`` (px) is the neighbourhood's floor
        with a prior, about where a cold start's rho ends after its usual 6 epochs (150 / 6):
        narrower adds cost, not matches.
    epochs_at_floor : int
        With a prior, DAC ends after this many epochs with delta at its floor (at least 2
        epochs in all, at most ``dac.max_epochs``; 0: no such limit). With the prior the
        matches are settled by then (tuned on bench/quality.py and bench/tracks.py: a second
        epoch at the floor changed no count).
    aligned_delta_photometric, aligned_epochs : float, int
        The same two for the aligned prior: delta starts at hypot(aligned_delta_photometric,
        2 w u) and DAC's epoch limit is ``aligned_epochs`` (at most ``dac.max_epochs``; 0:
        the rule above). Tuned on bench/quality.py and bench/tracks.py (commit 9201bb6): one epoch
        at hypot(0.30, 2 w u) finds as many correct matches as the two epochs of the rule above
        (0.45 then the floor), and 8-10 % more on large motion and stereo, at 0.1-0.6 %
        lower precision, in about 60 % of DAC's time. The other priors keep the rule above:
        their homography leaves larger errors, and one epoch there lowers precision (0.92
        instead of 0.96 after a reversed pan, test_prior.py).
    gyro_uncertainty : float
        px: the uncertainty of a gyro prior before prediction errors are measured (the
        rotation is known, a translation is not).
    parallax : bool
        With the aligned prior, predict each feature by the alignment's local motion where
        one homography does not explain it (:mod:`dac_ros.parallax`).
    cold_delta_final : float
        With ``mode`` cold, DAC's delta ends here instead of at ``dac.delta_final`` (the
        floor with a prior, the coarse pass's, and that of the cold start that follows every
        rejected prior in the other modes; 0: that floor). Without a prior the map learns
        the whole motion over several epochs, and the neighbourhood's pull leaves each weight
        further from its input than a warm start's: at 0.25, 143 of the 566 matchable
        features per pair of bench/quality.py's consecutive pairs found no winner. Chosen
        there (tuned scenes; floor 0.25 / 0.45 / 0.6 / 0.8: 410 / 474 / 486 / 496 correct
        per pair, 98.6 / 97.0 / 96.0 / 94.4 % of the matches), the widest that keeps KLT's
        precision there (bench/quality.py's P@3: 0.984 -> 0.955, KLT 0.955). A wider sphere
        admits more wrong matches where the motion is larger or the scene has depth: the
        motorcycle stereo pair 245 -> 352 correct at P@3 0.822 -> 0.744, 70 px and 10 degrees
        105 -> 225 at 0.898 -> 0.812 (docs/benchmarks.md, commit 08c5be6).
    """

    mode: PriorMode = "stream"
    coarse_level: int = 1
    coarse_features: int = 300
    min_support: int = 20
    min_inlier_ratio: float = 0.5
    min_support_kept: float = 0.5
    fit_threshold: float = 3.0
    rho_per_px: float = 5.0
    rho_final: float = 25.0
    delta_photometric: float = 0.45
    epochs_at_floor: int = 1
    aligned_delta_photometric: float = 0.30
    aligned_epochs: int = 1
    gyro_uncertainty: float = 10.0
    parallax: bool = True
    cold_delta_final: float = 0.6

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {self.mode!r}")
        for name in ("epochs_at_floor", "aligned_epochs"):
            if int(getattr(self, name)) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)!r}")
        if not 0 <= int(self.coarse_level) <= 4:
            raise ValueError(f"coarse_level must be 0..4, got {self.coarse_level!r}")
        if int(self.coarse_features) < 8 or int(self.min_support) < 4:
            raise ValueError("coarse_features must be >= 8 and min_support >= 4")
        for name in ("min_inlier_ratio", "min_support_kept"):
            if not 0 <= getattr(self, name) <= 1:
                raise ValueError(f"{name} must lie in [0, 1], got {getattr(self, name)!r}")
        for name in (
            "fit_threshold",
            "rho_per_px",
            "rho_final",
            "delta_photometric",
            "aligned_delta_photometric",
            "gyro_uncertainty",
        ):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")
        if not self.cold_delta_final >= 0:
            raise ValueError(f"cold_delta_final must be >= 0, got {self.cold_delta_final!r}")


def cold_dac_config(dac: DacConfig, config: PriorConfig) -> DacConfig:
    """DAC's schedules for a pair's cold start: ``dac``'s, with delta ending at
    ``config.cold_delta_final`` (and starting at least there); ``dac`` itself where that is 0
    or delta is the paper's heuristic (None).
    """
    floor = float(config.cold_delta_final)
    if not floor or dac.delta is None:
        return dac
    return replace(dac, delta=(max(float(dac.delta[0]), floor), floor))


@dataclass(frozen=True)
class MotionPrior:
    """A predicted motion: ``homography`` (3, 3) maps image 1 px to image 2 px, expected to
    be off by about ``uncertainty`` px at the features; ``source`` is "aligned", "gyro",
    "stream", "refit" or "coarse".
    """

    homography: np.ndarray
    uncertainty: float
    source: PriorSource


@dataclass(frozen=True)
class MotionFit:
    """A homography fitted to matches: ``homography`` (3, 3), ``inliers`` (M,) bool, and
    ``residual``, the 90th percentile of the inliers' reprojection errors, px.
    """

    homography: np.ndarray
    inliers: np.ndarray
    residual: float

    @property
    def support(self) -> int:
        """Number of inliers."""
        return int(self.inliers.sum())


def fit_motion(
    points1: np.ndarray,
    points2: np.ndarray,
    *,
    threshold: float,
    min_support: int,
    min_inlier_ratio: float = 0.0,
) -> MotionFit | None:
    """RANSAC homography ``points1 -> points2`` ((M, 2) px each), or None when fewer than
    ``min_support`` matches (or fewer than ``min_inlier_ratio * M``) agree with one within
    ``threshold`` px, or the fit is degenerate.

    A model needs an inlier share q of at least ``max(min_support / M, min_inlier_ratio)``;
    were there one, RANSAC's samples of 4 would have found it within
    ``log(1 - c) / log(1 - q^4)`` iterations at its confidence c
    (:data:`~dac_ros.refine.RANSAC_CONFIDENCE`), so it stops there (at most
    :data:`~dac_ros.refine.RANSAC_ITERATIONS`): a fit that fails costs that, not the limit.
    """
    count = len(points1)
    if count < max(4, min_support):
        return None
    share = min(max(min_support / count, min_inlier_ratio), 1.0)
    with np.errstate(divide="ignore"):  # share 1: log1p(-1) = -inf, one sample does
        needed = np.log(1 - RANSAC_CONFIDENCE) / np.log1p(-(share**4))
    iterations = int(np.clip(np.ceil(needed), 1, RANSAC_ITERATIONS))
    H, inliers = ransac_homography(points1, points2, threshold=threshold, max_iterations=iterations)
    if H is None or inliers is None:
        return None
    support = int(inliers.sum())
    if support < min_support or support < min_inlier_ratio * count:
        return None
    errors = prediction_errors(H, points1[inliers], points2[inliers])
    return MotionFit(H, inliers, float(np.percentile(errors, 90)))


def transformed(homography: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(N, 2) points (px) mapped by a homography, perspective division included."""
    points = np.asarray(points, np.float64).reshape(-1, 2)
    H = np.asarray(homography, np.float64)
    mapped = points @ H[:2, :2].T + H[:2, 2]
    w = points @ H[2, :2] + H[2, 2]
    return mapped / w[:, None]


def homography_jacobians(homography: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(N, 2, 2) Jacobians dp/dq of ``p = H(q)`` at ``points`` q (N, 2) px: the local linear
    part of the motion, ``J = (A - p h^T) / w`` with A = H[:2, :2], h = H[2, :2],
    w = h . q + H[2, 2].
    """
    q = np.asarray(points, np.float64).reshape(-1, 2)
    H = np.asarray(homography, np.float64)
    w = q @ H[2, :2] + H[2, 2]
    p = transformed(H, q)
    return (H[:2, :2][None] - p[:, :, None] * H[2, :2][None, None, :]) / w[:, None, None]


def prediction_errors(
    homography: np.ndarray, points1: np.ndarray, points2: np.ndarray
) -> np.ndarray:
    """(M,) distances ``|H(points1) - points2|``, px."""
    return np.linalg.norm(transformed(homography, points1) - points2, axis=1)


def scaled_homography(homography: np.ndarray, factor: float) -> np.ndarray:
    """A homography between frames downscaled by ``factor`` (pixel areas averaged, as
    ``cv2.INTER_AREA`` does) as one between the full frames: ``S H S^-1``, where
    ``S = [[f, 0, (f - 1) / 2], [0, f, (f - 1) / 2], [0, 0, 1]]`` maps a coarse pixel's centre
    to the full frame's.
    """
    offset = (factor - 1) / 2
    S = np.array([[factor, 0, offset], [0, factor, offset], [0, 0, 1.0]])
    return S @ np.asarray(homography, np.float64) @ np.linalg.inv(S)


def warm_dac_config(
    cold: DacConfig, prior: MotionPrior, config: PriorConfig, coordinate_weight_per_px: float
) -> DacConfig:
    """DAC's schedules for a pair with a prior of uncertainty u px:
    ``rho = (rho_per_px * u, rho_final)`` and ``delta = (hypot(delta_photometric, 2 w u),
    cold floor)`` (w: attribute units per px of the x, y columns), the initial values clipped
    to [floor, cold start's initial value] (rho's floor: at least the cold one); with
    ``epochs_at_floor`` k the epoch limit ``max(2, ceil(delta_0 / delta_floor) + k - 1)``
    (inverse schedule: delta reaches its floor in epoch ``ceil(delta_0 / delta_floor)``);
    for the aligned prior ``aligned_delta_photometric`` instead of ``delta_photometric`` and
    the epoch limit ``aligned_epochs`` (if not 0); everything else is ``cold``'s.
    """
    aligned = prior.source == "aligned"
    photometric = config.aligned_delta_photometric if aligned else config.delta_photometric
    u = float(prior.uncertainty)
    rho1 = float(min(max(config.rho_final, cold.rho[1]), cold.rho[0]))
    rho0 = float(np.clip(config.rho_per_px * u, rho1, cold.rho[0]))
    changes: dict[str, Any] = {"rho": (rho0, rho1)}
    if cold.delta is not None:
        delta0 = float(np.hypot(photometric, 2 * coordinate_weight_per_px * u))
        changes["delta"] = (float(np.clip(delta0, cold.delta[1], cold.delta[0])), cold.delta[1])
    if aligned and config.aligned_epochs:
        changes["max_epochs"] = min(cold.max_epochs, int(config.aligned_epochs))
    elif config.epochs_at_floor and cold.delta is not None:
        d0, d1 = changes["delta"]
        floor_from = int(np.ceil(d0 / d1 - 1e-9))  # the first epoch with delta at its floor
        changes["max_epochs"] = min(
            cold.max_epochs, max(2, floor_from + int(config.epochs_at_floor) - 1)
        )
    return replace(cold, **changes)
