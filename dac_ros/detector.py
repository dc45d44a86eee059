"""The detector interface the pipeline takes, and the detectors behind it.

The pipeline (:class:`~dac_ros.pipeline.FrameMatcher`, the detection done ahead, the track
rescue, the coarse pass) reads a frame's features only through :class:`Detector`: detect
on a (pre-smoothed) frame, describe given positions (the track rescue places features where
the alignment finds them), say which positions can be described, give the settings for the
coarse pass's downscaled frames. Its features are :class:`~dac_ros.susan.SusanFeatures`:
positions, a response (strongest first), and SUSAN's USAN area and centroid at each, which
the attributes read, so that every attribute column is there whatever detector chose the
points.

SUSAN (:class:`~dac_ros.susan.SusanConfig`) is the default, the paper's detector.
:data:`DETECTORS` names each detector the ``detector`` setting offers; adding one is a
module with a class that has these methods and one entry here.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import numpy as np

from .good_features import GoodFeatures
from .susan import SusanConfig, SusanFeatures


class Detector(Protocol):
    """What the pipeline needs of a feature detector. Implementations are frozen dataclasses
    (compared by value: a detection made ahead is used only with equal settings) that pickle
    (the detection worker may run in another process).
    """

    @property
    def max_features(self) -> int | None:
        """At most this many features per frame (None: no limit)."""

    @property
    def adapts_threshold(self) -> bool:
        """Whether :meth:`threshold_for` follows each image: the pipeline then detects with
        the median of the last frames' thresholds.
        """

    @property
    def places_features(self) -> bool:
        """Whether :meth:`features_at` describes given positions (needed by the track rescue)."""

    def presmoothed(self, gray: np.ndarray) -> np.ndarray:
        """(H, W) uint8: ``gray`` as :meth:`detect` and :meth:`features_at` read it."""

    def threshold_for(self, gray: np.ndarray, *, presmoothed: bool = False) -> float:
        """The brightness threshold :meth:`detect` starts from on ``gray``."""

    def detect(
        self,
        gray: np.ndarray,
        t: float | None = None,
        *,
        presmoothed: bool = False,
        deadline: float | None = None,
    ) -> SusanFeatures:
        """The features of ``gray`` (H, W) uint8, strongest first; ``t`` overrides the
        threshold; ``presmoothed``: ``gray`` is :meth:`presmoothed`'s output; ``deadline`` a
        ``time.perf_counter()`` value (:class:`~dac_ros.budget.OverBudget` once passed).
        """

    def features_at(self, gray: np.ndarray, xy: np.ndarray, t: float) -> SusanFeatures:
        """Features at the (N, 2) positions ``xy`` (x, y px), in that order, described at
        threshold ``t`` on ``gray`` (pre-smoothed); ValueError for a position that
        :meth:`inside` refuses.
        """

    def inside(self, xy: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
        """(N,) bool: which positions (N, 2) of an image of ``shape`` (H, W) can be described."""

    def coarse(self, factor: float, max_features: int) -> Detector:
        """These settings for frames downscaled by ``factor``, at most ``max_features``."""


#: The detectors of the ``detector`` setting, each made from the SUSAN settings (which
#: describe every detector's points: the USAN attributes, the threshold, the smoothing).
DETECTORS: dict[str, Callable[[SusanConfig], Detector]] = {
    "susan": lambda susan: susan,
    "good_features": lambda susan: GoodFeatures(susan=susan),
}


def detector_for(name: str, susan: SusanConfig) -> Detector:
    """The detector named ``name`` (a key of :data:`DETECTORS`) with the SUSAN settings
    ``susan``; ValueError naming the choices for any other name.
    """
    if name not in DETECTORS:
        raise ValueError(f"detector must be one of {sorted(DETECTORS)}, got {name!r}")
    return DETECTORS[name](susan)
