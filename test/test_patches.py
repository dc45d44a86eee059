"""Neighbourhoods and their alignment (dac_ros.patches): Lucas-Kanade through the local
motion's linear part finds a rotated or scaled corner where OpenCV's axis-aligned window
stops short, and holds on empty, flat and shifted inputs.
"""

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from skimage import data

from dac_ros.patches import (
    aligned_under_linear,
    correlation,
    half_asymmetry,
    half_correlations,
    neighbourhoods,
    samples,
)
from dac_ros.visibility import refined_positions


def _rotated_pair(angle_deg: float, scale: float):
    """The astronaut (480, 640) uint8, the same rotated by ``angle_deg`` and scaled by
    ``scale`` about the centre, the (2, 3) map, and GFTT corners of the first at least
    60 px inside (their images stay in the frame).
    """
    gray = cv2.resize(
        cv2.cvtColor(data.astronaut(), cv2.COLOR_RGB2GRAY), (640, 480), interpolation=cv2.INTER_AREA
    )
    warp = cv2.getRotationMatrix2D((320, 240), angle_deg, scale)
    second = cv2.warpAffine(gray, warp, (640, 480), borderMode=cv2.BORDER_REFLECT_101)
    corners = cv2.goodFeaturesToTrack(gray, 300, 0.01, 8).reshape(-1, 2).astype(np.float64)
    inside = np.all((corners > 60) & (corners < [580, 420]), axis=1)
    return gray, second, warp, corners[inside]


@pytest.mark.parametrize(("angle_deg", "scale"), [(20.0, 1.0), (0.0, 1.2), (25.0, 0.85)])
def test_a_rotated_or_scaled_corner_is_found_from_pixels_away(angle_deg, scale):
    gray, second, warp, corners = _rotated_pair(angle_deg, scale)
    truth = corners @ warp[:, :2].T + warp[:, 2]
    direction = np.random.default_rng(0).uniform(0, 2 * np.pi, len(corners))
    start = truth + 2.5 * np.column_stack([np.cos(direction), np.sin(direction)])
    linear = np.broadcast_to(warp[:, :2], (len(corners), 2, 2)).copy()

    aligned = aligned_under_linear(gray, corners, second, start, linear)
    axis_aligned = refined_positions(gray, second, corners, start)

    error = np.hypot(*(aligned - truth).T)
    assert np.mean(error < 0.5) >= 0.98  # measured 0.99-1.0 over 202 corners
    assert np.mean(np.hypot(*(axis_aligned - truth).T) < 0.5) <= 0.6  # measured 0.03-0.54
    assert np.median(correlation(gray, corners, second, aligned, linear)) >= 0.98


def test_an_exact_start_stays_and_a_flat_neighbourhood_does_not_move():
    gray, second, warp, corners = _rotated_pair(20.0, 1.0)
    truth = corners @ warp[:, :2].T + warp[:, 2]
    linear = np.broadcast_to(warp[:, :2], (len(corners), 2, 2)).copy()
    stayed = np.hypot(*(aligned_under_linear(gray, corners, second, truth, linear) - truth).T)
    assert np.median(stayed) < 0.05 and np.mean(stayed < 0.2) >= 0.98  # 0.03; 0.99
    flat = np.full((64, 64), 90, np.uint8)
    start = np.array([[30.0, 30.0], [10.5, 40.25]])
    eye = np.broadcast_to(np.eye(2), (2, 2, 2)).copy()
    np.testing.assert_array_equal(
        aligned_under_linear(flat, start, flat, start + 1.5, eye), start + 1.5
    )


def test_samples_less_their_mean_are_the_neighbourhoods():
    gray = cv2.resize(data.camera(), (160, 120), interpolation=cv2.INTER_AREA)
    centres = np.array([[40.3, 50.7], [0.0, 0.0], [159.0, 119.0]])
    raw = samples(gray, centres)
    np.testing.assert_allclose(neighbourhoods(gray, centres), raw - raw.mean(1, keepdims=True))
    assert raw.shape == (3, 169)
    assert samples(gray, np.zeros((0, 2))).shape == (0, 169)


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**16),
    n=st.integers(0, 12),
    size=st.sampled_from([(1, 1), (3, 5), (16, 16), (40, 30)]),
    shift=st.floats(-50, 50),
    flat=st.booleans(),
)
def test_alignment_holds_on_any_input(seed, n, size, shift, flat):
    rng = np.random.default_rng(seed)
    height, width = size
    gray = np.full(size, 128, np.uint8) if flat else rng.integers(0, 256, size, dtype=np.uint8)
    first = rng.uniform(-5, max(width, height) + 5, (n, 2))
    linear = rng.uniform(-2, 2, (n, 2, 2))
    out = aligned_under_linear(gray, first, gray, first + shift, linear)
    assert out.shape == (n, 2)
    assert np.all(np.isfinite(out))


def test_at_an_edge_the_half_on_the_features_surface_still_correlates():
    gray = cv2.resize(data.camera(), (200, 200), interpolation=cv2.INTER_AREA)
    other = gray.copy()
    other[:, 101:] = cv2.resize(data.gravel(), (99, 200), interpolation=cv2.INTER_AREA)
    centres = np.array([[100.0, 60.0], [100.0, 140.0], [40.0, 100.0]])
    whole = correlation(gray, centres, other, centres)
    halves = half_correlations(gray, centres, other, centres)
    assert halves.shape == (3, 4)
    np.testing.assert_allclose(halves[:, 0], 1.0, atol=1e-9)  # left: the same pixels
    assert np.all(halves[:2, 1] < 0.5) and np.all(whole[:2] < 0.9)  # right: the other picture
    np.testing.assert_allclose(halves[2], 1.0, atol=1e-9)  # away from the edge: all alike
    assert half_correlations(gray, np.zeros((0, 2)), other, np.zeros((0, 2))).shape == (0, 4)


def test_a_neighbourhood_on_two_surfaces_that_moved_apart_is_asymmetric():
    """Where the right half shows another picture (a surface that moved otherwise), opposite
    halves correlate apart; on one surface, and under a turn sampled through the turn's
    Jacobian, they correlate alike.
    """
    gray = cv2.resize(data.camera(), (200, 200), interpolation=cv2.INTER_AREA)
    other = gray.copy()
    other[:, 101:] = cv2.resize(data.gravel(), (99, 200), interpolation=cv2.INTER_AREA)
    centres = np.array([[100.0, 60.0], [100.0, 140.0], [40.0, 100.0]])
    asymmetry = half_asymmetry(gray, centres, other, centres)
    assert np.all(asymmetry[:2] > 0.5) and asymmetry[2] < 1e-9
    turn = cv2.getRotationMatrix2D((100.0, 100.0), 30.0, 1.0)
    turned = cv2.warpAffine(gray, turn, (200, 200), flags=cv2.INTER_LINEAR)
    moved = centres @ turn[:, :2].T + turn[:, 2]
    linear = np.repeat(turn[None, :, :2], len(centres), axis=0)
    assert np.all(half_asymmetry(gray, centres, turned, moved, linear) < 0.1)
    assert half_asymmetry(gray, np.zeros((0, 2)), other, np.zeros((0, 2))).shape == (0,)


def _half_correlations_reference(first, second):
    """The halves' correlations as NumPy computes them: each half less its own mean."""
    side = first.shape[1]
    half = side // 2
    halves = (
        (slice(None), slice(0, half + 1)),
        (slice(None), slice(half, side)),
        (slice(0, half + 1), slice(None)),
        (slice(half, side), slice(None)),
    )
    out = np.zeros((len(first), 4))
    for k, (rows, columns) in enumerate(halves):
        x = first[:, rows, columns].reshape(len(first), (half + 1) * side)
        y = second[:, rows, columns].reshape(len(second), (half + 1) * side)
        x = x - x.mean(axis=1, keepdims=True)
        y = y - y.mean(axis=1, keepdims=True)
        norms = np.sqrt((x * x).sum(axis=1) * (y * y).sum(axis=1))
        np.divide((x * y).sum(axis=1), norms, out=out[:, k], where=norms > 1e-9)
    return out


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**16),
    m=st.integers(0, 6),
    half=st.integers(0, 7),
    flat=st.sampled_from(["none", "first", "second", "one half"]),
    integers=st.booleans(),
)
def test_the_compiled_half_correlations_equal_numpys(seed, m, half, flat, integers):
    from dac_ros.kernels.patch_halves import half_correlations_of

    rng = np.random.default_rng(seed)
    side = 2 * half + 1
    first = rng.uniform(0, 255, (m, side, side))
    second = first + rng.normal(0, 40, first.shape)
    if integers:
        first, second = np.round(first), np.round(second)
    if flat == "first":
        first[:] = 77.0
    elif flat == "second":
        second[:] = 3.25
    elif flat == "one half":
        first[:, :, : half + 1] = 12.0
    got = half_correlations_of(first, second)
    assert got.shape == (m, 4)
    assert np.all(np.abs(got) <= 1.0)
    np.testing.assert_allclose(got, _half_correlations_reference(first, second), atol=1e-9)
    if flat in ("first", "second"):
        assert np.all(got == 0.0)
    if flat == "one half" and m:
        assert np.all(got[:, 0] == 0.0)


def test_the_compiled_half_correlations_name_a_bad_shape():
    from dac_ros.kernels.patch_halves import half_correlations_of

    with pytest.raises(ValueError, match="side odd"):
        half_correlations_of(np.zeros((2, 4, 4)), np.zeros((2, 4, 4)))
    with pytest.raises(ValueError, match="alike"):
        half_correlations_of(np.zeros((2, 3, 3)), np.zeros((1, 3, 3)))
