"""The published occlusion maps (dac_ros.visibility): an unmatched feature is OUT_OF_VIEW
where its matched neighbours carry it out of the other frame, OCCLUDED where something else
is there, UNCONFIRMED where the same surface is; and the core holds on small, empty and
degenerate inputs.
"""

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from skimage import data

from dac_ros import visibility
from dac_ros.pipeline import match_images
from dac_ros.visibility import (
    MATCHED,
    OCCLUDED,
    OUT_OF_VIEW,
    UNCONFIRMED,
    carried_positions,
    feature_states,
    pair_states,
)

SHIFT = np.array([14.0, 6.0])  # the background's motion from frame 1 to frame 2, px
#: A box in front (gravel, 90 x 70 px): at x 320..410 in frame 1, 20 px further left in
#: frame 2, both at y 200..270.
BOX1, BOX2 = (320, 200, 410, 270), (300, 200, 390, 270)


def _frames():
    """(480, 640) uint8 frame 1 (grass, with the box) and frame 2 (the grass moved by SHIFT,
    the box by (-20, 0)).
    """
    first = cv2.resize(data.grass(), (640, 480), interpolation=cv2.INTER_AREA)
    warp = np.array([[1, 0, SHIFT[0]], [0, 1, SHIFT[1]]])
    second = cv2.warpAffine(first, warp, (640, 480), borderMode=cv2.BORDER_REFLECT_101)
    box = cv2.resize(data.gravel(), (90, 70), interpolation=cv2.INTER_AREA)
    for frame, (x0, y0, x1, y1) in ((first, BOX1), (second, BOX2)):
        frame[y0:y1, x0:x1] = box
    return first, second


def _grid():
    return np.mgrid[10:630:20, 10:470:20].reshape(2, -1).T.astype(np.float64) + 0.3


def _in(points, box, margin):
    x0, y0, x1, y1 = box
    return np.all(
        (points >= [x0 - margin, y0 - margin]) & (points <= [x1 + margin, y1 + margin]), axis=1
    )


def _scene():
    """Frame 1's features (background grid + the box's own grid), where each is in frame 2,
    and the truth: inside frame 2, hidden by the box there.
    """
    background = np.concatenate([_grid(), [[632.3, 100.3], [400.3, 476.3], [634.0, 477.0]]])
    background = background[~_in(background, BOX1, 20)]
    on_box = np.mgrid[335:400:12, 215:260:12].reshape(2, -1).T.astype(np.float64)
    points1 = np.concatenate([background, on_box])
    landing = np.concatenate([background + SHIFT, on_box + [-20.0, 0.0]])
    inside = np.all((landing >= 0) & (landing <= [639, 479]), axis=1)
    is_background = np.arange(len(points1)) < len(background)
    hidden = is_background & _in(landing, BOX2, -3)
    near_box = is_background & _in(landing, BOX2, 20) & ~hidden
    return points1, landing, inside, hidden, near_box


def test_unmatched_features_are_told_apart():
    first, second = _frames()
    points1, landing, inside, hidden, near_box = _scene()
    # frame 2 has every visible feature where it landed; 2 of 3 are matched
    visible = np.flatnonzero(inside & ~hidden & ~near_box)
    matched, left_unmatched = visible[visible % 3 != 0], visible[visible % 3 == 0]
    points2 = landing[visible]
    matches = np.c_[matched, np.searchsorted(visible, matched)]
    occluded_by_dac = np.ones(len(points1), bool)  # DAC's map: no winner for any of them
    occluded_by_dac[matched] = False
    states = feature_states(first, second, points1, points2, matches, occluded_by_dac)
    assert np.all(states[matched] == MATCHED)
    assert np.all(states[left_unmatched] == UNCONFIRMED)  # visible: the same surface
    assert np.all(states[~inside] == OUT_OF_VIEW), np.bincount(states[~inside])
    assert np.all(states[hidden] == OCCLUDED), np.bincount(states[hidden])
    assert hidden.sum() == 3 and (~inside).sum() == 3


def test_the_current_frames_features_are_seen_from_the_previous_one():
    first, second = _frames()
    points1, landing, inside, hidden, near_box = _scene()
    matched = np.flatnonzero(inside & ~hidden & ~near_box)
    # frame 2 also has features frame 1 cannot have: in the strip that came into view (its
    # left and top edges), and on the grass the box uncovered (right of it)
    came_into_view = np.array([[4.5, 100.0], [7.0, 300.0], [300.0, 3.0]])
    uncovered = np.array([[400.0, 230.0], [404.0, 250.0]])
    points2 = np.concatenate([landing[matched], came_into_view, uncovered])
    matches = np.c_[matched, np.arange(len(matched))]
    states1, states2 = pair_states(
        first,
        second,
        points1,
        points2,
        matches,
        np.zeros(len(points1), bool),
        np.zeros(len(points2), bool),
    )
    assert np.all(states2[: len(matched)] == MATCHED)
    assert list(states2[len(matched) :]) == [OUT_OF_VIEW] * 3 + [OCCLUDED] * 2
    assert np.all(states1[~inside] == OUT_OF_VIEW) and np.all(states1[hidden] == OCCLUDED)


def test_too_few_matches_say_nothing_is_hidden():
    """Two matches carry nothing: DAC's five occluded features are UNCONFIRMED like the rest
    (a failed pair does not publish its whole frame as hidden), the matched ones MATCHED.
    """
    first, second = _frames()
    points = _grid()[:20]
    occluded = np.zeros(20, bool)
    occluded[5:10] = True
    states = feature_states(first, second, points, points + SHIFT, np.c_[[0, 1], [0, 1]], occluded)
    assert list(np.bincount(states, minlength=4)) == [0, 2, 18, 0]


def test_two_unrelated_frames_publish_no_feature_as_hidden():
    """The camera and a brick wall: one match, so DAC's map (999 features without a winner)
    is not published as OCCLUDED; every other feature is UNCONFIRMED.
    """
    pair = match_images(cv2.resize(data.camera(), (640, 480)), cv2.resize(data.brick(), (640, 480)))
    assert len(pair.matches) == 1 and pair.dac.occluded1.sum() == 999
    for states in (pair.states1, pair.states2):
        assert list(np.bincount(states, minlength=4)) == [0, 1, 999, 0]


def test_an_affine_motion_is_carried_exactly():
    rng = np.random.default_rng(3)
    affine = np.array([[1.05, 0.04, 12.0], [-0.03, 0.97, -5.0]])
    sites = rng.uniform(0, 640, (300, 2))
    moved = sites @ affine[:, :2].T + affine[:, 2]
    points = rng.uniform(0, 640, (50, 2))
    carried = carried_positions(points, sites, moved)
    np.testing.assert_allclose(carried, points @ affine[:, :2].T + affine[:, 2], atol=1e-4)
    # far from every site, the homography of all of them
    far = np.array([[5000.0, 5000.0]])
    expected = far @ affine[:, :2].T + affine[:, 2]
    np.testing.assert_allclose(carried_positions(far, sites, moved), expected, rtol=1e-6)


def test_a_wrong_match_among_the_neighbours_does_not_move_the_carry():
    rng = np.random.default_rng(4)
    sites = rng.uniform(100, 200, (40, 2))
    moved = sites + [8.0, -3.0]
    moved[0] += [60.0, 40.0]  # one wrong match
    carried = carried_positions(sites[:1] + 0.5, sites[1:], moved[1:])
    np.testing.assert_allclose(carried, sites[:1] + 0.5 + [8.0, -3.0], atol=1e-6)
    carried = carried_positions(np.array([[150.0, 150.0]]), sites, moved)
    np.testing.assert_allclose(carried, [[158.0, 147.0]], atol=1e-6)


def _columns(xs, moved_by):
    """Matches on columns ``xs`` px (y 212..260 every 8 px), moving by ``moved_by`` (2,)."""
    ys = np.arange(212.0, 262.0, 8.0)
    sites = np.concatenate([np.column_stack([np.full(len(ys), x), ys]) for x in xs])
    return sites, sites + moved_by


def test_a_row_of_sites_moves_a_point_by_their_motion():
    # one column of sites says nothing of the motion across it: A stays the identity there
    sites, moved = _columns([392.0], [-20.0, 0.0])
    carried, linear = carried_positions(np.array([[404.0, 236.0]]), sites, moved, with_linear=True)
    np.testing.assert_allclose(carried, [[384.0, 236.0]], atol=0.01)
    np.testing.assert_allclose(linear[0], np.eye(2), atol=1e-3)


def test_at_a_moving_box_outline_the_surface_beside_carries_it():
    """Features on the box 4-8 px from its right edge, unmatched, whose nearest matches are
    mostly the background's beyond the edge (it moves otherwise): carried by those they land
    on the background, where nothing correlates; the box's own matches carry them where the
    box is, and they are visible.
    """
    first, second = _frames()
    box_sites, box_moved = _columns([380.0, 392.0], [-20.0, 0.0])
    background_sites, background_moved = _columns([414.0, 420.0, 426.0], SHIFT)
    sites = np.concatenate([box_sites, background_sites])
    moved = np.concatenate([box_moved, background_moved])
    carried, _, beside, _ = carried_positions(
        np.array([[404.0, 236.0]]), sites, moved, other_surface=True
    )
    np.testing.assert_allclose(carried, [[404.0 + SHIFT[0], 236.0 + SHIFT[1]]], atol=1e-3)
    np.testing.assert_allclose(beside, [[384.0, 236.0]], atol=0.01)
    for x in (402.0, 404.0, 406.0):
        features = np.column_stack([np.full(11, x), np.arange(214.0, 258.0, 4.0)])
        points = np.concatenate([features, sites])
        matches = np.column_stack([np.arange(len(features), len(points)), np.arange(len(moved))])
        states = feature_states(first, second, points, moved, matches, np.zeros(len(points), bool))
        np.testing.assert_array_equal(states[: len(features)], UNCONFIRMED)


LAYOUTS = ("uniform", "coincident", "line", "border")


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**16),
    n1=st.integers(0, 40),
    n2=st.integers(0, 40),
    n_matches=st.integers(0, 40),
    layout=st.sampled_from(LAYOUTS),
    shift=st.sampled_from((0.0, 3.0, 60.0, 700.0)),
    size=st.sampled_from(((1, 1), (7, 5), (64, 48))),
)
def test_states_hold_on_any_input(seed, n1, n2, n_matches, layout, shift, size):
    rng = np.random.default_rng(seed)
    width, height = size
    gray1 = rng.integers(0, 256, (height, width), dtype=np.uint8)
    gray2 = np.roll(gray1, int(shift) % max(width, 1), axis=1)

    def positions(n):
        if layout == "coincident":
            return np.tile(rng.uniform(0, [width, height]), (n, 1))
        if layout == "line":
            return np.c_[rng.uniform(0, width, n), np.full(n, height / 2)]
        if layout == "border":
            return rng.choice([0.0, width - 1.0], (n, 2))
        return rng.uniform(0, [width, height], (n, 2))

    points1, points2 = positions(n1), positions(n2)
    n_matches = min(n_matches, n1, n2)
    matches = np.c_[rng.permutation(n1)[:n_matches], rng.permutation(n2)[:n_matches]]
    points2[matches[:, 1]] = points1[matches[:, 0]] + shift
    occluded1, occluded2 = rng.random(n1) < 0.3, rng.random(n2) < 0.3
    occluded1[matches[:, 0]] = False
    occluded2[matches[:, 1]] = False
    states1, states2 = pair_states(gray1, gray2, points1, points2, matches, occluded1, occluded2)
    for states, n, column in ((states1, n1, 0), (states2, n2, 1)):
        assert states.shape == (n,) and states.dtype == np.uint8
        assert set(states.tolist()) <= {OCCLUDED, MATCHED, UNCONFIRMED, OUT_OF_VIEW}
        assert np.flatnonzero(states == MATCHED).tolist() == sorted(matches[:, column].tolist())


def test_the_defaults_are_the_settings():
    from dac_ros.config import SETTINGS_BY_NAME, pipeline_config

    assert SETTINGS_BY_NAME["occlusion.visible_ncc"].default == visibility.VISIBLE_NCC
    assert pipeline_config({"occlusion.visible_ncc": 0.9}).visible_ncc == 0.9
    with pytest.raises(ValueError, match=r"occlusion\.visible_ncc"):
        pipeline_config({"occlusion.visible_ncc": 2.0})


def _affine_fit_oracle(offsets, target, selected, residual_px, ridge):
    """NumPy's batched solve of the two weighted fits (kernels.affine's docstring)."""
    design = np.concatenate([offsets, np.ones(offsets.shape[:2] + (1,))], axis=-1)
    weight = selected.astype(np.float64)
    transposed = np.swapaxes(design, 1, 2)
    for _ in range(2):
        weighted = transposed * weight[:, None, :]
        fit = np.linalg.solve(weighted @ design + ridge, weighted @ target)
        residual = design @ fit - target
        weight = weight * ((residual * residual).sum(axis=-1) <= residual_px**2)
    return fit, weight.sum(axis=1).astype(np.int64), np.linalg.cond(weighted @ design + ridge)


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    points=st.integers(0, 30),
    sites=st.integers(0, 14),
    layout=st.sampled_from(["spread", "row", "one place", "outliers", "far"]),
)
def test_the_compiled_affine_fits_equal_numpys(seed, points, sites, layout):
    """The kernel against NumPy's batched solve on spread sites, a row of sites (the ridge
    keeps A across it), all at one place, a third of them wrong (the second fit leaves them
    out) and sites out to RADIUS_PX, any subset selected: the same sites kept, and the fits
    within 1e-9 px plus 1e-13 px times the normal matrix's condition number, at the sites and
    at the point: 1e-9 px where the fit is well posed; where only the ridge decides (two
    sites, a line of them), the rounding of two solvers of such a system.
    """
    from dac_ros.kernels.affine import affine_fits

    rng = np.random.default_rng(seed)
    offsets = rng.uniform(-60, 60, (points, sites, 2))
    if layout == "row":
        offsets[..., 1] = 3.0
    elif layout == "one place":
        offsets[...] = offsets[:, :1]
    elif layout == "far":
        offsets *= visibility.RADIUS_PX / 60.0  # to the farthest a site can be
    A = np.eye(2) + rng.normal(0, 0.05, (points, 1, 2, 2))
    t = rng.uniform(-20, 20, (points, 1, 2))
    target = (offsets[..., None, :] * A).sum(-1) - offsets + t + rng.normal(0, 0.3, offsets.shape)
    if layout == "outliers":
        wrong = rng.random((points, sites)) < 0.33
        target[wrong] += rng.uniform(10, 40, (int(wrong.sum()), 2))
    selected = rng.random((points, sites)) < 0.8
    fit, count = affine_fits(offsets, target, selected, visibility.FIT_RESIDUAL_PX, 1e-6, 1e-12)
    expected, expected_count, condition = _affine_fit_oracle(
        offsets, target, selected, visibility.FIT_RESIDUAL_PX, np.diag([1e-6, 1e-6, 1e-12])
    )
    np.testing.assert_array_equal(count, expected_count)
    # px at the sites and at the point (t), against rounding's bound for the system solved:
    # 1e-9 px where it is well posed, more where only the ridge decides (2 sites, a line)
    design = np.concatenate([offsets, np.ones((points, sites, 1))], axis=-1)
    at_sites = np.abs(design @ fit - design @ expected).max(axis=(1, 2), initial=0.0)
    at_point = np.abs(fit[:, 2] - expected[:, 2]).max(axis=1, initial=0.0)
    bound = 1e-9 + 1e-13 * condition
    assert np.all(at_sites <= bound) and np.all(at_point <= bound)
    assert np.all(np.isfinite(fit))


def test_the_affine_fit_refuses_shapes_that_do_not_fit():
    from dac_ros.kernels.affine import affine_fits

    with pytest.raises(ValueError, match=r"\(P, k, 2\) alike"):
        affine_fits(np.zeros((2, 3, 2)), np.zeros((2, 4, 2)), np.ones((2, 3), bool), 3, 1, 1)
    with pytest.raises(ValueError, match="selected must be"):
        affine_fits(np.zeros((2, 3, 2)), np.zeros((2, 3, 2)), np.ones((2, 4), bool), 3, 1, 1)
    with pytest.raises(ValueError, match="ridges"):
        affine_fits(np.zeros((2, 3, 2)), np.zeros((2, 3, 2)), np.ones((2, 3), bool), 3, 0, 1)


def test_a_dropped_match_whose_surface_is_there_is_unconfirmed_not_occluded():
    """The box's features have no match but those a check dropped: the background's motion
    carries them where the box is not (OCCLUDED), unless the dropped match's other end shows
    their neighbourhood (UNCONFIRMED); a dropped match to the wrong place changes nothing.
    """
    first, second = _frames()
    points1, landing, inside, hidden, near_box = _scene()
    box = _in(points1, BOX1, 0)
    background, on_box = np.flatnonzero(inside & ~hidden & ~near_box & ~box), np.flatnonzero(box)
    points2 = landing.copy()
    matches = np.c_[background, background]
    right, wrong = on_box[::2], on_box[1::2]
    dropped = np.concatenate([np.c_[right, right], np.c_[wrong, background[: len(wrong)]]])
    no_winner = np.zeros(len(points1), bool)
    states = {
        label: pair_states(
            first, second, points1, points2, matches, no_winner, no_winner, dropped=given
        )[0]
        for label, given in (("with", dropped), ("without", None))
    }
    assert len(on_box) >= 12 and np.all(states["without"][on_box] == OCCLUDED)
    assert np.all(states["with"][right] == UNCONFIRMED)
    assert np.all(states["with"][wrong] == OCCLUDED)


def _occluded_pair(name, angle_deg, scale, seed):
    """A picture and the same turned by ``angle_deg``, scaled by ``scale`` about the centre
    and shifted (12, -8) px, with a 150 x 110 px patch of gravel pasted on it at a seeded
    place: something that came into view in front, with no counterpart in the first frame.
    Returns both frames, the (2, 3) map and the patch's (x0, y0, x1, y1).
    """
    picture = getattr(data, name)()
    gray = picture if picture.ndim == 2 else cv2.cvtColor(picture, cv2.COLOR_RGB2GRAY)
    gray = cv2.resize(gray, (640, 480), interpolation=cv2.INTER_AREA)
    warp = cv2.getRotationMatrix2D((320, 240), angle_deg, scale)
    warp[:, 2] += (12, -8)
    second = cv2.warpAffine(gray, warp, (640, 480), borderMode=cv2.BORDER_REFLECT_101)
    rng = np.random.default_rng(seed)
    x0, y0 = int(rng.uniform(40, 450)), int(rng.uniform(40, 330))
    gravel = cv2.resize(data.gravel(), (150, 110), interpolation=cv2.INTER_AREA)
    second[y0 : y0 + 110, x0 : x0 + 150] = gravel
    return gray, second, warp, (x0, y0, x0 + 150, y0 + 110)


def test_what_a_new_occluder_covers_is_hidden_under_a_turn_and_a_zoom():
    """The pipeline's published map of frame 1 against the truth (hidden: landing within
    3 px of the pasted patch; or out of view), summed over four pairs from 0 to 25 degrees:
    the patch has no matches of its own, so only the neighbourhoods can say it is there.
    """
    flagged = right = truth = 0
    for name, angle, scale, seed in (
        ("astronaut", 0.0, 1.0, 0),
        ("astronaut", 20.0, 1.1, 1),
        ("camera", -25.0, 0.9, 2),
        ("coffee", 3.0, 1.02, 3),
    ):
        first, second, warp, box = _occluded_pair(name, angle, scale, seed)
        pair = match_images(first, second)
        landing = pair.keypoints1 @ warp[:, :2].T + warp[:, 2]
        hidden = _in(landing, box, 3)
        gone = np.any((landing < 0) | (landing > [639, 479]), axis=1)
        not_visible = hidden | gone
        flagged += int(pair.not_visible1.sum())
        right += int((pair.not_visible1 & not_visible).sum())
        truth += int(not_visible.sum())
    # measured: 472 of 481 flagged are right, of 493 (precision 0.981, recall 0.957); with
    # the way back everywhere and no second alignment, 441 of 453 (0.974, 0.895)
    assert right / flagged >= 0.95 and right / truth >= 0.94, (flagged, right, truth)
