"""OpenCV's goodFeaturesToTrack (Shi and Tomasi's corners) as a detector of the pipeline.

J. Shi and C. Tomasi, "Good features to track", CVPR 1994: a point is kept where the smaller
eigenvalue of the gradients' 2 x 2 structure tensor over a ``block_size`` window is at least
``quality_level`` times the image's largest one, strongest first, no two closer than
``min_distance`` px. KLT front ends start from these points; here SUSAN still describes
them (USAN area and centroid at SUSAN's threshold on the same pre-smoothed image), so
DAC's attributes are the same whichever detector chose the points.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import cv2
import numpy as np

from .budget import check
from .susan import SusanConfig, SusanFeatures, mask_border
from .susan_response import check_gray


@dataclass(frozen=True)
class GoodFeatures:
    """goodFeaturesToTrack's points described by SUSAN (a :class:`~dac_ros.detector.Detector`).

    Attributes
    ----------
    susan : SusanConfig
        Its ``max_features``, ``presmooth`` and threshold (fixed or automatic) are this
        detector's; its mode (a corner mode) gives the USAN mask, so no point lies within
        :func:`~dac_ros.susan.mask_border` px of an edge.
    quality_level, min_distance, block_size : float, float, int
        goodFeaturesToTrack's: OpenCV's usual quality and block (0.01, 3 px), 7 px apart
        (bench/detector.py's spacing; at 10 px a 640 x 480 frame of the astronaut sequence
        gives about 450 points on SUSAN's smoothed image, at 7 px about 650).
    """

    susan: SusanConfig = field(default_factory=SusanConfig)
    quality_level: float = 0.01
    min_distance: float = 7.0
    block_size: int = 3

    def __post_init__(self) -> None:
        if not self.susan.places_features:
            raise ValueError(
                "the good_features detector describes its points with SUSAN's corner mask: "
                f"susan.mode must be 'full' or 'quick', got {self.susan.mode!r}"
            )
        if not 0 < self.quality_level < 1 or self.min_distance < 0 or self.block_size < 2:
            raise ValueError(
                "quality_level must be in (0, 1), min_distance >= 0, block_size >= 2; got "
                f"{self.quality_level!r}, {self.min_distance!r}, {self.block_size!r}"
            )

    @property
    def max_features(self) -> int | None:
        """SUSAN's ``max_features``."""
        return self.susan.max_features

    @property
    def adapts_threshold(self) -> bool:
        """Whether SUSAN's threshold (for the USAN) follows each image."""
        return self.susan.adapts_threshold

    @property
    def places_features(self) -> bool:
        """True: SUSAN's corner mask describes any position inside its border."""
        return True

    def presmoothed(self, gray: np.ndarray) -> np.ndarray:
        """``gray`` smoothed as SUSAN smooths it (both the points and the USAN read it)."""
        return self.susan.presmoothed(gray)

    def threshold_for(self, gray: np.ndarray, *, presmoothed: bool = False) -> float:
        """SUSAN's threshold on ``gray``: the USAN's."""
        return self.susan.threshold_for(gray, presmoothed=presmoothed)

    def detect(
        self,
        gray: np.ndarray,
        t: float | None = None,
        *,
        presmoothed: bool = False,
        deadline: float | None = None,
    ) -> SusanFeatures:
        """Up to ``max_features`` points, strongest first (largest minimal eigenvalue, the
        ``response``), on integer pixels, each described by SUSAN at threshold ``t`` (default
        :meth:`threshold_for` of the image).
        """
        smoothed = check_gray(gray) if presmoothed else self.presmoothed(gray)
        threshold = self.threshold_for(smoothed, presmoothed=True) if t is None else float(t)
        border = mask_border(self.susan.mode)
        h, w = smoothed.shape
        limit = self.max_features
        if h <= 2 * border or w <= 2 * border or limit == 0:
            return SusanFeatures.empty(threshold)
        allowed = np.zeros((h, w), np.uint8)
        allowed[border : h - border, border : w - border] = 255
        corners = cv2.goodFeaturesToTrack(
            smoothed,
            maxCorners=0 if limit is None else int(limit),
            qualityLevel=self.quality_level,
            minDistance=self.min_distance,
            mask=allowed,
            blockSize=self.block_size,
        )
        check(deadline, "detection")
        if corners is None:
            return SusanFeatures.empty(threshold)
        xy = corners.reshape(-1, 2).astype(np.float64)
        eigen = cv2.cornerMinEigenVal(smoothed, self.block_size)
        features = self.susan.features_at(smoothed, xy, threshold)
        rows, cols = xy[:, 1].astype(np.int64), xy[:, 0].astype(np.int64)
        return replace(features, response=eigen[rows, cols].astype(np.float32))

    def features_at(self, gray: np.ndarray, xy: np.ndarray, t: float) -> SusanFeatures:
        """SUSAN's description of the positions ``xy`` (:meth:`SusanConfig.features_at`)."""
        return self.susan.features_at(gray, xy, t)

    def inside(self, xy: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
        """(N,) bool: the positions inside SUSAN's mask border."""
        return self.susan.inside(xy, shape)

    def coarse(self, factor: float, max_features: int) -> GoodFeatures:
        """The settings for frames downscaled by ``factor``: SUSAN's, the spacing scaled."""
        return replace(
            self,
            susan=self.susan.coarse(factor, max_features),
            min_distance=self.min_distance / factor,
        )
