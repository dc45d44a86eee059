"""The standard checks of a KLT front end, applied to matches: what DAC's verification of
the track rescue's placements is measured against.

In a stream the alignment places frame 1's features in frame 2 and DAC decides which
placements are matches; a KLT front end would check them with one of these instead:

- a patch check: the 9 x 9 neighbourhoods at the two ends (bilinear) correlate >= 0.8
  (normalised cross-correlation, :func:`dac_ros.patches.correlation`);
- a RANSAC homography (3 px reprojection): one plane, or a camera that only turns;
- a RANSAC fundamental matrix (1 px from the epipolar line): any rigid scene.

The last two keep one rigid motion: where objects move on their own, they keep the largest
and drop the others. Each check is a function ``(g1, g2, p1, p2, matches) -> matches``
(``matches`` (M, 2) int, the rows it keeps).
"""

from __future__ import annotations

import numpy as np

from dac_ros.config import pipeline_config
from dac_ros.patches import correlation
from dac_ros.refine import geometric_inliers
from dac_ros.susan import SusanFeatures
from dac_ros.tracks import aligned_rescue

#: The patch check: (2 NCC_HALF + 1)^2 px neighbourhoods, kept at NCC >= NCC_MIN.
NCC_HALF = 4
NCC_MIN = 0.8
#: RANSAC inlier distances, px.
HOMOGRAPHY_PX = 3.0
FUNDAMENTAL_PX = 1.0


def alignment_method(g1, g2):
    """The track rescue's alignment on the pair with the defaults: frame 1's features and
    where it places them in frame 2, as matches (what DAC decides on in the pipeline).
    """
    config = pipeline_config()
    detector = config.susan
    own_thresholds, bases = [], []
    for gray in (g1, g2):
        smoothed = detector.presmoothed(gray)
        threshold = None
        if detector.auto_threshold > 0:  # the pipeline's: the median of the frames' own
            own_thresholds.append(detector.threshold_for(smoothed, presmoothed=True))
            threshold = float(np.median(own_thresholds))
        features = detector.detect(smoothed, t=threshold, presmoothed=True)
        features, basis, alignment = aligned_rescue(
            gray, smoothed, features, bases[-1] if bases else None, config
        )
        bases.append(basis)
    assert isinstance(features, SusanFeatures)
    if alignment is None or not len(alignment.origins):
        empty = np.zeros((0, 2))
        return empty, empty, np.zeros((0, 2), int), None, None
    index = np.arange(len(alignment.origins))
    return alignment.origins, alignment.found, np.column_stack([index, index]), None, None


def ncc_kept(g1, g2, p1, p2, matches):
    """The matches whose two ends' neighbourhoods correlate >= :data:`NCC_MIN`."""
    if not len(matches):
        return matches
    score = correlation(g1, p1[matches[:, 0]], g2, p2[matches[:, 1]], half=NCC_HALF)
    return matches[score >= NCC_MIN]


def model_kept(model: str, threshold: float):
    """A check keeping the inliers of a RANSAC ``model`` ("homography" or "fundamental")
    at ``threshold`` px (:func:`dac_ros.refine.geometric_inliers`, seeded).
    """

    def kept(g1, g2, p1, p2, matches):
        if not len(matches):
            return matches
        inliers = geometric_inliers(
            p1[matches[:, 0]], p2[matches[:, 1]], model=model, threshold=threshold
        )
        return matches[inliers]

    return kept


#: Label -> check, in the order the tables print them.
CHECKS = {
    f"+ NCC >= {NCC_MIN} ({2 * NCC_HALF + 1}x{2 * NCC_HALF + 1})": ncc_kept,
    f"+ RANSAC H ({HOMOGRAPHY_PX:g} px)": model_kept("homography", HOMOGRAPHY_PX),
    f"+ RANSAC F ({FUNDAMENTAL_PX:g} px)": model_kept("fundamental", FUNDAMENTAL_PX),
}


def checked_methods(method, label: str) -> dict:
    """``{label + " " + check label: method}`` for each of :data:`CHECKS`: ``method``'s output
    (``(g1, g2) -> (p1, p2, matches, occluded1, occluded2)``) with the matches the check
    keeps (no occlusion maps). The base output is computed once per pair of images and
    shared by the checks, so after a first (warm-up) call a check's time per pair is the
    check's alone.
    """
    outputs: dict = {}  # (id(g1), id(g2)) -> (g1, g2, output): the images keep their ids

    def base(g1, g2):
        key = (id(g1), id(g2))
        if key not in outputs:
            outputs[key] = (g1, g2, method(g1, g2))
        return outputs[key][2]

    def with_check(check):
        def run(g1, g2):
            p1, p2, matches, _, _ = base(g1, g2)
            return p1, p2, check(g1, g2, p1, p2, np.asarray(matches)), None, None

        return run

    return {f"{label} {name}": with_check(check) for name, check in CHECKS.items()}
