"""What each feature DAC left unmatched is: hidden, gone out of view, or visible but
unconfirmed (the published occlusion maps, ``OcclusionMaps.msg``).

DAC's own occlusion map says a feature had no winner inside the delta-hypersphere. That is
also true of a visible feature whose attributes changed (scale under forward motion, light,
a depth edge) or whose counterpart SUSAN did not detect, so DAC's map alone does not say
"not visible". The matches say where the frame moved; each unmatched feature ``p`` of one
frame is carried into the other by the motion of its matched neighbours,

    p' = p + t,   moved_k - p = A (sites_k - p) + t   (least squares over the
                                                    :data:`NEIGHBOURS` nearest matches,
                                                    :func:`carried_positions`),

and then:

* ``p'`` outside the other frame: :data:`OUT_OF_VIEW` (it left the view; for the current
  frame: it came into view);
* else ``p'`` refined by Lucas-Kanade (:data:`REFINE_WINDOW`, one level; kept where it stays
  within :data:`REFINE_PX`), and the normalised cross-correlation of the
  (2 :data:`~dac_ros.patches.PATCH_HALF` + 1)^2 neighbourhoods at ``p`` and ``p'`` (the
  second sampled through ``A``) says whether the same surface is there: at least
  ``visible_ncc``. Short of it, three more places are tried, the best correlation kept:
  the carry of the surface beside (the matches the fit left out, at a depth edge); ``p'``
  aligned with the neighbourhood sampled through ``A``
  (:func:`~dac_ros.patches.aligned_under_linear`, within :data:`ALIGN_PX` of the carry:
  under a rotation or a scale change OpenCV's axis-aligned window stops pixels off), or the
  carry itself; and where single neighbours that move otherwise would put it
  (:func:`_single_site_guesses`: a moving object's outline with too few matches for a
  surface of its own). At a depth edge half the neighbourhood may be the feature's own
  surface: a half correlating at least :data:`EDGE_HALF_NCC`
  (:func:`~dac_ros.patches.half_correlations`) counts too. Where the correlation is blind
  (it sees only part of the neighbourhood, which reaches beyond either frame; a second
  surface's matches are near; or the texture is too fine for the pixels,
  :data:`RESOLVED_NCC`) the way back decides: ``p'`` carried by the other frame's matches
  around it ends within :data:`CONSISTENT_PX` of ``p`` (a nearer surface that moves
  otherwise would carry it elsewhere), with a correlation of at least :data:`CONSISTENT_NCC`
  and a match of the other frame within :data:`BACK_SITE_PX` of ``p'``. Elsewhere the way
  back cannot see an occluder without matches of its own (something that came into view in
  front: the surface around it carries the way back). Seen: :data:`UNCONFIRMED`; not seen:
  :data:`OCCLUDED` (hidden), or :data:`OUT_OF_VIEW` where ``p'`` is within
  :data:`BORDER_PX` of the border.

A feature whose match DAC made and a check dropped (the parallax and coherence checks, the
refinement) is UNCONFIRMED instead of OCCLUDED where its neighbourhood correlates at least
``visible_ncc`` with the one at that match's other end: the surface is there, the match
failed the geometry (at a moving object's outline the neighbours' motion carries it to the
other surface). Features in matches are :data:`MATCHED`. With fewer than
:data:`MIN_MATCHES` matches nothing says where the frame moved, so nothing says a feature is
hidden either: every unmatched feature is UNCONFIRMED (DAC's own map, which a failed pair
fills with occluded features, stays in the winners).
"""

from __future__ import annotations

from typing import Literal, overload

import cv2
import numpy as np

from .kernels.affine import affine_fits
from .kernels.neighbours import local_median
from .patches import PATCH_HALF, aligned_under_linear, correlation, half_correlations
from .refine import HOMOGRAPHY_METHOD

__all__ = [
    "MATCHED",
    "OCCLUDED",
    "OUT_OF_VIEW",
    "UNCONFIRMED",
    "VISIBLE_NCC",
    "dac_states",
    "feature_states",
    "pair_states",
]

#: The states, as ``OcclusionMaps.msg`` numbers them.
OCCLUDED, MATCHED, UNCONFIRMED, OUT_OF_VIEW = 0, 1, 2, 3
#: Default ``occlusion.visible_ncc``: neighbourhoods at least this correlated are one surface.
VISIBLE_NCC = 0.7
#: Matches whose motion carries an unmatched feature: the nearest this many ...
NEIGHBOURS = 12
#: ... within this distance (px) and this close to their affine fit (px); a feature with
#: fewer than MIN_NEIGHBOURS of them is carried by the homography of all matches.
RADIUS_PX = 120.0
FIT_RESIDUAL_PX = 3.0
#: The first fit takes the neighbours that move within this of their median motion (px).
MEDIAN_PX = 8.0
MIN_NEIGHBOURS = 4
#: Fewer matches than this say nothing of the motion.
MIN_MATCHES = 8
#: Lucas-Kanade refinement of the carried position: window (px) and the largest move (px).
REFINE_WINDOW = 15
REFINE_PX = 6.0
#: The second alignment (through A) counts within this of the carried position (px): further,
#: a feature just inside an occluder slides out to the surface beside it (bench/quality.py's
#: consecutive occluder pairs, limit 2 / 3 / 4 / 6 px: recall 0.909 / 0.905 / 0.904 / 0.897,
#: precision 0.978 / 0.979 / 0.982 / 0.984; the larger motion's precision 0.960 / 0.968 /
#: 0.972 / 0.973).
ALIGN_PX = 3.0
#: A carried feature whose way back (by the other frame's matches around where it landed)
#: ends within this of where it started (px) is where its surface is: visible.
CONSISTENT_PX = 2.5
#: ... if its neighbourhood there still correlates this well: an occluder without features
#: of its own has only the surface around it to carry the way back.
CONSISTENT_NCC = 0.2
#: The way back counts only where a match of the other frame lies within this of where the
#: feature landed (px): further, it is the surface around an occluder that carries it.
BACK_SITE_PX = 20.0
#: At a depth edge a half neighbourhood (:func:`~dac_ros.patches.half_correlations`) this
#: correlated shows the feature's own surface: visible. Lower, the edge of an occluder that
#: came into view passes too (bench/quality.py's consecutive occluder pairs, 0.90 / 0.95 /
#: none: recall 0.888 / 0.905 / 0.917); without it a box's silhouette in a forward drive is
#: flagged (bench/forward.py fast: precision 0.920, against 0.902 with a rule that wanted
#: both halves to correlate, each at its own surface's motion).
EDGE_HALF_NCC = 0.95
#: A neighbourhood that correlates less than this with itself half a pixel away is a texture
#: the pixels barely resolve: the correlation cannot say a surface is not there (the small
#: drive of test/test_forward_scene.py: 36 visible features near its focus of expansion were
#: flagged without this rule, self-correlation median 0.70; the hidden features
#: bench/quality.py's occluder flags: median 0.91, 10th percentile 0.84).
RESOLVED_NCC = 0.8
#: An unseen feature carried to within this of the border (px) has left the view.
BORDER_PX = 3.0


def dac_states(occluded: np.ndarray, matched_indices: np.ndarray) -> np.ndarray:
    """(N,) uint8 states from DAC's occlusion map ``occluded`` (N,) bool alone: OCCLUDED
    where it has no winner, MATCHED at ``matched_indices`` (M,), UNCONFIRMED elsewhere.
    """
    state = np.full(len(occluded), UNCONFIRMED, np.uint8)
    state[matched_indices] = MATCHED
    state[np.asarray(occluded, bool)] = OCCLUDED
    return state


def pair_states(
    gray1: np.ndarray,
    gray2: np.ndarray,
    keypoints1: np.ndarray,
    keypoints2: np.ndarray,
    matches: np.ndarray,
    occluded1: np.ndarray,
    occluded2: np.ndarray,
    visible_ncc: float = VISIBLE_NCC,
    dropped: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Both frames' states: :func:`feature_states` of frame 1 into frame 2 and of frame 2
    into frame 1 (the matches reversed).

    Parameters
    ----------
    gray1, gray2 : (H, W) uint8
        The previous and the current frame.
    keypoints1, keypoints2 : (N1, 2), (N2, 2) float
        Their features, px (x = column, y = row).
    matches : (M, 2) int
        ``(i, j)``: keypoints1[i] matched with keypoints2[j].
    occluded1, occluded2 : (N1,), (N2,) bool
        DAC's occlusion maps (used only where the matches are too few).
    visible_ncc : float
        The correlation from which an unmatched feature counts as visible.
    dropped : (K, 2) int, optional
        Matches ``(i, j)`` that DAC made and a check dropped (the parallax and coherence
        checks, the refinement): a feature of one that would be OCCLUDED is UNCONFIRMED where
        its neighbourhood correlates at least ``visible_ncc`` with the one at the match's
        other end (its surface is there; the match failed the geometry).

    Returns
    -------
    states1, states2 : (N1,), (N2,) uint8
        OCCLUDED, MATCHED, UNCONFIRMED or OUT_OF_VIEW per feature.
    """
    matches = np.asarray(matches, np.int64).reshape(-1, 2)
    dropped = np.zeros((0, 2), np.int64) if dropped is None else np.asarray(dropped, np.int64)
    dropped = dropped.reshape(-1, 2)
    ends = []
    for own, other, column in ((keypoints1, keypoints2, 0), (keypoints2, keypoints1, 1)):
        end = np.full((len(own), 2), np.nan)
        end[dropped[:, column]] = np.asarray(other, np.float64).reshape(-1, 2)[
            dropped[:, 1 - column]
        ]
        ends.append(end)
    states1 = feature_states(
        gray1, gray2, keypoints1, keypoints2, matches, occluded1, visible_ncc, ends[0]
    )
    states2 = feature_states(
        gray2, gray1, keypoints2, keypoints1, matches[:, ::-1], occluded2, visible_ncc, ends[1]
    )
    return states1, states2


def feature_states(
    gray: np.ndarray,
    other_gray: np.ndarray,
    keypoints: np.ndarray,
    other_keypoints: np.ndarray,
    matches: np.ndarray,
    occluded: np.ndarray,
    visible_ncc: float = VISIBLE_NCC,
    dropped_ends: np.ndarray | None = None,
) -> np.ndarray:
    """(N,) uint8 states of ``keypoints`` (N, 2) px of ``gray`` against ``other_gray``
    (module docstring); ``matches`` (M, 2): (index into ``keypoints``, index into
    ``other_keypoints``); ``occluded`` (N,) bool, DAC's map of these features;
    ``dropped_ends`` (N, 2) px, where a dropped match put each feature in ``other_gray``
    (nan: none; :func:`pair_states`).
    """
    points = np.asarray(keypoints, np.float64).reshape(-1, 2)
    others = np.asarray(other_keypoints, np.float64).reshape(-1, 2)
    matches = np.asarray(matches, np.int64).reshape(-1, 2)
    states = dac_states(occluded, matches[:, 0])
    unmatched = np.flatnonzero(states != MATCHED)
    if len(matches) < MIN_MATCHES:
        states[unmatched] = UNCONFIRMED
        return states
    if not len(unmatched):
        return states
    sites, moved = points[matches[:, 0]], others[matches[:, 1]]
    carried, linear, beside, beside_linear = carried_positions(
        points[unmatched], sites, moved, with_linear=True, other_surface=True
    )
    height, width = other_gray.shape
    inside = _inside(carried, width, height, 0.0)
    states[unmatched[~inside]] = OUT_OF_VIEW
    if not inside.any():
        return states
    which = unmatched[inside]
    start, carried, linear = points[which], carried[inside], linear[inside]
    placed = refined_positions(gray, other_gray, start, carried)
    ncc = correlation(gray, start, other_gray, placed, linear)
    # at a depth edge the neighbours of the surface beside may carry it to where it is
    alternative = np.flatnonzero((ncc < visible_ncc) & _inside(beside[inside], width, height, 0.0))
    if len(alternative):
        other_start = beside[inside][alternative]
        other_linear = beside_linear[inside][alternative]
        other_placed = refined_positions(gray, other_gray, start[alternative], other_start)
        other_ncc = correlation(gray, start[alternative], other_gray, other_placed, other_linear)
        better = other_ncc > ncc[alternative]
        chosen = alternative[better]
        carried[chosen], linear[chosen] = other_start[better], other_linear[better]
        placed[chosen], ncc[chosen] = other_placed[better], other_ncc[better]
    # under a rotation or a scale change LK's axis-aligned window can stop pixels off
    retry = np.flatnonzero(ncc < visible_ncc)
    if len(retry):
        aligned = aligned_under_linear(
            gray, start[retry], other_gray, carried[retry], linear[retry]
        )
        near = np.hypot(*(aligned - carried[retry]).T) <= ALIGN_PX
        aligned_ncc = np.where(
            near, correlation(gray, start[retry], other_gray, aligned, linear[retry]), -1.0
        )
        # ... or drift off it at an edge, where the carry itself was right
        at_carry = correlation(gray, start[retry], other_gray, carried[retry], linear[retry])
        aligned = np.where((at_carry > aligned_ncc)[:, None], carried[retry], aligned)
        aligned_ncc = np.maximum(aligned_ncc, at_carry)
        better = aligned_ncc > ncc[retry]
        placed[retry[better]], ncc[retry[better]] = aligned[better], aligned_ncc[better]
    # at a moving object's outline the feature may move as one neighbour alone does
    retry = np.flatnonzero(ncc < visible_ncc)
    rows, guesses = _single_site_guesses(start[retry], carried[retry], linear[retry], sites, moved)
    if len(rows):
        rows = retry[rows]
        refined = refined_positions(gray, other_gray, start[rows], guesses)
        # at the outline LK's window sees the other surface too and may drift off the guess
        rows, found = np.r_[rows, rows], np.concatenate([refined, guesses])
        value = np.where(
            _inside(found, width, height, 0.0),
            correlation(gray, start[rows], other_gray, found, linear[rows]),
            -1.0,
        )
        order = np.lexsort((-value, rows))
        first = order[np.r_[True, rows[order][1:] != rows[order][:-1]]]
        better = value[first] > ncc[rows[first]]
        chosen = rows[first][better]
        placed[chosen], ncc[chosen] = found[first][better], value[first][better]
        carried[chosen] = found[first][better]
    seen = ncc >= visible_ncc
    # at a depth edge half the neighbourhood may show the feature's own surface
    rest = np.flatnonzero(~seen)
    halves = half_correlations(gray, start[rest], other_gray, placed[rest], linear[rest])
    seen[rest] = halves.max(axis=1, initial=-1.0) >= EDGE_HALF_NCC
    # the correlation is blind where it sees part of the neighbourhood (beyond a frame), two
    # surfaces (a second surface's matches near) or a texture the pixels barely resolve
    reach = PATCH_HALF * np.abs(linear).sum(axis=2).max(axis=1) + 1.0
    blind = ~_inside(start, gray.shape[1], gray.shape[0], PATCH_HALF + 1.0)
    blind |= ~_inside(placed, width, height, reach)
    blind |= np.all(np.isfinite(beside[inside]), axis=1)
    asked = np.flatnonzero(~seen & ~blind)
    blind[asked] = _too_fine(gray, start[asked])
    doubtful = np.flatnonzero(~seen & blind & (ncc >= CONSISTENT_NCC))
    _, near = local_median(carried[doubtful], moved, moved, 1, BACK_SITE_PX, False)
    doubtful = doubtful[near > 0]
    back = carried_positions(carried[doubtful], moved, sites)
    seen[doubtful] = np.hypot(*(back - start[doubtful]).T) <= CONSISTENT_PX
    at_border = ~_inside(carried, width, height, BORDER_PX)
    states[which] = np.where(seen, UNCONFIRMED, np.where(at_border, OUT_OF_VIEW, OCCLUDED))
    if dropped_ends is not None:
        again = np.flatnonzero((states == OCCLUDED) & np.all(np.isfinite(dropped_ends), axis=1))
        alike = correlation(gray, points[again], other_gray, dropped_ends[again]) >= visible_ncc
        states[again[alike]] = UNCONFIRMED
    return states


def _too_fine(gray: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(P,) bool: the neighbourhoods of ``points`` (P, 2) px in ``gray`` correlate less than
    :data:`RESOLVED_NCC` with themselves half a pixel away (the lesser of the two diagonal
    shifts): a texture the pixels barely resolve (far surfaces, as near a forward drive's
    focus of expansion), where a true position correlates little either.
    """
    if not len(points):
        return np.zeros(0, bool)
    shifted = [correlation(gray, points, gray, points + step) for step in ((0.5, 0.5), (0.5, -0.5))]
    return np.minimum(*shifted) < RESOLVED_NCC


def _single_site_guesses(
    points: np.ndarray,
    carried: np.ndarray,
    linear: np.ndarray,
    sites: np.ndarray,
    moved: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Where single neighbours that move otherwise would carry ``points`` (P, 2) px: for
    each point ``p`` carried to ``carried`` (P, 2) by ``A`` (``linear``, (P, 2, 2)), each of
    its :data:`NEIGHBOURS` nearest sites ``s_k`` (within :data:`RADIUS_PX`; ``sites`` ->
    ``moved``, (M, 2) px) whose motion is more than :data:`FIT_RESIDUAL_PX` off the carry,
    ``|moved_k - (carried + A (s_k - p))| > FIT_RESIDUAL_PX``, gives ``p + moved_k - s_k``.

    Returns ``(rows (G,) int, guesses (G, 2) px)``: the point each guess is of.
    """
    if not len(points) or not len(sites):
        return np.zeros(0, np.int64), np.zeros((0, 2))
    _, _, nearest = local_median(
        points, sites, moved - sites, NEIGHBOURS, RADIUS_PX, False, with_sites=True
    )
    taken = nearest >= 0
    nearest = np.where(taken, nearest, 0)
    offsets = sites[nearest] - points[:, None, :]  # (P, k, 2)
    predicted = carried[:, None, :] + np.einsum("pij,pkj->pki", linear, offsets)
    off = taken & (np.hypot(*np.moveaxis(moved[nearest] - predicted, -1, 0)) > FIT_RESIDUAL_PX)
    rows, column = np.nonzero(off)
    site = nearest[rows, column]
    return rows, points[rows] + moved[site] - sites[site]


def _inside(points: np.ndarray, width: int, height: int, margin: float | np.ndarray) -> np.ndarray:
    """(P,) bool: ``points`` (P, 2) px at least ``margin`` px (one, or (P,): one each) inside
    a width x height frame.
    """
    return (
        np.all(np.isfinite(points), axis=1)
        & (points[:, 0] >= margin)
        & (points[:, 0] <= width - 1 - margin)
        & (points[:, 1] >= margin)
        & (points[:, 1] <= height - 1 - margin)
    )


@overload
def carried_positions(
    points: np.ndarray,
    sites: np.ndarray,
    moved: np.ndarray,
    with_linear: Literal[False] = False,
    other_surface: Literal[False] = False,
) -> np.ndarray: ...


@overload
def carried_positions(
    points: np.ndarray,
    sites: np.ndarray,
    moved: np.ndarray,
    with_linear: bool = False,
    other_surface: bool = False,
) -> tuple[np.ndarray, ...]: ...


def carried_positions(
    points: np.ndarray,
    sites: np.ndarray,
    moved: np.ndarray,
    with_linear: bool = False,
    other_surface: bool = False,
) -> np.ndarray | tuple[np.ndarray, ...]:
    """(P, 2) px: ``points`` (P, 2) carried by the affine motion of their nearest matches
    (``sites`` -> ``moved``, (M, 2) px each), or by all matches' homography where fewer than
    :data:`MIN_NEIGHBOURS` are near (nan where there is none either); ``with_linear``: also
    each point's (P, 2, 2) ``A`` (the identity where the homography carried it);
    ``other_surface``: (carried, A, and the same two by the nearest matches the first fit
    left out for moving otherwise: nan where fewer than :data:`MIN_NEIGHBOURS` did), at a
    depth edge or a moving object's outline the surface beside the one most neighbours are on.

    Per point ``p``: ``q = p + t``, with ``[A | t]`` the least-squares fit of
    ``moved_k - p = A (sites_k - p) + t`` (of ``A - I``: :func:`_affine_fit`) over its
    :data:`NEIGHBOURS` nearest sites within :data:`RADIUS_PX` that move within
    :data:`MEDIAN_PX` of their median motion, fitted again without the sites more than
    :data:`FIT_RESIDUAL_PX` off the first fit (wrong matches, or another surface among them).
    """
    points = np.asarray(points, np.float64).reshape(-1, 2)
    sites = np.asarray(sites, np.float64).reshape(-1, 2)
    moved = np.asarray(moved, np.float64).reshape(-1, 2)
    carried = np.full_like(points, np.nan)
    linear = np.broadcast_to(np.eye(2), (len(points), 2, 2)).copy()
    other = (carried.copy(), linear.copy())
    count = np.zeros(len(points), np.int64)
    if len(sites):
        # the first fit takes the sites that move like most of them (one surface)
        typical, _, nearest = local_median(
            points, sites, moved - sites, NEIGHBOURS, RADIUS_PX, False, with_sites=True
        )
        taken = nearest >= 0
        nearest = np.where(taken, nearest, 0)
        shift = moved[nearest] - sites[nearest] - typical[:, None, :]
        alike = (shift * shift).sum(axis=-1) <= MEDIAN_PX**2
        offsets = sites[nearest] - points[:, None, :]  # (P, k, 2)
        target = moved[nearest] - sites[nearest]  # each site's motion: (A - I)(s - p) + t
        carried, linear, count = _affine_fit(points, offsets, target, taken & alike)
        if other_surface:
            second, second_linear, second_count = _affine_fit(
                points, offsets, target, taken & ~alike
            )
            second[second_count < MIN_NEIGHBOURS] = np.nan
            other = (second, second_linear)
    far = count < MIN_NEIGHBOURS
    if far.any():
        homography = None
        if len(sites) >= 4:
            homography, _ = cv2.findHomography(sites, moved, HOMOGRAPHY_METHOD, 3.0)
        if homography is None:
            carried[far] = np.nan
        else:
            carried[far] = cv2.perspectiveTransform(points[far].reshape(1, -1, 2), homography)[0]
        linear[far] = np.eye(2)
    if other_surface:
        return carried, linear, *other
    return (carried, linear) if with_linear else carried


#: The affine fit's ridge: on A - I, and far less on t (no site at all: t = 0).
RIDGE_LINEAR, RIDGE_SHIFT = 1e-6, 1e-12


def _affine_fit(
    points: np.ndarray, offsets: np.ndarray, target: np.ndarray, selected: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(carried (P, 2), A (P, 2, 2), sites kept (P,)): :func:`carried_positions`'s two
    weighted least-squares fits of the sites' motions ``target`` (P, k, 2) on their
    ``offsets`` from the point (P, k, 2) over the ``selected`` (P, k) sites, the second
    without those FIT_RESIDUAL_PX off the first (:func:`~dac_ros.kernels.affine.affine_fits`).
    The fit is of ``A - I`` and ``t``, with a small ridge on ``A - I``, so where the sites
    span one line only (a row of features) ``A`` stays the identity across it and ``t``
    takes their motion.
    """
    fit, count = affine_fits(offsets, target, selected, FIT_RESIDUAL_PX, RIDGE_LINEAR, RIDGE_SHIFT)
    linear = np.eye(2) + np.swapaxes(fit[:, :2, :], 1, 2)
    return points + fit[:, 2, :], linear, count


def refined_positions(
    gray: np.ndarray, other_gray: np.ndarray, points: np.ndarray, starts: np.ndarray
) -> np.ndarray:
    """(P, 2) px: where Lucas-Kanade takes ``points`` of ``gray`` in ``other_gray`` from
    ``starts`` (each (P, 2) px), or the start where it fails or moves more than
    :data:`REFINE_PX`.
    """
    found, status, _ = cv2.calcOpticalFlowPyrLK(
        gray,
        other_gray,
        points.astype(np.float32).reshape(-1, 1, 2),
        starts.astype(np.float32).reshape(-1, 1, 2).copy(),
        winSize=(REFINE_WINDOW, REFINE_WINDOW),
        maxLevel=0,
        flags=cv2.OPTFLOW_USE_INITIAL_FLOW,
    )
    found = found.reshape(-1, 2).astype(np.float64)
    height, width = other_gray.shape
    keep = (
        (status.ravel() == 1)
        & (np.hypot(*(found - starts).T) <= REFINE_PX)
        & _inside(found, width, height, 0.0)
    )
    return np.where(keep[:, None], found, starts)
