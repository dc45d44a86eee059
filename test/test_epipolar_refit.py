"""DAC, the two-view geometry of its matches, and DAC again under it (dac_ros.epipolar_refit)."""

import doctest

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linear_sum_assignment
from scipy.spatial.distance import cdist

from dac_ros import epipolar_refit
from dac_ros.dac import DacConfig
from dac_ros.epipolar_refit import match_with_refit, pencil_coordinates
from dac_ros.testing import correct_rate, synthetic_pair

# bench/table1.py's default reading of the paper (displacement update, alpha 0.1, 50 epochs).
FIRST = DacConfig(alpha=(0.1, 0.1), rho=(150.0, 3.0), delta=(300.0, 3.0), max_epochs=50)
CAMERA = np.diag([100.0, 100.0, 1.0])  # synthetic_pair's focal length, principal point 0
SEEDS = range(10, 16)  # bench/table1.py reports seeds 0-4; the refit was tuned on 100-109


def _affine_oracle(a, b, truth):
    """The optimal assignment after the affine map fitted on the true matches."""
    design = np.column_stack([a, np.ones(len(a))])
    affine, *_ = np.linalg.lstsq(design, b[truth], rcond=None)
    rows, cols = linear_sum_assignment(cdist(design @ affine, b))
    return correct_rate(np.column_stack([rows, cols]), truth)


def _rates(noise, camera):
    first, refit, oracle, models = [], [], [], []
    for seed in SEEDS:
        a, b, truth = synthetic_pair(70, seed, noise=noise)
        out = match_with_refit(a, a, b, b, config=FIRST, camera_matrix=camera, seed=seed)
        first.append(correct_rate(out.first.matches, truth))
        refit.append(correct_rate(out.result.matches, truth))
        oracle.append(_affine_oracle(a, b, truth))
        models.append(out.model)
    return np.array(first), np.array(refit), np.array(oracle), models


def test_the_refit_takes_the_papers_protocol_beyond_a_2d_motion_model():
    """Noiseless, N = 70: the first run finds 48 % of the true matches, the affine map of the
    true matches with the optimal assignment 67 %; the second run under F finds 95 %.
    """
    first, refit, oracle, models = _rates(0.0, None)
    assert models == ["fundamental"] * len(SEEDS)
    assert first.mean() < 0.55 and refit.mean() >= 0.9
    assert refit.mean() >= oracle.mean() + 0.2
    assert np.all(refit >= first)


def test_with_one_pixel_noise_the_essential_matrix_beats_the_affine_oracle():
    """With sigma = 1 px, N = 70: first run 48 %, under F 60 %, under E (K known) 69 %, the
    affine oracle 60 %.
    """
    first_f, refit_f, _, _ = _rates(1.0, None)
    _, refit_e, oracle, models = _rates(1.0, CAMERA)
    assert set(models) == {"essential"}
    assert refit_f.mean() >= first_f.mean() + 0.1
    assert refit_e.mean() >= 0.65 and refit_e.mean() >= oracle.mean() + 0.05


def test_small_motion_leaves_the_first_run_standing():
    """At k = 0.1 an affine map leaves 2.4 px of parallax against 0.8 px of line noise, so the
    line would add less than its error costs: no second run, and the reason says why.
    """
    a, b, truth = synthetic_pair(70, 10, noise=1.0, motion=0.1)
    out = match_with_refit(a, a, b, b, config=FIRST, seed=10)
    assert out.model == "none" and out.result is out.first
    assert out.reason.startswith("a 2-D map explains the matches") and out.parallax_ratio < 8
    assert correct_rate(out.result.matches, truth) >= 0.95


def test_a_threshold_at_twice_the_noise_keeps_a_noisy_first_run():
    """With sigma = 3 px a 1.5 px threshold cuts the inliers short: the lines look precise,
    the second run runs on 5 of 6 pairs and loses 4-20 points. At 6 px the parallax ratio
    (2-4) shows the lines add nothing, and the first run stands on every pair.
    """
    lost = []
    for seed in SEEDS:
        a, b, truth = synthetic_pair(70, seed, noise=3.0)
        short = match_with_refit(a, a, b, b, config=FIRST, seed=seed)
        lost.append(
            correct_rate(short.first.matches, truth) - correct_rate(short.result.matches, truth)
        )
        wide = match_with_refit(a, a, b, b, config=FIRST, seed=seed, threshold_px=6.0)
        assert wide.model == "none" and wide.result is wide.first and wide.parallax_ratio < 4
    assert np.mean(lost) > 0.05


def test_a_plane_or_too_few_matches_leave_the_first_run_standing():
    rng = np.random.default_rng(0)
    points = np.column_stack([rng.uniform(-5, 5, (60, 2)), np.full(60, 6.0)])
    moved = points + [1.0, 0.5, 0.3]
    a, b = 100 * points[:, :2] / points[:, 2:], 100 * moved[:, :2] / moved[:, 2:]
    planar = match_with_refit(a, a, b, b, config=FIRST)
    assert planar.model == "none" and planar.reason.startswith("a homography explains")
    assert planar.matrix is None and planar.result is planar.first
    few = match_with_refit(a[:5], a[:5], b[:5], b[:5], config=FIRST)
    assert few.model == "none" and few.reason == "5 matches, fewer than 8"
    assert not few.inliers.any() and np.isnan(few.parallax_ratio)


def _refit_rates(n, noise, camera, search, monkeypatch):
    monkeypatch.setattr(epipolar_refit, "SEARCH_MAX_POINTS", 30 if search else 0)
    rates, searched = [], []
    for seed in range(10, 30):
        a, b, truth = synthetic_pair(n, seed, noise=noise)
        out = match_with_refit(a, a, b, b, config=FIRST, camera_matrix=camera, seed=seed)
        rates.append(correct_rate(out.result.matches, truth))
        searched.append(out.searched)
    return np.array(rates), np.array(searched)


@pytest.mark.parametrize(
    ("noise", "camera", "before", "after"),
    [(0.0, None, 0.89, 0.955), (1.0, None, 0.845, 0.89), (0.0, CAMERA, 0.935, 0.98)],
)
def test_ten_points_get_their_geometry_searched_among_dacs_candidates(
    noise, camera, before, after, monkeypatch
):
    """N = 10, seeds 10-29: with MAGSAC's F alone the refit finds 89 % of the true matches
    (84.5 % with 1 px of noise; E with the camera known, noiseless: 93.5 %); where the
    searched model pairs up more of the points, it replaces MAGSAC's (4, 3 and 2 seeds), the
    result is never worse, and the mean rises to 95.5 % (89 %; 98 %).
    """
    alone, _ = _refit_rates(10, noise, camera, False, monkeypatch)
    with_search, searched = _refit_rates(10, noise, camera, True, monkeypatch)
    assert alone.mean() == pytest.approx(before, abs=0.005)
    assert with_search.mean() == pytest.approx(after, abs=0.005)
    assert searched.sum() >= 2 and np.all(with_search[~searched] == alone[~searched])
    assert np.all(with_search >= alone)


def test_above_the_search_limit_the_refit_is_magsacs(monkeypatch):
    a, b, _ = synthetic_pair(epipolar_refit.SEARCH_MAX_POINTS + 1, 3)
    out = match_with_refit(a, a, b, b, config=FIRST, seed=3)
    monkeypatch.setattr(epipolar_refit, "SEARCH_MAX_POINTS", 0)
    alone = match_with_refit(a, a, b, b, config=FIRST, seed=3)
    assert not out.searched and out.model == "fundamental"
    np.testing.assert_array_equal(out.result.matches, alone.result.matches)
    np.testing.assert_array_equal(out.matrix, alone.matrix)


def test_support_pairs_up_every_point_under_the_true_geometry_only():
    """12 points, noiseless: the true F pairs up all 12 with their true matches (support 12);
    an F through 7 wrong pairs passes through those 7 exactly, yet pairs up at most 9.
    """
    a, b, truth = synthetic_pair(12, 5)
    true_f = epipolar_refit._minimal_models(a[:7], b[truth[:7]], None)
    supports = [epipolar_refit.epipolar_support(f, a, b, 3.0) for f in true_f]
    best, pairs = max(supports, key=lambda entry: entry[0])
    assert best == pytest.approx(12.0, abs=1e-3)
    np.testing.assert_array_equal(truth[pairs[:, 0]], pairs[:, 1])
    wrong = np.roll(truth[:7], 1)
    for f in epipolar_refit._minimal_models(a[:7], b[wrong], None):
        support, pairs = epipolar_refit.epipolar_support(f, a, b, 3.0)
        assert support <= 9.0 and len(np.unique(pairs[:, 1])) == len(pairs)


def _fundamental(rotation, translation, camera):
    """F of the motion X2 = R X1 + t: ``K^-T [t]x R K^-1``."""
    tx = np.array(
        [
            [0.0, -translation[2], translation[1]],
            [translation[2], 0.0, -translation[0]],
            [-translation[1], translation[0], 0.0],
        ]
    )
    k_inv = np.linalg.inv(camera)
    return k_inv.T @ tx @ rotation @ k_inv


def test_pencil_coordinates_measure_the_distance_from_the_epipolar_line():
    """A true match has the coordinates of its epipolar line; a point moved d px across the
    line at distance r from the epipole is R sin(d / r) away, R the median distance.
    """
    rng = np.random.default_rng(1)
    points = np.column_stack([rng.uniform(-4, 4, (40, 2)), rng.uniform(4, 9, 40)])
    angle = 0.05
    rotation = np.array(
        [[np.cos(angle), 0, np.sin(angle)], [0, 1, 0], [-np.sin(angle), 0, np.cos(angle)]]
    )
    translation = np.array([1.0, 0.4, 0.5])
    moved = points @ rotation.T + translation
    camera = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
    x1 = (points / points[:, 2:]) @ camera.T
    x2 = (moved / moved[:, 2:]) @ camera.T
    fundamental = _fundamental(rotation, translation, camera)
    line1, line2 = pencil_coordinates(fundamental, x1[:, :2], x2[:, :2])
    assert np.abs(line1 - line2).max() < 1e-6

    epipole = camera @ translation
    epipole = epipole[:2] / epipole[2]
    radial = x2[:, :2] - epipole
    r = np.hypot(*radial.T)
    across = np.column_stack([-radial[:, 1], radial[:, 0]]) / r[:, None]
    _, shifted = pencil_coordinates(fundamental, x1[:, :2], x2[:, :2] + 3.0 * across)
    median = np.median(np.hypot(*(x2[:, :2] + 3.0 * across - epipole).T))
    expected = median * np.sin(np.arctan2(3.0, r))
    np.testing.assert_allclose(np.hypot(*(shifted - line1).T), expected, rtol=1e-4)


def test_rectified_stereo_has_parallel_lines_measured_by_their_offset():
    """Pure x translation: every epipolar line is a row, so the coordinate is the row (up to
    one shift) and the disparity along it does not count.
    """
    fundamental = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
    x1 = np.array([[10.0, 20.0], [200.0, 50.0], [90.0, 130.0]])
    x2 = x1 - [[30.0, 0.0], [75.0, 0.0], [5.0, 0.0]]
    line1, line2 = pencil_coordinates(fundamental, x1, x2 + [[0.0, 0.0], [0.0, 0.0], [0.0, 2.5]])
    np.testing.assert_allclose(line1[:2], line2[:2], atol=1e-9)
    assert abs(np.hypot(*(line1[2] - line2[2])) - 2.5) < 1e-9
    assert abs(abs(line1[1, 0] - line1[0, 0]) - 30.0) < 1e-9


@pytest.mark.parametrize(
    ("forward", "parallel", "tolerance"),
    [(1e-4, False, 0.03), (1e-5, True, 3e-3), (0.0, True, 1e-9)],
)
def test_a_far_epipole_and_one_at_infinity_measure_alike(forward, parallel, tolerance):
    """A sideways translation with a little forward motion, points spread 83 px: the
    epipole 1e4 px away (the doubled-angle pencil, R sin(d / r) with r within 1 % of R),
    1e5 px (beyond FAR_EPIPOLE_SPREADS spreads: the offsets) or at infinity. Points moved
    2 px across the lines are 2 px away in each.
    """
    fundamental = np.array([[0.0, -forward, 0.0], [forward, 0.0, -1.0], [0.0, 1.0, 0.0]])
    x1 = np.random.default_rng(0).uniform(0, 200, (30, 2))
    line1, line2 = pencil_coordinates(fundamental, x1, x1 + [0.0, 2.0])
    assert np.all(line1[:, 1] == 0) == parallel
    np.testing.assert_allclose(np.hypot(*(line1 - line2).T), 2.0, atol=tolerance)


def test_the_examples_run():
    result = doctest.testmod(epipolar_refit)
    assert result.attempted > 0 and result.failed == 0


coordinates = st.floats(-50.0, 50.0, allow_nan=False, width=32)


@settings(max_examples=60, deadline=None)
@given(
    n1=st.integers(0, 14),
    n2=st.integers(0, 14),
    seed=st.integers(0, 2**16),
    snap=st.sampled_from([0.0, 1.0, 10.0]),
    offset=st.sampled_from([0.0, 1e4]),
    collinear=st.booleans(),
    calibrated=st.booleans(),
)
def test_small_degenerate_and_shifted_sets_give_a_valid_answer(
    n1, n2, seed, snap, offset, collinear, calibrated
):
    """Empty, coincident (snapped to a grid), collinear and far-off point sets, with F or
    E: the refit returns a valid one-to-one result or the first run with a reason, never an
    error.
    """
    rng = np.random.default_rng(seed)
    a, b = rng.uniform(-50, 50, (n1, 2)), rng.uniform(-50, 50, (n2, 2))
    if snap:
        a, b = np.round(a / snap) * snap, np.round(b / snap) * snap
    if collinear:
        a[:, 1], b[:, 1] = 0.5 * a[:, 0], 0.5 * b[:, 0]
    a, b = a + offset, b + offset
    camera = CAMERA if calibrated else None
    out = match_with_refit(a, a, b, b, config=FIRST, camera_matrix=camera, seed=seed % 7)
    m = out.result.matches
    assert out.model in ("essential" if calibrated else "fundamental", "none") and (
        out.model == "none"
    ) == (out.reason != "")
    assert len(out.inliers) == len(out.first.matches)
    assert len(np.unique(m[:, 0])) == len(m) == len(np.unique(m[:, 1]))
    assert np.all((m[:, 0] < n1) & (m[:, 1] < n2))


def test_invalid_settings_are_named():
    a = np.zeros((3, 2))
    with pytest.raises(ValueError, match="threshold_px must be > 0"):
        match_with_refit(a, a, a, a, threshold_px=0.0)
    with pytest.raises(ValueError, match="position_weight >= 0"):
        match_with_refit(a, a, a, a, position_weight=-1.0)
    with pytest.raises(ValueError, match=r"finite 3 x 3 array, got shape \(2, 2\)"):
        match_with_refit(a, a, a, a, camera_matrix=np.eye(2))
    with pytest.raises(ValueError, match="must be invertible"):
        match_with_refit(a, a, a, a, camera_matrix=np.zeros((3, 3)))
