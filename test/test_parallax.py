"""The parallax correction (dac_ros.parallax): the equation on placements of known motion, its
gate against scattered outliers and slipped placements on a repeated structure, and its
effect on a real stereo pair with ground truth.
"""

import cv2
import numpy as np
import pytest

from dac_ros import parallax
from dac_ros.config import pipeline_config
from dac_ros.frames import frame_attributes
from dac_ros.pipeline import match_images
from dac_ros.prior import MotionFit
from dac_ros.testing import moved_pair
from dac_ros.tracks import Alignment

#: A 640 x 480 frame's placements on a 20 px grid (the rescue's density, about 700).
GRID = np.stack(np.meshgrid(np.arange(10.0, 640, 20), np.arange(10.0, 480, 20)), -1).reshape(-1, 2)
SHIFT = np.array([[1, 0, 12.0], [0, 1, -5.0], [0, 0, 1]])  # the homography part of a motion


def _alignment(origins, found, homography=SHIFT) -> Alignment:
    return Alignment(origins, found, MotionFit(homography, np.ones(len(origins), bool), 1.0))


def _two_depths(points):
    """(N, 2) px: the parallax of a scene whose right half (x >= 320 in frame 1) is nearer
    than its left half: 30 px to the right on top of the homography.
    """
    return np.where(points[:, :1] >= 320, [30.0, 0.0], [0.0, 0.0])


def _placements():
    """Origins (GRID) and where a scene of two depths puts them in frame 2 (SHIFT, then
    :func:`_two_depths`), those whose neighbourhood lies in the frame (as LK's).
    """
    found = GRID + [12.0, -5.0] + _two_depths(GRID)
    inside = (found[:, 0] <= 633) & (found[:, 1] >= 6)
    return GRID[inside], found[inside]


def _texture():
    """(480, 640) uint8: a real picture of fine texture that nowhere repeats itself 30 px on
    (grass).
    """
    from skimage.data import grass

    return cv2.resize(grass(), (640, 480), interpolation=cv2.INTER_AREA)


def test_features_are_predicted_by_their_neighbours_offset():
    origins, found = _placements()
    field = parallax.parallax_field(_alignment(origins, found), _texture())
    near = origins[:, 0] >= 320
    assert field.shows_parallax
    # the gate is the parallax.* settings': with a count above the coherent ones it is shut
    strict = pipeline_config({"parallax.min_coherent": field.coherent + 1}).parallax
    gated = parallax.parallax_field(_alignment(origins, found), _texture(), strict)
    assert gated.coherent == field.coherent and not gated.shows_parallax
    with pytest.raises(ValueError, match=r"parallax\.min_share=2\.0 is outside"):
        pipeline_config({"parallax.min_share": 2.0})
    assert 0.9 * near.sum() <= field.coherent <= near.sum()  # (a few alike 30 px on)
    rng = np.random.default_rng(0)
    # frame 1's features away from the depth edge: their 5 nearest placements in frame 2 lie on
    # their own side of it
    features1 = rng.uniform([20, 20], [590, 460], (300, 2))  # (frame 2: inside)
    features1 = features1[np.abs(features1[:, 0] - 320) > 40]
    features2 = features1 + [12.0, -5.0] + _two_depths(features1)
    np.testing.assert_allclose(field.seen_from_first(features2), features1, atol=1e-9)


def _looming(points):
    """(N, 2) px: :func:`_two_depths` with the near half also growing by 12 % about
    (480, 240) (a surface the camera drives towards): 2.4 px more between placements 20 px
    apart.
    """
    growth = 0.12 * (points - [480.0, 240.0])
    return _two_depths(points) + np.where(points[:, :1] >= 320, growth, 0.0)


def test_a_match_agrees_with_its_neighbours_affine_motion_where_the_median_misses():
    origins = GRID
    found = origins + [12.0, -5.0] + _looming(origins)
    alignment = _alignment(origins, found)
    field = parallax.parallax_field(alignment, _texture())
    assert field.shows_parallax
    rng = np.random.default_rng(2)
    first = rng.uniform([360, 20], [620, 460], (300, 2))  # the near half, off the depth edge
    second = first + [12.0, -5.0] + _looming(first)

    def by_median(second):
        return (
            np.hypot(*(field.seen_from_first(second) - first).T)
            <= parallax.DEFAULT_PARALLAX.agree_px
        )

    assert (~by_median(second)).sum() >= 5  # where the nearest placements lie to one side
    assert parallax.agreeing(field, alignment, first, second).all()
    # matches 2 px off where the surface goes: the affine motion adds none of them
    direction = rng.normal(size=(len(first), 2))
    wrong = second + 2.0 * direction / np.linalg.norm(direction, axis=1, keepdims=True)
    np.testing.assert_array_equal(
        parallax.agreeing(field, alignment, first, wrong), by_median(wrong)
    )


def test_a_placement_is_seen_from_its_own_origin():
    origins = GRID
    found = origins + [12.0, -5.0] + _looming(origins)
    alignment = _alignment(origins, found)
    field = parallax.parallax_field(alignment, _texture())
    others = np.array([[400.5, 200.25], [100.0, 300.0]])  # no placement there
    seen = parallax.placed_seen_from_first(field, alignment, np.concatenate([found, others]))
    np.testing.assert_allclose(seen[: len(found)], origins, atol=1e-9)
    np.testing.assert_allclose(seen[len(found) :], field.seen_from_first(others), atol=1e-12)
    # the neighbours' median alone misses some placements of the looming surface by > 1 px
    assert (np.hypot(*(field.seen_from_first(found) - origins).T) > 1.0).sum() >= 5


def test_placements_moving_on_their_own_keep_their_motion_where_there_is_no_parallax():
    """A patch a twentieth of the frame moving 30 px beyond the homography: too few coherent
    placements for a field, but each of them is seen from its own origin, the rest through H.
    """
    origins = GRID
    inside = (origins[:, 0] >= 300) & (origins[:, 0] < 440) & (origins[:, 1] >= 200)
    inside &= origins[:, 1] < 300
    found = origins + [12.0, -5.0] + np.where(inside[:, None], [30.0, 0.0], [0.0, 0.0])
    field = parallax.parallax_field(_alignment(origins, found), _texture())
    # those at the patch's outline have background placements among their nearest: not
    # coherent (26 of its 35)
    coherent = (origins[:, None] == field.coherent_origins[None]).all(axis=2).any(axis=1)
    assert not field.shows_parallax and 20 <= field.coherent == coherent.sum() <= inside.sum()
    assert not (coherent & ~inside).any()
    others = np.array([[400.5, 200.25], [100.0, 300.0]])
    points = np.concatenate([found, others])
    through_h = points - [12.0, -5.0]
    seen = parallax.coherent_seen_from_first(field, points, through_h)
    np.testing.assert_allclose(seen[: len(found)][coherent], origins[coherent], atol=1e-9)
    np.testing.assert_array_equal(seen[: len(found)][~coherent], through_h[: len(found)][~coherent])
    np.testing.assert_array_equal(seen[len(found) :], through_h[len(found) :])


@pytest.mark.jit_only
def test_dac_keeps_the_placements_of_an_occluder_that_moves_on_its_own():
    """The synthetic sequence's occluder, 140 x 110 px, crossing at 30 px a frame beyond the
    camera's motion: seen through the homography its placements lay 30 px from their twins
    (DAC kept none of its correct ones, measured before the rule); by their own motion DAC
    keeps most, and the rest of the frame as before.
    """
    from skimage.data import astronaut

    from dac_ros.pipeline import FrameMatcher
    from dac_ros.synthetic_sequence import make_sequence

    gray = cv2.cvtColor(astronaut(), cv2.COLOR_RGB2GRAY)
    sequence = make_sequence(gray, 6, seed=5, occluder_speed=30.0)
    matcher = FrameMatcher(pipeline_config())
    on_occluder, kept_on_occluder, visible, kept = 0, 0, 0, 0
    for t, frame in enumerate(sequence.frames):
        result = matcher.process(frame, t * 33_000_000)
        if result is None:
            continue
        i, j = result.placements.T
        first = result.keypoints1[i]
        x0, y0, x1, y1 = sequence.boxes[t - 1]
        on = (first[:, 0] >= x0) & (first[:, 0] < x1) & (first[:, 1] >= y0) & (first[:, 1] < y1)
        truth, seen = sequence.expected(t - 1, first)
        right = seen & (np.linalg.norm(truth - result.keypoints2[j], axis=1) <= 1.0)
        matched = {tuple(pair) for pair in result.matches.tolist()}
        accepted = np.array([tuple(pair) in matched for pair in result.placements.tolist()])
        on_occluder += (right & on).sum()
        kept_on_occluder += (right & on & accepted).sum()
        visible += right.sum()
        kept += (right & accepted).sum()
    assert on_occluder >= 150
    # 130 of 168 (none before the rule)
    assert kept_on_occluder >= 0.7 * on_occluder, (kept_on_occluder, on_occluder)
    assert kept >= 0.98 * visible, (kept, visible)


def test_far_from_every_placement_the_homography_alone_predicts():
    origins = GRID[GRID[:, 0] < 400]
    found = origins + [12.0, -5.0] + _two_depths(origins)
    field = parallax.parallax_field(_alignment(origins, found), _texture())
    assert field.shows_parallax
    far = np.array([[612.0 + 12, 240.0 - 5], [635.0, 20.0]])  # over 40 px from every placement
    np.testing.assert_allclose(field.seen_from_first(far), far - [12.0, -5.0], atol=1e-9)


@pytest.mark.parametrize("outliers", [0.05, 0.3])
def test_scattered_outliers_are_not_parallax(outliers):
    rng = np.random.default_rng(1)
    found = GRID + [12.0, -5.0] + rng.normal(0, 0.3, GRID.shape)
    wrong = rng.random(len(GRID)) < outliers
    found[wrong] += rng.uniform(-40, 40, (wrong.sum(), 2))  # LK's lost placements
    field = parallax.parallax_field(_alignment(GRID, found), _texture())
    assert field.share < parallax.DEFAULT_PARALLAX.min_share / 3 and not field.shows_parallax


def test_placements_slipped_along_a_repeated_structure_are_ambiguous():
    # a lattice repeating every 30 px: a coherent slip by one period looks like parallax to the
    # residuals alone, but frame 2 is alike at the placement and where H puts it
    rows, columns = np.mgrid[0:480, 0:640]
    lattice = 128 + 60 * np.sin(2 * np.pi * columns / 30.0) * np.cos(2 * np.pi * rows / 30.0)
    frame2 = np.clip(lattice, 0, 255).astype(np.uint8)
    origins, found = _placements()
    field = parallax.parallax_field(_alignment(origins, found), frame2)
    assert field.coherent == 0 and not field.shows_parallax
    # the same slip on a picture without that period is parallax
    assert parallax.parallax_field(_alignment(origins, found), _texture()).shows_parallax


def test_neighbourhood_correlation():
    gray = _texture()
    points = np.array([[100.0, 100.0], [300.5, 200.25], [3.0, 470.0]])
    np.testing.assert_allclose(parallax.neighbourhood_correlation(gray, points, points), 1.0)
    flat = np.full((50, 50), 7, np.uint8)
    assert parallax.neighbourhood_correlation(flat, points[:1] / 4, points[:1] / 3) == 0.0
    both = np.hstack([gray, 255 - gray])
    inverted = parallax.neighbourhood_correlation(both, points[:1], points[:1] + [640, 0])
    assert inverted == pytest.approx(-1.0, abs=1e-6)
    assert parallax.neighbourhood_correlation(gray, np.zeros((0, 2)), np.zeros((0, 2))).shape == (
        0,
    )


def test_correlation_of_a_smaller_neighbourhood():
    """``half`` sets the neighbourhood's side: a 9 x 9 px window sees a stripe that the
    default 13 x 13 px one does not, at 5 or 6 px from the centre.
    """
    from dac_ros.patches import correlation, neighbourhoods

    gray = _texture()
    centre = np.array([[200.0, 200.0]])
    assert neighbourhoods(gray, centre, half=4).shape == (1, 81)
    assert neighbourhoods(gray, centre).shape == (1, 169)
    changed = gray.copy()
    changed[194:195, :] = 255 - changed[194:195, :]  # a row 6 px above the centre
    assert correlation(gray, centre, changed, centre, half=4)[0] == pytest.approx(1.0)
    assert correlation(gray, centre, changed, centre)[0] < 0.99


def test_no_motion_no_field():
    assert parallax.parallax_field(None, _texture()) is None
    assert parallax.parallax_field(Alignment(GRID, GRID, None), _texture()) is None
    empty = np.zeros((0, 2))
    assert not parallax.parallax_field(_alignment(empty, empty), _texture()).shows_parallax


def test_a_camera_motion_without_depth_is_described_as_before():
    frame1, frame2, _ = moved_pair(20.0, 3.0, seed=4)
    on, off = pipeline_config(), pipeline_config({"prior.parallax": False})
    np.testing.assert_array_equal(
        match_images(frame1, frame2, config=on).matches,
        match_images(frame1, frame2, config=off).matches,
    )
    features = on.susan.detect(frame2)
    origins = features.xy[:300] - [12.0, -5.0]
    alignment = _alignment(origins, features.xy[:300])
    described = frame_attributes(frame2, features, alignment, on)
    np.testing.assert_array_equal(described[0], frame_attributes(frame2, features, None, off)[0])
    np.testing.assert_array_equal(
        described[1], frame_attributes(frame2, features, alignment, off)[1]
    )


def _correct_at_3px(result, disparity):
    """(M,) bool: matches within 3 px of the true position (x - d, y); False where the
    ground truth has no disparity at the feature's pixel (bench/quality.py's rule).
    """
    p1 = result.keypoints1[result.matches[:, 0]].astype(np.float64)
    p2 = result.keypoints2[result.matches[:, 1]].astype(np.float64)
    cols = np.clip(np.rint(p1[:, 0]).astype(int), 0, disparity.shape[1] - 1)
    rows = np.clip(np.rint(p1[:, 1]).astype(int), 0, disparity.shape[0] - 1)
    d = disparity[rows, cols].astype(np.float64)
    error = np.hypot(p2[:, 0] - (p1[:, 0] - d), p2[:, 1] - p1[:, 1])
    return np.isfinite(d) & (error <= 3)


@pytest.mark.jit_only
def test_stereo_pair_gains_correct_matches_by_the_correction():
    from skimage.data import stereo_motorcycle

    left, right, disparity = stereo_motorcycle()
    left, right = (cv2.cvtColor(image, cv2.COLOR_RGB2GRAY) for image in (left, right))
    unchecked = {
        "refine.coherence_px": 0.0,
        "refine.edge_asymmetry": 0.0,
    }  # the parallax check alone
    pair = match_images(left, right, config=pipeline_config(unchecked))
    homography_only = match_images(
        left, right, config=pipeline_config({**unchecked, "prior.parallax": False})
    )
    corrected, before = (_correct_at_3px(p, disparity) for p in (pair, homography_only))
    # measured: 546 of 656 (P@3 0.832) against 424 without it; KLT on 1000 corners 507 of
    # 675 (0.751), SIFT's P@3 0.828
    assert corrected.sum() >= 520 and corrected.sum() >= 1.2 * before.sum()
    assert corrected.mean() >= 0.82
    # the parallax check dropped matches off the local motion: counted, their features left
    # neither matched nor occluded (UNCONFIRMED)
    assert pair.refined_out > 0 and homography_only.refined_out == 0
    unconfirmed = ~pair.dac.occluded1
    unconfirmed[pair.matches[:, 0]] = False
    assert unconfirmed.sum() >= pair.refined_out
