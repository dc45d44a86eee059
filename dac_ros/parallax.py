"""Parallax: where one homography does not explain the track rescue's alignment, each feature
is predicted by the alignment's local motion (beyond the paper, as :mod:`dac_ros.prior`).

The aligned prior describes frame 2's features from frame 1's geometry: coordinates
``H^-1 p`` for the homography H the alignment's placements agree on. That is exact for a
planar or far scene, or a camera that only rotates. With depth and a moving camera (stereo,
a robot driving forward) the placements' residuals ``r_j = found_j - H(origin_j)`` are tens
of pixels and vary with depth, yet they vary smoothly: neighbours at one depth share one
residual. Then the prediction at a feature p is corrected by the residual of its neighbours,

    flow(p) = median of r_j over the FLOW_NEIGHBOURS placements nearest to p (within
              RADIUS_PX; the placement at p itself included),
    coordinates(p) = H^-1 (p - flow(p))                                     (px)

(:func:`parallax_coordinates`). LK outliers have large residuals too, but scattered ones, so
the correction is made only where parallax is what the residuals show
(:func:`parallax_share`): at least MIN_COHERENT placements off H by more than OFF_MODEL_PX
whose GATE_NEIGHBOURS nearest other placements agree with them within AGREE_PX, and at least
MIN_SHARE of all placements. Measured on bench/quality.py's pairs (session 16): the motorcycle
stereo pair 206 of 654 placements (31 %); every homography pair at most 9.7 % (rocket, 82 of
847), most under 3 %.
"""

from __future__ import annotations

import numpy as np

from .kernels.neighbours import local_median
from .prior import transformed
from .tracks import Alignment

__all__ = [
    "AGREE_PX",
    "FLOW_NEIGHBOURS",
    "GATE_NEIGHBOURS",
    "MIN_COHERENT",
    "MIN_SHARE",
    "OFF_MODEL_PX",
    "RADIUS_PX",
    "parallax_coordinates",
    "parallax_share",
    "residuals",
]

#: A placement is off the homography beyond this residual, px.
OFF_MODEL_PX = 4.0
#: ... and coherent when its residual lies this close to its neighbours' median, px ...
AGREE_PX = 1.5
#: ... over this many nearest other placements (at least 3 of them within RADIUS_PX).
GATE_NEIGHBOURS = 6
#: The correction takes the median residual of this many placements nearest to a feature.
FLOW_NEIGHBOURS = 5
#: Placements further than this from a point are not its neighbours, px.
RADIUS_PX = 40.0
#: Fewest neighbours a median must have.
MIN_NEIGHBOURS = 3
#: The correction is made with at least this many coherent placements off the homography ...
MIN_COHERENT = 50
#: ... that are at least this share of all placements.
MIN_SHARE = 0.15


def residuals(origins: np.ndarray, found: np.ndarray, homography: np.ndarray) -> np.ndarray:
    """(M, 2) px: ``found - H(origins)`` of (M, 2) placements, H (3, 3)."""
    return found - transformed(homography, origins)


def parallax_share(alignment: Alignment | None) -> tuple[int, float]:
    """How many of the alignment's placements are off its homography coherently (see the
    module docstring), and their share of all placements; (0, 0.0) without a motion.
    """
    if alignment is None or alignment.motion is None or len(alignment.found) == 0:
        return 0, 0.0
    residual = residuals(alignment.origins, alignment.found, alignment.motion.homography)
    off = np.hypot(*residual.T) > OFF_MODEL_PX
    if off.sum() < MIN_COHERENT:  # (the common case: no neighbours needed)
        return int(off.sum()), float(off.mean())
    flow, count = local_median(
        alignment.found[off], alignment.found, residual, GATE_NEIGHBOURS, RADIUS_PX, True
    )
    agrees = (count >= MIN_NEIGHBOURS) & (np.hypot(*(residual[off] - flow).T) < AGREE_PX)
    coherent = int(agrees.sum())
    return coherent, coherent / len(residual)


def parallax_coordinates(alignment: Alignment | None, points: np.ndarray) -> np.ndarray | None:
    """(N, 2) px: ``points`` of frame 2 ((N, 2) px) seen from frame 1 by the alignment's
    local motion, ``H^-1 (p - flow(p))`` (module docstring; ``H^-1 p`` where fewer than
    MIN_NEIGHBOURS placements are near); None where the alignment shows no parallax: fewer
    coherent placements (:func:`parallax_share`) than MIN_COHERENT or MIN_SHARE of all.
    """
    coherent, share = parallax_share(alignment)
    if alignment is None or alignment.motion is None:
        return None
    if coherent < MIN_COHERENT or share < MIN_SHARE:
        return None
    points = np.asarray(points, np.float64).reshape(-1, 2)
    homography = alignment.motion.homography
    flow, count = local_median(
        points,
        alignment.found,
        residuals(alignment.origins, alignment.found, homography),
        FLOW_NEIGHBOURS,
        RADIUS_PX,
        False,
    )
    flow[count < MIN_NEIGHBOURS] = 0.0
    return transformed(np.linalg.inv(homography), points - flow)
