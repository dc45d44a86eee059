"""Undistorted normalised coordinates: a synthetic distorted camera with known intrinsics."""

from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from dac_ros.camera import CameraModel

K = np.array([[520.0, 0.0, 318.0], [0.0, 515.0, 243.0], [0.0, 0.0, 1.0]])


def camera_info(model, d, k=K):
    return SimpleNamespace(distortion_model=model, k=k.reshape(-1).tolist(), d=list(d))


@pytest.mark.parametrize(
    "model,d",
    [
        ("plumb_bob", [-0.28, 0.07, 0.001, -0.0005, 0.0]),
        ("rational_polynomial", [-0.2, 0.05, 0.0005, 0.0002, 0.0, 0.01, 0.0, 0.0]),
        ("equidistant", [-0.02, 0.004, -0.001, 0.0002]),
    ],
)
def test_pixels_of_known_rays_come_back_as_those_rays(model, d):
    rng = np.random.default_rng(3)
    rays = rng.uniform([-0.5, -0.4], [0.5, 0.4], (200, 2))  # X/Z, Y/Z inside the image
    points3d = np.column_stack([rays, np.ones(len(rays))]).reshape(-1, 1, 3)
    if model == "equidistant":
        pixels, _ = cv2.fisheye.projectPoints(
            points3d, np.zeros(3), np.zeros(3), K, np.array(d).reshape(4, 1)
        )
    else:
        pixels, _ = cv2.projectPoints(points3d, np.zeros(3), np.zeros(3), K, np.array(d))
    pixels = pixels.reshape(-1, 2)
    assert np.abs(pixels - (rays * [520, 515] + [318, 243])).max() > 2  # really distorted
    recovered = CameraModel.from_camera_info(camera_info(model, d)).normalise(pixels)
    np.testing.assert_allclose(recovered, rays, atol=2e-4)  # ~0.1 px at f = 520 px


def test_no_distortion_is_the_inverse_intrinsic_matrix_and_bad_infos_are_refused():
    camera = CameraModel.from_camera_info(camera_info("plumb_bob", []))
    np.testing.assert_allclose(
        camera.normalise([[318.0, 243.0], [838.0, 243.0]]), [[0.0, 0.0], [1.0, 0.0]], atol=1e-12
    )
    assert camera.normalise(np.zeros((0, 2))).shape == (0, 2)
    with pytest.raises(ValueError, match="distortion_model 'kannala' is not one of"):
        CameraModel.from_camera_info(camera_info("kannala", []))
    with pytest.raises(ValueError, match="not all 0"):
        CameraModel.from_camera_info(camera_info("plumb_bob", [], k=np.zeros((3, 3))))
    with pytest.raises(ValueError, match="equidistant needs 4"):
        CameraModel.from_camera_info(camera_info("equidistant", [0.1, 0.2]))


@pytest.mark.parametrize(
    "model,d,k,match",
    [
        (
            "plumb_bob",
            [0.1, 0.0, 0.0],
            K,
            r"plumb_bob needs 4 or 5 distortion coefficients .* got 3",
        ),
        ("plumb_bob", [0.0] * 100, K, "got 100"),
        ("rational_polynomial", [0.0] * 6, K, "rational_polynomial needs 8 .* got 6"),
        ("plumb_bob", [np.nan, 0, 0, 0, 0], K, "d must be finite"),
        ("equidistant", [np.nan, 0, 0, 0], K, "d must be finite"),
        ("plumb_bob", [], np.where(np.eye(3) > 0, np.nan, K), "k must be finite"),
        ("plumb_bob", [], np.diag([500.0, 0.0, 1.0]), r"fy = k\[4\] > 0 \(got fx 500, fy 0\)"),
        # fy = 0 behind a row swap: not singular, yet every normalised y came out non-finite
        ("plumb_bob", [], [[1, 0, 0], [0, 0, 1], [0, 1, 0]], "must be a pinhole matrix"),
        ("plumb_bob", [], [[-500, 0, 320], [0, 500, 240], [0, 0, 1]], "got fx -500"),
        ("plumb_bob", [], [[500, 0, 320], [0, -500, 240], [0, 0, 1]], "fy -500"),
        ("plumb_bob", [], [[500, 0, 320], [0, 500, 240], [0, 0, 2]], "must be a pinhole"),
        ("plumb_bob", [], [[500, 0, 320], [3, 500, 240], [0, 0, 1]], "must be a pinhole"),
    ],
)
def test_camera_infos_that_would_fail_or_give_nan_are_refused(model, d, k, match):
    """Issue 22, item 2: such a camera_info was accepted, then every frame failed in
    cv2.undistortPoints or got NaN normalised coordinates.
    """
    with pytest.raises(ValueError, match=match):
        CameraModel.from_camera_info(camera_info(model, d, k=np.asarray(k, float)))


@pytest.mark.parametrize(
    "model,length",
    [("plumb_bob", 4), ("plumb_bob", 5), ("rational_polynomial", 8), ("equidistant", 4)],
)
def test_every_accepted_camera_normalises_to_finite_rays(model, length):
    rng = np.random.default_rng(length)
    camera = CameraModel.from_camera_info(camera_info(model, rng.normal(0, 0.01, length)))
    rays = camera.normalise(rng.uniform([0, 0], [640, 480], (50, 2)))
    assert rays.shape == (50, 2) and np.all(np.isfinite(rays))
