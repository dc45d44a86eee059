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

(:meth:`ParallaxField.seen_from_first`). Two kinds of placement are off H without parallax:

* lost ones (LK's failures), whose residuals are scattered: a placement counts as parallax
  only if it is off H by more than ``off_model_px`` *and* agrees within ``agree_px`` with the median
  of its GATE_NEIGHBOURS nearest other placements (coherent);
* slipped ones, on a repeated structure (a lattice tower, a brick wall, a page of text): LK
  can converge a period away, the whole structure coherently. There frame 2 looks the same at
  the placement and where H puts it, so a placement off H whose 13 x 13 px neighbourhood in
  frame 2 correlates with the one at ``H(origin)`` by ``ambiguous_ncc`` or more is ambiguous: it
  neither counts nor votes in the flow. (Measured on bench/quality.py's pairs: coherent
  placements of the stereo pair correlate at a median of 0.08, 90 % below 0.50; the slipped
  clusters of the homography pairs at medians of 0.53-0.92, every one of their placements
  wrong.)

The correction is made when at least ``min_coherent`` coherent, unambiguous placements remain
and they are at least ``min_share`` of all placements (the ``parallax.*`` settings,
:class:`~dac_ros.tuning.ParallaxConfig`).
"""

from __future__ import annotations

from dataclasses import dataclass
from dataclasses import field as dataclass_field

import numpy as np

from .kernels.neighbours import local_median
from .patches import PATCH_HALF, correlation
from .prior import transformed
from .tracks import Alignment
from .tuning import ParallaxConfig
from .visibility import carried_positions

__all__ = [
    "DEFAULT_PARALLAX",
    "FLOW_NEIGHBOURS",
    "GATE_NEIGHBOURS",
    "MIN_NEIGHBOURS",
    "PATCH_HALF",
    "RADIUS_PX",
    "ParallaxField",
    "agreeing",
    "coherent_seen_from_first",
    "neighbourhood_correlation",
    "parallax_field",
    "placed_seen_from_first",
]

#: The check's settings when none are given: ``parallax.*``.
DEFAULT_PARALLAX = ParallaxConfig()
#: A frame-2 feature is one of the alignment's placements within this distance of it, px.
OWN_PX = 1e-3
#: A placement is coherent by the median of this many nearest other placements (at least
#: MIN_NEIGHBOURS within RADIUS_PX).
GATE_NEIGHBOURS = 6
#: The correction takes the median residual of this many placements nearest to a feature.
FLOW_NEIGHBOURS = 5
#: Placements further than this from a point are not its neighbours, px.
RADIUS_PX = 40.0
#: Fewest neighbours a median must have.
MIN_NEIGHBOURS = 3


@dataclass(frozen=True)
class ParallaxField:
    """The alignment's residual field: ``sites`` (K, 2) px in frame 2, the placements that vote
    (all but the ambiguous ones off the homography), ``offsets`` (K, 2) px their residuals from
    ``homography`` (3, 3, frame 1 -> frame 2); ``coherent`` placements off it coherently, a
    ``share`` of all the alignment's placements; ``settings`` the check's;
    ``coherent_sites`` (C, 2) px those placements in frame 2 and ``coherent_origins`` (C, 2)
    px where they came from in frame 1.
    """

    sites: np.ndarray
    offsets: np.ndarray
    homography: np.ndarray
    coherent: int
    share: float
    settings: ParallaxConfig = DEFAULT_PARALLAX
    coherent_sites: np.ndarray = dataclass_field(default_factory=lambda: np.zeros((0, 2)))
    coherent_origins: np.ndarray = dataclass_field(default_factory=lambda: np.zeros((0, 2)))

    @property
    def shows_parallax(self) -> bool:
        """At least ``min_coherent`` coherent placements, and ``min_share`` of all."""
        return self.coherent >= self.settings.min_coherent and self.share >= self.settings.min_share

    def flow(self, points: np.ndarray) -> np.ndarray:
        """(N, 2) px: the median offset of the FLOW_NEIGHBOURS sites nearest to each of
        ``points`` ((N, 2) px in frame 2, within RADIUS_PX); 0 with fewer than MIN_NEIGHBOURS.
        """
        flow, count = local_median(
            points, self.sites, self.offsets, FLOW_NEIGHBOURS, RADIUS_PX, False
        )
        flow[count < MIN_NEIGHBOURS] = 0.0
        return flow

    def seen_from_first(self, points: np.ndarray) -> np.ndarray:
        """(N, 2) px: frame 2's ``points`` ((N, 2) px) seen from frame 1 by the local motion,
        ``H^-1 (p - flow(p))``.
        """
        points = np.asarray(points, np.float64).reshape(-1, 2)
        return transformed(np.linalg.inv(self.homography), points - self.flow(points))


def parallax_field(
    alignment: Alignment | None, gray: np.ndarray, settings: ParallaxConfig = DEFAULT_PARALLAX
) -> ParallaxField | None:
    """The residual field of ``alignment`` in frame 2 (``gray``, (H, W) uint8, where it placed
    the features), with its coherent placements (module docstring); None without a motion.
    """
    if alignment is None or alignment.motion is None:
        return None
    homography = np.asarray(alignment.motion.homography, np.float64)
    found = np.asarray(alignment.found, np.float64).reshape(-1, 2)
    origins = np.asarray(alignment.origins, np.float64).reshape(-1, 2)
    predicted = transformed(homography, origins)
    residual = found - predicted
    off = np.hypot(*residual.T) > settings.off_model_px
    if not off.any():  # (the common case: nothing to correlate or count)
        return ParallaxField(found, residual, homography, 0, 0.0, settings)
    ambiguous = np.zeros(len(found), bool)
    correlated = neighbourhood_correlation(gray, found[off], predicted[off])
    ambiguous[off] = correlated >= settings.ambiguous_ncc
    voting = ~ambiguous
    sites, offsets = found[voting], residual[voting]
    candidates = off & voting
    median, count = local_median(
        found[candidates], sites, offsets, GATE_NEIGHBOURS, RADIUS_PX, True
    )
    close = np.hypot(*(residual[candidates] - median).T) < settings.agree_px
    coherent = np.flatnonzero(candidates)[(count >= MIN_NEIGHBOURS) & close]
    return ParallaxField(
        sites,
        offsets,
        homography,
        len(coherent),
        len(coherent) / len(found),
        settings,
        found[coherent],
        origins[coherent],
    )


def placed_seen_from_first(
    field: ParallaxField, alignment: Alignment, points: np.ndarray
) -> np.ndarray:
    """(N, 2) px: frame 2's features ``points`` (N, 2) px seen from frame 1, the coordinates
    the aligned prior gives DAC: a feature that is one of ``alignment``'s placements (within
    OWN_PX of ``found_k``) at that placement's origin ``origin_k``, its own motion, which its
    neighbours' median only estimates (near a depth edge, or where the scene looms, by
    several px); any other :meth:`ParallaxField.seen_from_first`.
    """
    points = np.asarray(points, np.float64).reshape(-1, 2)
    return _at_own_origins(
        points, field.seen_from_first(points), alignment.found, alignment.origins
    )


def coherent_seen_from_first(
    field: ParallaxField, points: np.ndarray, seen: np.ndarray
) -> np.ndarray:
    """(N, 2) px: ``seen`` ((N, 2) px, frame 2's ``points`` seen from frame 1 by the
    homography) with each feature that is one of ``field``'s coherent placements (within
    OWN_PX of one) at that placement's origin, its own motion.

    Where the field shows no parallax (too few such placements for a field: an object that
    moves on its own over a small part of the frame, one box nearer than the rest), these
    placements still agree with each other and not with the homography; seen through it,
    they lie their own motion's residual away from their twins (tens of px), beyond
    DAC's delta-sphere.
    """
    points = np.asarray(points, np.float64).reshape(-1, 2)
    seen = np.array(seen, np.float64).reshape(-1, 2)
    return _at_own_origins(points, seen, field.coherent_sites, field.coherent_origins)


def _at_own_origins(
    points: np.ndarray, seen: np.ndarray, found: np.ndarray, origins: np.ndarray
) -> np.ndarray:
    """``seen`` (N, 2) px, changed in place: each of ``points`` (N, 2) px within OWN_PX of one
    of the placements ``found`` (K, 2) px at that placement's origin (``origins``, (K, 2) px).
    """
    found = np.asarray(found, np.float64).reshape(-1, 2)
    if not len(points) or not len(found):
        return seen
    back, count = local_median(
        points, found, np.asarray(origins, np.float64).reshape(-1, 2) - found, 1, OWN_PX, False
    )
    placed = count > 0
    seen[placed] = points[placed] + back[placed]
    return seen


def agreeing(
    field: ParallaxField, alignment: Alignment, first: np.ndarray, second: np.ndarray
) -> np.ndarray:
    """(M,) bool: the matches that agree with the local motion of ``alignment``'s placements.

    A match ``first`` (M, 2) px in frame 1 -> ``second`` (M, 2) px in frame 2 agrees if

        |seen_from_first(second) - first| <= agree_px          (the neighbours' median), or
        |A first + t - second| <= affine_agree_px              (their affine motion)

    with ``[A | t]`` the least-squares affine fit of the placements nearest to ``first``
    (:func:`~dac_ros.visibility.carried_positions`). The median follows a shift only; where
    the scene looms (a camera driving forward) or turns, the residual field changes by
    several px between neighbours and only the affine fit says where a feature goes.
    """
    first = np.asarray(first, np.float64).reshape(-1, 2)
    second = np.asarray(second, np.float64).reshape(-1, 2)
    settings = field.settings
    agree = np.hypot(*(field.seen_from_first(second) - first).T) <= settings.agree_px
    doubted = np.flatnonzero(~agree)
    if len(doubted) and len(alignment.origins):
        carried = carried_positions(first[doubted], alignment.origins, alignment.found)
        with np.errstate(invalid="ignore"):
            agree[doubted] = np.hypot(*(carried - second[doubted]).T) <= settings.affine_agree_px
    return agree


def neighbourhood_correlation(
    gray: np.ndarray, first: np.ndarray, second: np.ndarray
) -> np.ndarray:
    """(M,) normalised cross-correlation, in [-1, 1], of ``gray``'s (2 PATCH_HALF + 1)^2 px
    neighbourhoods at ``first`` and at ``second`` ((M, 2) px each; :func:`~dac_ros.patches.
    correlation` within one frame).
    """
    return correlation(gray, first, gray, second)
