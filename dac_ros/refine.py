"""Optional geometric refinement of DAC's matches (the paper's refinement step, sec. 3: a
second stage that flags mismatches; there CASEDEL EXIN, here RANSAC).

``geometric_inliers`` fits a homography (scene far away or planar, small camera motion) or a
fundamental matrix (general rigid scene) to the matches with OpenCV's RANSAC and returns which
matches agree with it within ``threshold`` pixels. The raw DAC matches are the primary result;
this is an option, off by default.
"""

from __future__ import annotations

import cv2
import numpy as np

MODELS = ("none", "homography", "fundamental")


#: RANSAC's confidence and its iteration limit (OpenCV's: it stops earlier once its best
#: model's inlier share makes the confidence).
RANSAC_CONFIDENCE = 0.999
RANSAC_ITERATIONS = 2000
#: OpenCV's USAC with its fast settings (RANSAC whose models are verified by SPRT, with local
#: optimisation) for homographies: it rejects a wrong hypothesis after a few points where
#: cv2.RANSAC scores every point of every one, so a fit that finds no model (the coarse pass
#: on repeated texture) no longer costs its whole iteration budget in full; and it draws its
#: samples from a generator of its own with a fixed state, so a fit repeats without
#: cv2.setRNGSeed.
HOMOGRAPHY_METHOD = cv2.USAC_FAST


def geometric_inliers(
    points1: np.ndarray,
    points2: np.ndarray,
    *,
    model: str = "homography",
    threshold: float = 3.0,
    seed: int = 0,
) -> np.ndarray:
    """Which matches agree with a RANSAC-fitted geometric model.

    Parameters
    ----------
    points1, points2 : (M, 2) float
        Matched positions ``points1[k] <-> points2[k]``, px (x = column, y = row).
    model : {"homography", "fundamental", "none"}
        Homography (far or planar scene, small motion) or fundamental matrix (any rigid
        scene); "none" keeps everything.
    threshold : float
        Inlier distance, px (reprojection for H, distance to the epipolar line for F).
    seed : int
        Seeds the fundamental matrix's RANSAC sampling (``cv2.setRNGSeed``), so runs repeat;
        the homography's (:data:`HOMOGRAPHY_METHOD`) repeats without one.

    Returns
    -------
    (M,) bool
        True for inliers; all True with fewer pairs than the model needs (4 for H, 8 for F).
    """
    if model not in MODELS:
        raise ValueError(f"refinement model must be one of {MODELS}, got {model!r}")
    count = len(points1)
    if model == "none" or count < (4 if model == "homography" else 8):
        return np.ones(count, bool)
    if model == "homography":
        _, mask = ransac_homography(points1, points2, threshold=threshold)
    else:
        cv2.setRNGSeed(int(seed))
        _, mask = cv2.findFundamentalMat(
            _as_points(points1),
            _as_points(points2),
            cv2.FM_RANSAC,
            threshold,
            RANSAC_CONFIDENCE,
            RANSAC_ITERATIONS,
        )
        mask = None if mask is None else mask.ravel().astype(bool)
    if mask is None:  # degenerate configuration: nothing to reject with confidence
        return np.ones(count, bool)
    return mask


def ransac_homography(
    points1: np.ndarray,
    points2: np.ndarray,
    *,
    threshold: float,
    max_iterations: int = RANSAC_ITERATIONS,
) -> tuple[np.ndarray | None, np.ndarray | None]:
    """OpenCV's robust homography ``points1 -> points2`` ((M, 2) px each, M >= 4) by
    :data:`HOMOGRAPHY_METHOD`: the (3, 3) matrix and the (M,) bool inliers within
    ``threshold`` px, or (None, None) when the configuration is degenerate.
    """
    H, mask = cv2.findHomography(
        _as_points(points1),
        _as_points(points2),
        HOMOGRAPHY_METHOD,
        threshold,
        maxIters=int(max_iterations),
        confidence=RANSAC_CONFIDENCE,
    )
    if H is None or mask is None or not np.all(np.isfinite(H)):
        return None, None
    return H, mask.ravel().astype(bool)


def _as_points(points: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(points, np.float64).reshape(-1, 1, 2)
