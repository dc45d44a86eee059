"""DAC twice: the first run's matches give the two-view geometry, the second matches under it.

The paper's DAC (:func:`dac_ros.dac.match`) matches by attributes and lightly weighted
coordinates, so a scene with depth defeats it where the parallax exceeds the spacing of the
points: on the paper's own synthetic protocol (sec. 3, ``bench/table1.py``) a 2-D motion
model fitted on the *true* matches still leaves 40 % of N = 100 points wrong. The motion of a
rigid scene is not a 2-D map but an epipolar geometry: the match of image 1's point x1 lies on
the line ``l2 = F x1`` of image 2 (``x2^T F x1 = 0``), wherever its depth puts it along the
line. :func:`match_with_refit`

1. runs DAC as given;
2. fits F (or the essential matrix E when the camera matrix K is known,
   ``F = K^-T E K^-1``) to its matches with MAGSAC; in small sets (at most
   :data:`SEARCH_MAX_POINTS` a side, where a few wrong matches among a dozen leave MAGSAC
   nothing to go on) also searches F among DAC's candidates (:func:`searched_model`) and takes
   it where it pairs up more of *all* the points (:func:`epipolar_support`) than MAGSAC's
   does, by :data:`SEARCH_MARGIN`; where a homography explains the inliers
   (a plane, a pure rotation: F is then not determined), or where an affine map leaves
   little parallax beyond the lines' noise, the first run stands;
3. otherwise runs DAC again on geometric attributes, in pixels: for image 1's point, the
   coordinates of its epipolar line in the pencil through image 2's epipole e2
   (:func:`pencil_coordinates`) and its position predicted by the affine map of the
   inliers, weighted by ``position_weight``; for image 2's point, the coordinates of the
   line through e2 and the point, and its position. The distance between the two is then
   about the point's distance from the epipolar line, plus ``position_weight`` times the
   parallax the affine map leaves.

The first run's continuity (the neighbourhood) finds the motion; the second run's competition
and uniqueness resolve the points along each line.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Literal

import cv2
import numpy as np
from numpy.typing import ArrayLike

from . import dac

__all__ = [
    "REFIT_CONFIG",
    "RefitResult",
    "epipolar_support",
    "match_with_refit",
    "pencil_coordinates",
    "searched_model",
    "spreads",
]

Model = Literal["fundamental", "essential", "none"]

#: The second run's DAC settings, in pixels of the geometric attributes (tuned on
#: ``bench/table1.py``'s protocol with seeds 100-109; the tables report seeds 0-4).
REFIT_CONFIG = dac.DacConfig(
    alpha=(0.3, 0.03),
    rho=(30.0, 3.0),
    delta=(20.0, 5.0),
    update="displacement",
    max_epochs=50,
    spatial_columns=(0, 1),
)

#: Fewest matches a model is fitted to, and fewest inliers it must keep.
MIN_MATCHES = {"fundamental": 8, "essential": 6}
#: Floor of the balanced position weight (an exact F would make it 0).
MIN_POSITION_WEIGHT = 0.02
#: Floor of sigma_line (:func:`spreads`), px: an exact fit leaves 0.
MIN_SIGMA_LINE_PX = 0.05
#: Share of F's inliers that a homography must explain for the scene to count as planar.
PLANAR_SHARE = 0.95
#: Beyond this many point spreads the epipole counts as at infinity (parallel lines).
FAR_EPIPOLE_SPREADS = 1e3
#: The search (:func:`searched_model`) runs where neither image has more points than this:
#: its support costs N1 x N2 per hypothesis, and beyond, MAGSAC has matches enough.
SEARCH_MAX_POINTS = 30
#: ... over this many minimal sets (7 points for F, 5 for E: as likely to be all right in a
#: quarter of the draws), each point paired with one of its this many candidates (the
#: image-2 points nearest to what NN12's neuron learned), the best this many polished.
SEARCH_HYPOTHESES = {"fundamental": 1000, "essential": 250}
SEARCH_CANDIDATES = 2
SEARCH_POLISHED = 5
#: Support counts a pair within this many ``threshold_px`` of both its epipolar lines.
SUPPORT_THRESHOLDS = 2.0
#: The searched model replaces MAGSAC's where it pairs up this many points more (tuned on
#: ``bench/table1.py``'s protocol, seeds 10-29 and 100-109: 0 to 2 took N = 10 from 83 % to
#: 91-96 % noiseless and from 79 % to 79-86 % with 1 px of noise, 1 best).
SEARCH_MARGIN = 1.0
#: RANSAC iterations of E fitted again to a model's pairs (the 5-point solver is slow).
POLISH_ITERATIONS = 50
#: Fewest of DAC's matches a searched model must keep: the affine map's sites.
MIN_AFFINE_SITES = 4


@dataclass(frozen=True)
class RefitResult:
    """Outcome of :func:`match_with_refit`.

    Attributes
    ----------
    result : DacResult
        The second run (the first where no model was fitted: ``model == "none"``).
    first : DacResult
        The first run, DAC as given.
    model : {"fundamental", "essential", "none"}
        What the second run matched under; "none": no second run (see ``reason``).
    matrix : (3, 3) float64 or None
        F (``x2^T F x1 = 0``, pixels; from E and K for "essential"), where one was fitted.
    inliers : (M1,) bool
        Which of ``first.matches`` the model kept.
    reason : str
        Why there was no second run ("" where there was).
    parallax_ratio : float
        ``sigma_position / sigma_line`` of the inliers (:func:`spreads`); NaN without F.
    searched : bool
        True where the model is the search's (:func:`searched_model`), not MAGSAC's.
    """

    result: dac.DacResult
    first: dac.DacResult
    model: Model
    matrix: np.ndarray | None
    inliers: np.ndarray
    reason: str
    parallax_ratio: float
    searched: bool = False


def match_with_refit(
    pos1: ArrayLike,
    attr1: ArrayLike,
    pos2: ArrayLike,
    attr2: ArrayLike,
    *,
    config: dac.DacConfig | None = None,
    camera_matrix: ArrayLike | None = None,
    threshold_px: float = 1.5,
    position_weight: float | None = None,
    min_parallax_ratio: float = 8.0,
    refit_config: dac.DacConfig = REFIT_CONFIG,
    seed: int = 0,
) -> RefitResult:
    """DAC, a two-view model fitted on its matches, and DAC again under the model.

    The model is MAGSAC's on DAC's matches; where neither image has more than
    :data:`SEARCH_MAX_POINTS` points, the one :func:`searched_model` finds among DAC's
    candidates replaces it if it pairs up :data:`SEARCH_MARGIN` more of all the points
    (``RefitResult.searched``). The checks of the module docstring apply to either.

    Parameters
    ----------
    pos1, attr1, pos2, attr2
        As for :func:`dac_ros.dac.match` (positions (N, 2) in pixels, attributes (N, d)).
    config : DacConfig, optional
        The first run's settings (default: :class:`DacConfig`'s).
    camera_matrix : (3, 3) array, optional
        K of both images, pixels: fit E (5 degrees of freedom) instead of F (7).
    threshold_px : float
        MAGSAC's inlier distance from the epipolar line (``cv2.USAC_MAGSAC``; also the
        homography check's transfer distance), px. 1.5 suits points with up to about 1 px of
        noise; beyond, about twice the noise: a threshold below the noise cuts the inliers
        short, so the lines look more precise than they are, the parallax ratio passes and
        the second run runs where it loses (``bench/table1.py``'s noise sweep at 2-4 px lost
        up to 25 points at 1.5 px, none at twice the noise).
    position_weight : float, optional
        Weight of the affine-predicted position beside the epipolar coordinates (0: the line
        alone decides). None: ``sigma_line / sigma_position`` of the model's inliers
        (:func:`spreads`), so that each term counts by how well it predicts.
    min_parallax_ratio : float
        The second run only where ``sigma_position / sigma_line`` reaches this: where a 2-D
        map leaves little parallax beyond the noise, the line adds little and its error
        costs more (on ``bench/table1.py``'s motion sweep, tuning seeds, the second run
        lost about 4 points where the median ratio was 3-6, and gained 3-43 at 14-50).
    refit_config : DacConfig
        The second run's settings.
    seed : int
        Seeds both runs' presentation orders (it replaces ``config``'s and
        ``refit_config``'s seed) and the homography check's RANSAC (``cv2.setRNGSeed``;
        MAGSAC seeds itself).

    Returns
    -------
    RefitResult

    Raises
    ------
    ValueError
        As :func:`dac_ros.dac.match`; a threshold that is not positive, a negative position
        weight, a camera matrix that is not a finite invertible 3 x 3 array.

    Examples
    --------
    >>> from dac_ros.testing import synthetic_pair, correct_rate
    >>> from dac_ros.dac import DacConfig
    >>> a, b, truth = synthetic_pair(70, seed=3)
    >>> first = DacConfig(alpha=(0.1, 0.1), rho=(150.0, 3.0), delta=(300.0, 3.0), max_epochs=50)
    >>> refit = match_with_refit(a, a, b, b, config=first)
    >>> refit.model, round(correct_rate(refit.first.matches, truth), 2)
    ('fundamental', 0.51)
    >>> round(correct_rate(refit.result.matches, truth), 2)
    0.93
    """
    if not threshold_px > 0 or (position_weight is not None and not position_weight >= 0):
        raise ValueError(
            f"threshold_px must be > 0 and position_weight >= 0, got {threshold_px!r}, "
            f"{position_weight!r}"
        )
    k = None if camera_matrix is None else _checked_camera(camera_matrix)
    first = dac.match(
        pos1, attr1, pos2, attr2, config=replace(config or dac.DacConfig(), seed=seed)
    )
    p1 = np.asarray(pos1, np.float64).reshape(-1, 2)
    p2 = np.asarray(pos2, np.float64).reshape(-1, 2)
    cv2.setRNGSeed(seed)
    matrix, inliers, reason = _fitted_model(p1, p2, first.matches, k, threshold_px)
    searched = False
    if max(len(p1), len(p2)) <= SEARCH_MAX_POINTS and len(first.matches) >= MIN_AFFINE_SITES:
        a2 = np.asarray(attr2, np.float64).reshape(len(p2), -1)
        found = searched_model(p1, p2, a2, first, k, threshold_px, seed=seed)
        tau = SUPPORT_THRESHOLDS * threshold_px
        if found is not None and (
            matrix is None or found[1] > _polished(matrix, p1, p2, k, tau)[1] + SEARCH_MARGIN
        ):
            checked = _checked_search(p1, p2, first.matches, found[0], k, threshold_px)
            if checked[0] is not None or matrix is None:
                matrix, inliers, reason = checked
                searched = matrix is not None
    if matrix is None:
        return RefitResult(first, first, "none", None, inliers, reason, np.nan, searched)
    kept = first.matches[inliers]
    predicted = _affine_prediction(p1[kept[:, 0]], p2[kept[:, 1]], p1)
    sigma_line, sigma_position = spreads(
        matrix, p1[kept[:, 0]], p2[kept[:, 1]], predicted[kept[:, 0]]
    )
    ratio = sigma_position / sigma_line
    if ratio < min_parallax_ratio:
        reason = (
            f"a 2-D map explains the matches: parallax {sigma_position:.2f} px against "
            f"{sigma_line:.2f} px off the lines (ratio {ratio:.1f} < {min_parallax_ratio:g})"
        )
        return RefitResult(first, first, "none", matrix, inliers, reason, ratio, searched)
    weight = position_weight
    if weight is None:
        weight = float(np.clip(1.0 / ratio, MIN_POSITION_WEIGHT, 1.0))
    line1, line2 = pencil_coordinates(matrix, p1, p2)
    geo1 = np.column_stack([weight * predicted, line1])
    geo2 = np.column_stack([weight * p2, line2])
    second = dac.match(p1, geo1, p2, geo2, config=replace(refit_config, seed=seed))
    model: Model = "essential" if k is not None else "fundamental"
    return RefitResult(second, first, model, matrix, inliers, "", ratio, searched)


def epipolar_support(
    fundamental: np.ndarray, pos1: np.ndarray, pos2: np.ndarray, tau: float
) -> tuple[float, np.ndarray]:
    """How many of *all* the points a fundamental matrix pairs up: the support a model gets
    without knowing the correspondences.

    Each pair (i, j) scores ``max(0, 1 - (d_ij / tau)^2)``, d_ij the larger of x2_j's distance
    from the line ``F x1_i`` and x1_i's from ``F^T x2_j`` (px); the pairs are taken one to one,
    the best first (greedy), and the support is the sum of their scores. A model fitted to a
    minimal set of wrong pairs fits those exactly, but the other points' lines meet a point
    of the other image only by chance; the true one pairs up every point seen in both.

    Parameters
    ----------
    fundamental : (3, 3) float
    pos1, pos2 : (N1, 2), (N2, 2) float
        Points, px.
    tau : float
        Distance at which a pair stops counting, px.

    Returns
    -------
    support : float
    pairs : (P, 2) int64
        The pairs taken, (index into pos1, index into pos2), best first.
    """
    d = np.maximum(
        _line_distances(fundamental, pos1, pos2), _line_distances(fundamental.T, pos2, pos1).T
    )
    score = np.clip(1.0 - (d / tau) ** 2, 0.0, None)
    flat = np.flatnonzero(score > 0)
    order = flat[np.argsort(-score.ravel()[flat], kind="stable")]
    taken1, taken2 = np.zeros(len(pos1), bool), np.zeros(len(pos2), bool)
    pairs = []
    total = 0.0
    for k in order:
        i, j = divmod(int(k), len(pos2))
        if not taken1[i] and not taken2[j]:
            taken1[i] = taken2[j] = True
            total += float(score[i, j])
            pairs.append((i, j))
    return total, np.asarray(pairs, np.int64).reshape(-1, 2)


def _line_distances(fundamental: np.ndarray, pos1: np.ndarray, pos2: np.ndarray) -> np.ndarray:
    """(N1, N2): distance of each pos2 point from each pos1 point's line ``F x1``, px."""
    lines = np.column_stack([pos1, np.ones(len(pos1))]) @ np.asarray(fundamental).T
    lines /= np.maximum(np.hypot(lines[:, 0], lines[:, 1]), 1e-12)[:, None]
    return np.abs(lines @ np.column_stack([pos2, np.ones(len(pos2))]).T)


def searched_model(
    pos1: np.ndarray,
    pos2: np.ndarray,
    attr2: np.ndarray,
    first: dac.DacResult,
    camera_matrix: np.ndarray | None,
    threshold_px: float,
    *,
    seed: int = 0,
) -> tuple[np.ndarray, float] | None:
    """F searched among DAC's candidates, for sets too small for MAGSAC on DAC's matches.

    With a dozen points, two or three wrong matches among DAC's leave no set that MAGSAC can
    tell apart: a 7-point fit passes through any 7 of them. The search looks beyond the
    matches: each point i of image 1 has as candidates the :data:`SEARCH_CANDIDATES` points
    of image 2 whose attributes lie nearest to what NN12's neuron i learned (its weight
    vector, ``first.weights1``); :data:`SEARCH_HYPOTHESES` minimal sets (7 points for F, 5 for E
    with ``camera_matrix``), each point with one of its candidates, give the models, scored
    by :func:`epipolar_support` over all points (``tau = SUPPORT_THRESHOLDS * threshold_px``);
    the best :data:`SEARCH_POLISHED` are fitted again to the pairs they support while that
    raises the support, and the best one is returned with its support (None where no set
    gave a model). Seeded by ``seed``; costs about N1 N2 per hypothesis.
    """
    n1, n2 = len(pos1), len(pos2)
    epipolar = "essential" if camera_matrix is not None else "fundamental"
    size = 5 if camera_matrix is not None else 7
    if n1 < size or n2 < size:
        return None
    tau = SUPPORT_THRESHOLDS * threshold_px
    learned = np.asarray(first.weights1, np.float64)
    gaps = np.sum((learned[:, None, :] - attr2[None, :, :]) ** 2, axis=2)
    count = min(SEARCH_CANDIDATES, n2)
    candidates = np.argsort(gaps, axis=1, kind="stable")[:, :count]
    rng = np.random.default_rng(seed)
    scored: list[tuple[float, int, np.ndarray]] = []
    for _ in range(SEARCH_HYPOTHESES[epipolar]):
        i = rng.choice(n1, size, replace=False)
        j = candidates[i, rng.integers(0, count, size)]
        if len(np.unique(j)) < size:
            continue
        for model in _minimal_models(pos1[i], pos2[j], camera_matrix):
            scored.append((epipolar_support(model, pos1, pos2, tau)[0], len(scored), model))
    scored.sort(key=lambda entry: (-entry[0], entry[1]))
    best: tuple[np.ndarray, float] | None = None
    for _, _, model in scored[:SEARCH_POLISHED]:
        polished = _polished(model, pos1, pos2, camera_matrix, tau)
        if best is None or polished[1] > best[1]:
            best = polished
    return best


def _minimal_models(
    x1: np.ndarray, x2: np.ndarray, camera_matrix: np.ndarray | None
) -> list[np.ndarray]:
    """The F of a minimal set (7 points; 5 for E, as F): up to 3 (10) solutions, none for a
    degenerate set.
    """
    try:
        if camera_matrix is None:
            stacked, _ = cv2.findFundamentalMat(x1, x2, cv2.FM_7POINT)
            return _split(stacked)
        stacked, _ = cv2.findEssentialMat(x1, x2, camera_matrix, cv2.RANSAC, 0.999, 1e9)
    except cv2.error:  # collinear or coincident points
        return []
    k_inv = np.linalg.inv(camera_matrix)
    return [k_inv.T @ e @ k_inv for e in _split(stacked)]


def _split(stacked: np.ndarray | None) -> list[np.ndarray]:
    """(3k, 3) stacked solutions as k finite (3, 3) arrays."""
    if stacked is None or stacked.ndim != 2 or stacked.shape[1] != 3:
        return []
    models = [stacked[r : r + 3] for r in range(0, stacked.shape[0] - 2, 3)]
    return [m.astype(np.float64) for m in models if np.all(np.isfinite(m))]


def _polished(
    model: np.ndarray,
    pos1: np.ndarray,
    pos2: np.ndarray,
    camera_matrix: np.ndarray | None,
    tau: float,
    rounds: int = 3,
) -> tuple[np.ndarray, float]:
    """``model`` fitted again (8-point F; E by a short RANSAC) to the pairs it supports, while
    that raises its :func:`epipolar_support`; (model, support).
    """
    support, pairs = epipolar_support(model, pos1, pos2, tau)
    for _ in range(rounds):
        if len(pairs) < 8:
            break
        x1, x2 = pos1[pairs[:, 0]], pos2[pairs[:, 1]]
        try:
            if camera_matrix is None:
                refitted, _ = cv2.findFundamentalMat(x1, x2, cv2.FM_8POINT)
            else:
                essential, _ = cv2.findEssentialMat(
                    x1, x2, camera_matrix, cv2.RANSAC, 0.99, tau, POLISH_ITERATIONS
                )
                refitted = None
                if essential is not None and essential.shape[0] >= 3:
                    k_inv = np.linalg.inv(camera_matrix)
                    refitted = k_inv.T @ essential[:3] @ k_inv
        except cv2.error:
            break
        if refitted is None or refitted.shape != (3, 3) or not np.all(np.isfinite(refitted)):
            break
        again, again_pairs = epipolar_support(refitted, pos1, pos2, tau)
        if again <= support:
            break
        model, support, pairs = refitted, again, again_pairs
    return model, support


def _checked_search(
    p1: np.ndarray,
    p2: np.ndarray,
    matches: np.ndarray,
    matrix: np.ndarray,
    camera_matrix: np.ndarray | None,
    threshold_px: float,
) -> tuple[np.ndarray | None, np.ndarray, str]:
    """The searched ``matrix`` with its inliers among DAC's ``matches`` (both lines within
    ``threshold_px``), or None, and why: where it pairs up fewer points than
    :data:`MIN_MATCHES` asks of a fitted model (:func:`epipolar_support`), keeps fewer than
    :data:`MIN_AFFINE_SITES` of DAC's matches, or where a homography explains the pairs
    (as :func:`_fitted_model` does the inliers).
    """
    epipolar = "essential" if camera_matrix is not None else "fundamental"
    _, pairs = epipolar_support(matrix, p1, p2, threshold_px)
    x1, x2 = p1[matches[:, 0]], p2[matches[:, 1]]
    inliers = _pair_distances(matrix, x1, x2) <= threshold_px
    if len(pairs) < MIN_MATCHES[epipolar]:
        return None, inliers, f"the searched model pairs up {len(pairs)} points"
    if inliers.sum() < MIN_AFFINE_SITES:
        return None, inliers, f"the searched model keeps {inliers.sum()} of DAC's matches"
    y1, y2 = p1[pairs[:, 0]], p2[pairs[:, 1]]
    _, planar = cv2.findHomography(y1, y2, cv2.RANSAC, threshold_px)
    if planar is not None and planar.sum() >= PLANAR_SHARE * len(pairs):
        return None, inliers, f"a homography explains {planar.sum()} of {len(pairs)} pairs"
    return matrix, inliers, ""


def _pair_distances(fundamental: np.ndarray, x1: np.ndarray, x2: np.ndarray) -> np.ndarray:
    """(M,): for each pair, the larger of x2's distance from ``F x1`` and x1's from
    ``F^T x2``, px.
    """
    h1 = np.column_stack([x1, np.ones(len(x1))])
    h2 = np.column_stack([x2, np.ones(len(x2))])
    lines2, lines1 = h1 @ fundamental.T, h2 @ fundamental
    residual = np.abs(np.sum(lines2 * h2, axis=1))
    return np.maximum(
        residual / np.maximum(np.hypot(lines2[:, 0], lines2[:, 1]), 1e-12),
        residual / np.maximum(np.hypot(lines1[:, 0], lines1[:, 1]), 1e-12),
    )


def _checked_camera(camera_matrix: ArrayLike) -> np.ndarray:
    """K as a (3, 3) float64 array, or a ValueError that says what is wrong with it."""
    k = np.asarray(camera_matrix, np.float64)
    if k.shape != (3, 3) or not np.all(np.isfinite(k)):
        raise ValueError(f"camera_matrix must be a finite 3 x 3 array, got shape {k.shape}")
    if abs(np.linalg.det(k)) < 1e-12 * max(float(np.abs(k).max()), 1.0) ** 3:
        raise ValueError(f"camera_matrix must be invertible, got {k.tolist()}")
    return k


def spreads(
    fundamental: np.ndarray, x1: np.ndarray, x2: np.ndarray, predicted: np.ndarray
) -> tuple[float, float]:
    """RMS distances of matches from their epipolar lines and from a predicted position, px.

    ``sigma_line = sqrt(mean d(x2, F x1)^2)`` (at least ``MIN_SIGMA_LINE_PX``, for an
    exact fit) and ``sigma_position = sqrt(mean |x2 - predicted|^2)``: the noise the
    model leaves, and the parallax (with the noise) that a 2-D map leaves.

    Parameters
    ----------
    fundamental : (3, 3) float
    x1, x2, predicted : (M, 2) float
        Matches and x1's predicted positions in image 2, px.
    """
    lines = np.column_stack([x1, np.ones(len(x1))]) @ fundamental.T
    off_line = np.sum(lines * np.column_stack([x2, np.ones(len(x2))]), axis=1) / np.maximum(
        np.hypot(lines[:, 0], lines[:, 1]), 1e-12
    )
    sigma_line = max(float(np.sqrt(np.mean(off_line**2))), MIN_SIGMA_LINE_PX)
    sigma_position = float(np.sqrt(np.mean(np.sum((x2 - predicted) ** 2, axis=1))))
    return sigma_line, sigma_position


def pencil_coordinates(
    fundamental: np.ndarray, pos1: np.ndarray, pos2: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Coordinates of epipolar lines in image 2's pencil, in pixels, for both images' points.

    Image 1's point x1 has the line ``F x1``; image 2's point x2 the line ``e2 x x2`` through
    the epipole e2 (``F^T e2 = 0``). A line at normal angle phi is embedded as
    ``R / 2 (cos 2 phi, sin 2 phi)``, R the median distance of image 2's points from e2, so
    that two lines a small angle d phi apart are ``R sin(d phi)`` apart: their separation at
    the points' typical distance from the epipole (the doubled angle makes phi and phi + pi,
    one line, equal). An epipole beyond ``FAR_EPIPOLE_SPREADS`` point spreads (parallel
    lines) gives each line its signed distance from the points' centroid instead, and 0.

    Parameters
    ----------
    fundamental : (3, 3) float
    pos1, pos2 : (N1, 2), (N2, 2) float
        Points, px.

    Returns
    -------
    line1, line2 : (N1, 2), (N2, 2) float64
    """
    _, _, vt = np.linalg.svd(fundamental.T)
    epipole = vt[-1]
    lines1 = np.column_stack([pos1, np.ones(len(pos1))]) @ fundamental.T
    lines2 = np.cross(epipole, np.column_stack([pos2, np.ones(len(pos2))]))
    centroid = pos2.mean(axis=0) if len(pos2) else np.zeros(2)
    spread = float(np.sqrt(np.mean(np.sum((pos2 - centroid) ** 2, axis=1)))) if len(pos2) else 1.0
    far = abs(epipole[2]) * FAR_EPIPOLE_SPREADS * max(spread, 1.0) <= np.hypot(
        *(epipole[:2] - epipole[2] * centroid)
    )
    if far:
        normal = epipole[[1, 0]] * [-1.0, 1.0]
        normal /= np.linalg.norm(normal)
        return _offsets(lines1, normal, centroid), _offsets(lines2, normal, centroid)
    radius = float(np.median(np.hypot(*(pos2 - epipole[:2] / epipole[2]).T))) if len(pos2) else 1.0
    return _doubled_angle(lines1, radius), _doubled_angle(lines2, radius)


def _doubled_angle(lines: np.ndarray, radius: float) -> np.ndarray:
    phi = np.arctan2(lines[:, 1], lines[:, 0])
    return radius / 2 * np.column_stack([np.cos(2 * phi), np.sin(2 * phi)])


def _offsets(lines: np.ndarray, normal: np.ndarray, centroid: np.ndarray) -> np.ndarray:
    """Signed distance of the centroid from each (near-parallel) line, normals along ``normal``."""
    norms = np.hypot(lines[:, 0], lines[:, 1])
    norms = np.where(norms > 0, norms, 1.0)
    sign = np.where(lines[:, :2] @ normal < 0, -1.0, 1.0)
    offset = sign * (lines[:, :2] @ centroid + lines[:, 2]) / norms
    return np.column_stack([offset, np.zeros(len(lines))])


def _fitted_model(
    p1: np.ndarray,
    p2: np.ndarray,
    matches: np.ndarray,
    camera_matrix: np.ndarray | None,
    threshold_px: float,
) -> tuple[np.ndarray | None, np.ndarray, str]:
    """F (from E with ``camera_matrix``) fitted by MAGSAC to the matches, its inliers, and
    why there is none ("" where there is): too few matches or inliers, or a homography that
    explains the inliers (``PLANAR_SHARE``: a plane or a pure rotation leave F undetermined).
    """
    none = np.zeros(len(matches), bool)
    epipolar = "essential" if camera_matrix is not None else "fundamental"
    fewest = MIN_MATCHES[epipolar]
    if len(matches) < fewest:
        return None, none, f"{len(matches)} matches, fewer than {fewest}"
    x1, x2 = p1[matches[:, 0]], p2[matches[:, 1]]
    try:
        matrix, mask = _epipolar_fit(x1, x2, camera_matrix, threshold_px)
    except cv2.error as error:  # MAGSAC asserts on some degenerate sets (collinear, coincident)
        return None, none, f"MAGSAC failed: {str(error).strip().splitlines()[-1]}"
    if matrix is None:
        return None, none, f"MAGSAC found no {epipolar} matrix"
    inliers = mask.ravel().astype(bool)
    if inliers.sum() < fewest:
        return None, none, f"{inliers.sum()} inliers, fewer than {fewest}"
    _, planar = cv2.findHomography(x1[inliers], x2[inliers], cv2.RANSAC, threshold_px)
    if planar is not None and planar.sum() >= PLANAR_SHARE * inliers.sum():
        return None, inliers, f"a homography explains {planar.sum()} of {inliers.sum()} inliers"
    return matrix, inliers, ""


def _epipolar_fit(
    x1: np.ndarray, x2: np.ndarray, camera_matrix: np.ndarray | None, threshold_px: float
) -> tuple[np.ndarray | None, np.ndarray]:
    """F (or K^-T E K^-1) by MAGSAC and its inlier mask, or None."""
    if camera_matrix is None:
        matrix, mask = cv2.findFundamentalMat(x1, x2, cv2.USAC_MAGSAC, threshold_px, 0.999, 2000)
    else:
        essential, mask = cv2.findEssentialMat(
            x1, x2, camera_matrix, cv2.USAC_MAGSAC, 0.999, threshold_px
        )
        matrix = None
        if essential is not None and essential.shape[0] >= 3:
            k_inv = np.linalg.inv(camera_matrix)
            matrix = k_inv.T @ essential[:3] @ k_inv
    if matrix is None or matrix.shape != (3, 3) or mask is None:
        return None, np.zeros(len(x1), bool)
    return matrix, mask


def _affine_prediction(src: np.ndarray, dst: np.ndarray, points: np.ndarray) -> np.ndarray:
    """``points`` under the least-median affine map src -> dst (a shift where it fails)."""
    affine, _ = cv2.estimateAffine2D(src, dst, method=cv2.LMEDS)
    if affine is None:
        return points + np.median(dst - src, axis=0)
    return points @ affine[:, :2].T + affine[:, 2]
