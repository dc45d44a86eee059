"""Matches that move with their neighbours: DAC's continuity constraint, checked after it.

DAC's maps are topology-preserving: in the paper's reading, neighbouring features of one
image are matched to neighbouring features of the other, and its displacement update moves a
winner's neighbours with it. What the maps do not ensure is that each *single* match moves
like the matches around it: a feature whose true counterpart was not detected wins the
nearest similar-looking one, a few px off (on ``bench/quality.py``'s consecutive pairs, 61 of
DAC's 68 wrong matches erred by 3-9 px, and 56 had no feature of frame 2 within 1.5 px of the
truth). The check compares each match with its neighbours, without a global model, so every
coherent motion is kept (parallax, several planes, independently moving objects) where a
RANSAC model keeps one.

For a match of ``s`` (frame 1, px) with ``q`` (frame 2, px), displacement ``m = q - s``, its
:data:`NEIGHBOURS` nearest *other* matches ``(s_k, m_k)`` within :data:`RADIUS_PX` give

    m_k = B (s_k - s) + t          (least squares, :func:`~dac_ros.kernels.affine.affine_fits`;
                                    the sites :data:`FIT_RESIDUAL_PX` off a fit leave the next)

over those that move within :data:`MEDIAN_PX` of their median motion (the surface most of
them are on), and once more over the others (at a depth edge or a moving object's outline,
the surface beside it). The match is *coherent* when ``|m - t| <= tolerance_px`` for either
fit of at least :data:`MIN_NEIGHBOURS` sites; a match with fewer neighbours than that on the
first is not judged (kept).
"""

from __future__ import annotations

import numpy as np

from .kernels.affine import affine_fits
from .kernels.neighbours import local_median

__all__ = [
    "FIT_RESIDUAL_PX",
    "MEDIAN_PX",
    "MIN_NEIGHBOURS",
    "NEIGHBOURS",
    "RADIUS_PX",
    "coherent",
    "residuals",
]

#: The matches a match is compared with: the nearest this many other ones ...
NEIGHBOURS = 12
#: ... within this distance in frame 1 (px): a short reach keeps one surface on thin
#: structures (on the motorcycle stereo pair 120 px dropped 4 % of the correct matches, 40 px
#: 0.6 %).
RADIUS_PX = 40.0
#: The first fit takes the neighbours that move within this of their median motion (px).
MEDIAN_PX = 8.0
#: A fit's sites this far from it (px) leave the next (wrong matches among the neighbours).
FIT_RESIDUAL_PX = 3.0
#: Fewest sites a fit must keep to judge a match.
MIN_NEIGHBOURS = 4
#: The fits' ridges (:func:`~dac_ros.kernels.affine.affine_fits`): on ``B`` and on ``t``.
_RIDGE_LINEAR, _RIDGE_SHIFT = 1e-6, 1e-12


def residuals(sites: np.ndarray, moved: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each match's distance from its neighbours' motion (module docstring).

    Parameters
    ----------
    sites, moved : (M, 2) float
        The matches' positions in frame 1 and frame 2, px (finite).

    Returns
    -------
    first, beside : (M,) float64
        ``|m - t|`` px for the fit of the surface most neighbours are on (0 where it kept
        fewer than :data:`MIN_NEIGHBOURS` sites: not judged) and for the surface beside
        (inf where that fit kept fewer).
    """
    sites = np.asarray(sites, np.float64).reshape(-1, 2)
    moved = np.asarray(moved, np.float64).reshape(-1, 2)
    if sites.shape != moved.shape:
        raise ValueError(f"sites {sites.shape} and moved {moved.shape} differ")
    motion = moved - sites
    if not len(sites):
        return np.zeros(0), np.zeros(0)
    typical, _, nearest = local_median(
        sites, sites, motion, NEIGHBOURS, RADIUS_PX, True, with_sites=True
    )
    taken = nearest >= 0
    nearest = np.where(taken, nearest, 0)
    offsets = sites[nearest] - sites[:, None, :]  # (M, k, 2)
    targets = motion[nearest]  # (M, k, 2)
    alike = np.sum((targets - typical[:, None, :]) ** 2, axis=-1) <= MEDIAN_PX**2
    fit, count = affine_fits(
        offsets, targets, taken & alike, FIT_RESIDUAL_PX, _RIDGE_LINEAR, _RIDGE_SHIFT
    )
    first = np.hypot(*(motion - fit[:, 2, :]).T)
    first[count < MIN_NEIGHBOURS] = 0.0
    fit, count = affine_fits(
        offsets, targets, taken & ~alike, FIT_RESIDUAL_PX, _RIDGE_LINEAR, _RIDGE_SHIFT
    )
    beside = np.hypot(*(motion - fit[:, 2, :]).T)
    beside[count < MIN_NEIGHBOURS] = np.inf
    return first, beside


def coherent(sites: np.ndarray, moved: np.ndarray, tolerance_px: float) -> np.ndarray:
    """(M,) bool: the matches ``sites`` -> ``moved`` ((M, 2) px each) within
    ``tolerance_px`` of their neighbours' motion on either surface (:func:`residuals`).
    """
    if not tolerance_px > 0:
        raise ValueError(f"tolerance_px must be > 0, got {tolerance_px!r}")
    first, beside = residuals(sites, moved)
    return (first <= tolerance_px) | (beside <= tolerance_px)
