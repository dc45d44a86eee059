"""Attribute vectors: hand-computed values on small arrays, invariance, selection, normalisation."""

import cv2
import numpy as np
import pytest

from dac_ros import attributes, susan
from dac_ros.attributes import (
    PAPER_ATTRIBUTES,
    AttributeConfig,
    attributes_seen_from,
    compute_attributes,
    normalise_pair,
    patch_source,
)


def at(points):
    points = np.asarray(points, np.float32)
    n = len(points)
    return susan.SusanFeatures(
        points,
        np.ones(n, np.float32),
        np.full(n, 9.0, np.float32),
        np.tile(np.float32([0.5, -0.25]), (n, 1)),
    )


PAPER = AttributeConfig.paper()


def as_dict(row, config=PAPER):
    return dict(zip(config.names, row))


RAW = AttributeConfig.paper(sigma=0)


def test_ramp_has_its_gradient_and_no_curvature():
    yy, xx = np.mgrid[0:40, 0:40]
    ramp = (3 * xx + 2 * yy).astype(np.uint8)
    a = as_dict(compute_attributes(ramp, at([[20, 15]]), RAW)[0], RAW)
    assert a["intensity"] == 90
    assert a["edgeness"] == pytest.approx(np.hypot(3, 2))
    for name in ("laplacian3", "laplacian5", "i_nn", "i_tt", "cornerness_pos", "cornerness_neg"):
        assert a[name] == pytest.approx(0, abs=1e-9), name
    # Moravec: shifts (1,0),(0,1),(1,1),(-1,1) change I by 3, 2, 5, -1 -> min 9 * 1^2 over 3x3
    assert a["moravec"] == pytest.approx(9)
    assert (a["x"], a["y"]) == (20, 15)
    assert (a["usan_area"], a["usan_cx"], a["usan_cy"]) == (9.0, 0.5, -0.25)


def test_parabola_has_known_second_derivatives():
    _yy, xx = np.mgrid[0:40, 0:40]
    parabola = ((xx - 20) ** 2 + 10).clip(0, 255).astype(np.uint8)
    a = as_dict(compute_attributes(parabola, at([[22, 20]]), RAW)[0], RAW)
    assert a["edgeness"] == pytest.approx(4)  # dI/dx = 2 (x - 20)
    assert a["laplacian3"] == pytest.approx(2) and a["laplacian5"] == pytest.approx(2)
    assert a["i_nn"] == pytest.approx(2)  # gradient along x: I_nn = I_xx
    assert a["i_tt"] == pytest.approx(0)
    assert a["moravec"] == 0  # a vertical shift changes nothing


def test_cornerness_sign_follows_edge_curvature():
    # A bright disc: along its edge the level lines curve around the bright side.
    yy, xx = np.mgrid[0:60, 0:60]
    disc = np.where(np.hypot(xx - 30, yy - 30) <= 12, 200, 40).astype(np.uint8)
    bright_disc = as_dict(compute_attributes(disc, at([[42, 30]]), PAPER)[0])
    dark_disc = as_dict(compute_attributes(255 - disc, at([[42, 30]]), PAPER)[0])
    assert bright_disc["i_tt"] < 0 < dark_disc["i_tt"]
    assert bright_disc["cornerness_neg"] > 0 and bright_disc["cornerness_pos"] == 0
    assert dark_disc["cornerness_pos"] > 0 and dark_disc["cornerness_neg"] == 0
    # I_nn + I_tt is the Laplacian (same smoothed 3x3 masks)
    assert bright_disc["i_nn"] + bright_disc["i_tt"] == pytest.approx(bright_disc["laplacian3"])


def test_patch_masks_equal_smoothing_the_whole_frame_first():
    from skimage.data import camera

    gray = camera()[100:200, 100:200]
    points = np.array([[20, 30], [50, 50], [70, 41]], np.float32)
    got = as_dict(compute_attributes(gray, at(points), PAPER).T)
    smooth = cv2.GaussianBlur(gray.astype(np.float64), (7, 7), 1.0)
    ix = cv2.Sobel(smooth, cv2.CV_64F, 1, 0, ksize=3) / 8
    iyy = cv2.Sobel(smooth, cv2.CV_64F, 0, 2, ksize=3) / 4
    ixx = cv2.Sobel(smooth, cv2.CV_64F, 2, 0, ksize=3) / 4
    iy = cv2.Sobel(smooth, cv2.CV_64F, 0, 1, ksize=3) / 8
    r, c = points[:, 1].astype(int), points[:, 0].astype(int)
    np.testing.assert_allclose(got["edgeness"], np.hypot(ix, iy)[r, c], rtol=1e-5)
    np.testing.assert_allclose(got["laplacian3"], (ixx + iyy)[r, c], rtol=1e-5, atol=1e-6)


def test_shifted_image_gives_the_same_attributes_at_shifted_points():
    from skimage.data import camera

    gray = camera()[100:300, 100:300]
    found = susan.susan_features(gray, max_features=40)
    shifted = np.roll(gray, (5, -7), axis=(0, 1))
    moved = susan.SusanFeatures(
        found.xy + np.float32([-7, 5]), found.response, found.usan_area, found.centroid_offset
    )
    inside = np.all((found.xy > 15) & (found.xy < 185), axis=1)
    a = compute_attributes(gray, found, PAPER)[inside]
    b = compute_attributes(shifted, moved, PAPER)[inside]
    names = list(PAPER_ATTRIBUTES)
    photometric = [names.index(n) for n in names if n not in ("x", "y")]
    np.testing.assert_allclose(b[:, photometric], a[:, photometric], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(b[:, names.index("x")], a[:, names.index("x")] - 7)


def test_selection_by_name_and_weights():
    config = AttributeConfig(names=("intensity", "x"), weights={"intensity": 2.0})
    gray = np.arange(100, dtype=np.uint8).reshape(10, 10)
    values = compute_attributes(gray, at([[3, 4], [5, 6]]), config)
    np.testing.assert_array_equal(values, [[43, 3], [65, 5]])
    np.testing.assert_array_equal(config.weight_vector(), [2.0, 1.25 / 50])  # weight 1.25
    with pytest.raises(ValueError, match="unknown attribute names"):
        AttributeConfig(names=("intensity", "colour"))
    with pytest.raises(ValueError, match="not selected"):
        AttributeConfig(names=("x",), weights={"y": 1.0})


def test_normalise_pair_uses_shared_robust_statistics():
    config = AttributeConfig(names=("intensity", "edgeness"))
    first = np.array([[10.0, 1.0], [20.0, 1.0], [30.0, 1.0]])
    second = np.array([[40.0, 1.0], [50.0, 1.0], [1000.0, 1.0]])  # one outlier
    z1, z2, scale = normalise_pair(first, second, config)
    # median of the union = 35; MAD = 15 -> scale 1.4826 * 15; constant column -> scale 1
    np.testing.assert_allclose(scale, [1.4826 * 15, 1.0])
    np.testing.assert_allclose(z1[:, 0], (first[:, 0] - 35) / scale[0])
    np.testing.assert_allclose(z2[:, 1], 0)
    # The same physical value maps to the same normalised value in both frames.
    z1b, z2b, _ = normalise_pair(np.array([[40.0, 1.0]]), np.array([[40.0, 1.0]]), config)
    assert z1b[0, 0] == z2b[0, 0]


def test_empty_features_and_bad_input():
    gray = np.zeros((20, 20), np.uint8)
    assert compute_attributes(gray, susan.SusanFeatures.empty(), PAPER).shape == (
        0,
        len(PAPER_ATTRIBUTES),
    )
    with pytest.raises(ValueError, match="uint8"):
        compute_attributes(gray.astype(float), at([[1, 1]]))
    with pytest.raises(ValueError, match="shape"):
        normalise_pair(np.zeros((2, 3)), np.zeros((2, 3)))


def test_patch_family_is_unit_length_and_brightness_invariant():
    from skimage.data import camera

    config = AttributeConfig(names=("patch",), patch_radius=6, patch_step=3)
    assert config.patch_columns == 25 and config.column_names()[-1] == "patch[24]"
    gray = camera()[100:200, 100:200]
    points = at([[30, 30], [60, 45]])
    patch = compute_attributes(gray, points, config)
    assert patch.shape == (2, 25)
    np.testing.assert_allclose(np.linalg.norm(patch, axis=1), 1.0)
    np.testing.assert_allclose(patch.sum(axis=1), 0.0, atol=1e-9)
    brighter = (gray.astype(float) * 0.8 + 30).astype(np.uint8)
    np.testing.assert_allclose(compute_attributes(brighter, points, config), patch, atol=0.02)


def test_coordinates_and_patch_keep_their_units_in_normalise_pair():
    config = AttributeConfig(names=("intensity", "x"), coordinate_weight=1.0, coordinate_scale=50)
    z1, z2, scale = normalise_pair(
        np.array([[10.0, 100.0], [20.0, 0.0]]), np.array([[30.0, 150.0]]), config
    )
    np.testing.assert_allclose(z1[:, 1], [2.0, 0.0])  # 100 px / 50 px per unit
    np.testing.assert_allclose(z2[:, 1], [3.0])
    assert scale[1] == 1.0


def test_patch_family_is_read_at_sub_pixel_positions():
    """A frame shifted by a fraction of a pixel: the patch read at the shifted sub-pixel
    position is nearly the original's, the one at the nearest pixel is not; at integer
    positions the samples are pixels of the smoothed frame.
    """
    import cv2
    from skimage.data import camera

    config = AttributeConfig(names=("patch",))
    gray = camera()[100:260, 100:260]
    shift = np.array([0.4, -0.3])
    moved = cv2.warpAffine(
        gray,
        np.float32([[1, 0, shift[0]], [0, 1, shift[1]]]),
        gray.shape[::-1],
        flags=cv2.INTER_CUBIC,
        borderMode=cv2.BORDER_REFLECT_101,
    )
    grid = np.stack(np.meshgrid(np.arange(30, 131, 10), np.arange(30, 131, 10)), -1)
    points = grid.reshape(-1, 2).astype(np.float32)
    original = compute_attributes(gray, at(points), config)
    exact = compute_attributes(moved, at(points + shift.astype(np.float32)), config)
    nearest = compute_attributes(moved, at(np.round(points + shift).astype(np.float32)), config)
    exact_error = np.linalg.norm(exact - original, axis=1).mean()
    nearest_error = np.linalg.norm(nearest - original, axis=1).mean()
    assert exact_error < 0.5 * nearest_error, (exact_error, nearest_error)
    sigma = max(config.sigma, 0.5 * config.patch_step)
    smooth = cv2.GaussianBlur(
        gray.astype(np.float32), (11, 11), sigma, borderType=cv2.BORDER_REFLECT_101
    )
    samples = smooth[60 + np.arange(-6, 7, 3)[:, None], 50 + np.arange(-6, 7, 3)[None, :]]
    samples = samples.ravel() - samples.mean()
    np.testing.assert_allclose(
        compute_attributes(gray, at([[50, 60]]), config)[0],
        samples / np.linalg.norm(samples),
        atol=1e-6,
    )


def test_seen_from_the_identity_changes_nothing_and_a_shift_only_the_coordinates():
    rng = np.random.default_rng(5)
    gray = cv2.GaussianBlur((rng.random((60, 80)) * 255).astype(np.uint8), (5, 5), 1.5)
    features = at([[20.0, 15.0], [40.5, 30.25], [60.0, 44.0]])
    config = AttributeConfig.paper(names=PAPER_ATTRIBUTES + ("patch",))
    raw = compute_attributes(gray, features, config)
    np.testing.assert_allclose(
        attributes_seen_from(gray, features, raw, np.eye(3), config), raw, atol=1e-12
    )
    shift = np.array([[1.0, 0, 7], [0, 1, -3], [0, 0, 1]])  # the reference frame was 7, -3 off
    seen = attributes_seen_from(gray, features, raw, shift, config)
    names = config.column_names()
    moved = [names.index("x"), names.index("y")]
    np.testing.assert_allclose(seen[:, moved], features.xy - [7, -3], atol=1e-9)
    rest = [k for k in range(len(names)) if k not in moved]
    np.testing.assert_allclose(seen[:, rest], raw[:, rest], atol=1e-9)


def test_a_frames_patch_source_made_once_gives_the_same_attributes():
    from skimage.data import camera

    gray = camera()[100:260, 150:370].copy()
    features = susan.SusanConfig(max_features=200).detect(gray)
    config = AttributeConfig()
    source = patch_source(gray, config)
    raw = compute_attributes(gray, features, config)
    np.testing.assert_array_equal(
        compute_attributes(gray, features, config, patch_source=source), raw
    )
    motion = np.array([[0.99, -0.1, 4.0], [0.1, 0.99, -2.0], [1e-5, 0, 1]])
    np.testing.assert_array_equal(
        attributes_seen_from(gray, features, raw, motion, config, patch_source=source),
        attributes_seen_from(gray, features, raw, motion, config),
    )
    with pytest.raises(ValueError, match="patch_source must be"):
        compute_attributes(gray, features, config, patch_source=source[1:])


def test_seen_from_a_rotation_turns_the_usan_centroid_back():
    gray = np.full((40, 40), 100, np.uint8)
    features = at([[20.0, 20.0]])  # centroid offset (0.5, -0.25)
    config = AttributeConfig.paper()
    raw = compute_attributes(gray, features, config)
    quarter = np.array([[0.0, -1, 40], [1, 0, 0], [0, 0, 1]])  # reference -> this frame: +90 deg
    seen = attributes_seen_from(gray, features, raw, quarter, config)
    names = config.column_names()
    c = seen[0, [names.index("usan_cx"), names.index("usan_cy")]]
    np.testing.assert_allclose(c, [-0.25, -0.5], atol=1e-12)  # J^-1 (0.5, -0.25)


@pytest.mark.parametrize(
    "motion",
    [
        [[5.0, 0, 0], [0, 5, 0], [0, 0, 1]],  # zoomed in 5x: samples far off the frame
        [[0.0, -1, 0], [1, 0, 0], [0, 0, 1]],  # quarter turn about a corner
        [[1.0, 0, 0], [0, 1, 0], [0.2, 0.0, 1]],  # strong perspective
        [[1e-3, 0, 0], [0, 1e-3, 0], [0, 0, 1]],  # nearly singular
    ],
    ids=["zoom", "quarter-turn", "perspective", "near-singular"],
)
def test_seen_from_any_motion_samples_inside_the_frame(motion):
    """Features at the corners and wild motions: every patch sample is clamped to the frame
    (test_kernel_checks.py runs this bounds-checked), the output is finite.
    """
    rng = np.random.default_rng(1)
    gray = (rng.random((12, 17)) * 255).astype(np.uint8)
    features = at([[0.0, 0.0], [16.0, 11.0], [0.0, 11.0], [8.3, 5.7]])
    config = AttributeConfig(patch_radius=6)
    raw = compute_attributes(gray, features, config)
    seen = attributes_seen_from(gray, features, raw, np.array(motion), config)
    assert seen.shape == raw.shape and np.all(np.isfinite(seen))
    norms = np.linalg.norm(seen[:, 2:], axis=1)
    assert np.all((np.abs(norms - 1) < 1e-9) | (norms == 0))
    with pytest.raises(ValueError, match="homography must be a finite"):
        attributes_seen_from(gray, features, raw, np.full((3, 3), np.nan), config)


def turned_astronaut(degrees: float):
    """The astronaut (gray, 512 x 512) and the same turned by ``degrees`` about its centre,
    with the (3, 3) motion of its pixels.
    """
    from skimage.data import astronaut

    gray = cv2.cvtColor(astronaut(), cv2.COLOR_RGB2GRAY)
    turn = cv2.getRotationMatrix2D((255.5, 255.5), degrees, 1.0)
    turned = cv2.warpAffine(gray, turn, (512, 512), flags=cv2.INTER_LINEAR)
    return gray, turned, np.vstack([turn, [0, 0, 1]])


@pytest.mark.parametrize("degrees", [37.0, 90.0, -150.0])
def test_orientations_turn_with_the_frame_and_oriented_patches_stay(degrees):
    """A feature's intensity-centroid direction turns with the frame (cv2 turns the frame
    counter-clockwise on screen: image angles, y down, change by minus that), and its patch
    sampled in that direction is the same patch; the patch sampled along the frame's axes
    is not.
    """
    gray, turned, motion = turned_astronaut(degrees)
    config = AttributeConfig(names=("patch",))
    xy = np.column_stack(
        [g.ravel() for g in np.meshgrid(np.arange(170, 350, 12.0), np.arange(170, 350, 12.0))]
    )
    here, there = at(xy), at(cv2.transform(xy[None], motion[:2])[0])
    turn = np.angle(
        np.exp(
            1j
            * (
                attributes.orientations(turned, there, config)
                - attributes.orientations(gray, here, config)
            )
        )
    )
    # measured at 37 / 90 / -150 deg: 97 / 100 / 96 % of the 225 points within 10 deg
    assert np.mean(np.abs(np.rad2deg(turn) + degrees) <= 10) >= 0.9
    oriented = np.linalg.norm(
        attributes.oriented_patches(gray, here, config)
        - attributes.oriented_patches(turned, there, config),
        axis=1,
    )
    axes = np.linalg.norm(
        compute_attributes(gray, here, config) - compute_attributes(turned, there, config), axis=1
    )
    # patch distances lie in [0, 2]; measured medians 0.03 / 0.00 / 0.03 (oriented) against
    # 0.87 / 1.45 / 1.69 (along the axes)
    assert np.median(oriented) <= 0.1 and np.median(axes) >= 0.7
    assert attributes.orientations(gray, at(np.zeros((0, 2))), config).shape == (0,)
