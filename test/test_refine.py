"""Optional RANSAC refinement: outliers of a known homography are flagged; off by default."""

import cv2
import numpy as np
import pytest

from dac_ros.config import pipeline_config
from dac_ros.pipeline import FrameMatcher
from dac_ros.refine import geometric_inliers, ransac_homography
from dac_ros.testing import astronaut_sequence


def test_homography_outliers_are_flagged_and_runs_repeat():
    rng = np.random.default_rng(0)
    p1 = rng.uniform(0, 640, (80, 2))
    H = np.array([[1.01, 0.02, 5.0], [-0.01, 0.99, -3.0], [1e-5, 0, 1]])
    p2 = cv2.perspectiveTransform(p1[None], H)[0] + rng.normal(0, 0.3, p1.shape)
    outliers = rng.choice(80, 12, replace=False)
    p2[outliers] = rng.uniform(0, 640, (12, 2))
    mask = geometric_inliers(p1, p2, model="homography", threshold=3.0)
    expected = np.ones(80, bool)
    expected[outliers] = False
    np.testing.assert_array_equal(mask, expected)
    np.testing.assert_array_equal(geometric_inliers(p1, p2, model="homography"), mask)
    assert geometric_inliers(p1[:3], p2[:3]).tolist() == [True] * 3  # too few to fit
    with pytest.raises(ValueError, match="refinement model"):
        geometric_inliers(p1, p2, model="affine")


def test_a_homography_held_by_a_quarter_is_found_and_none_by_chance():
    """The coarse pass's case: 107 matches, of which 30 (28 %) follow one homography, found
    exactly, and again the same; the same matches with those 30 scrambled too agree on no
    model beyond chance (at most 8 points, as 4 of any sample and a few near its model).
    """
    rng = np.random.default_rng(3)
    p1 = rng.uniform(0, 300, (107, 2))
    H = np.array([[0.9, -0.2, 20.0], [0.2, 0.9, -10.0], [1e-5, 0, 1]])
    p2 = rng.uniform(0, 300, (107, 2))
    p2[:30] = cv2.perspectiveTransform(p1[None, :30], H)[0] + rng.normal(0, 0.3, (30, 2))
    found, inliers = ransac_homography(p1, p2, threshold=1.5, max_iterations=1765)
    assert inliers.tolist() == [True] * 30 + [False] * 77
    grid = np.mgrid[0:300:30, 0:300:30].reshape(2, -1).T.astype(np.float64)[None]
    fitted, true = cv2.perspectiveTransform(grid, found)[0], cv2.perspectiveTransform(grid, H)[0]
    assert np.abs(fitted - true).max() < 1.0  # px, over the whole frame
    again, same = ransac_homography(p1, p2, threshold=1.5, max_iterations=1765)
    np.testing.assert_array_equal(again, found)
    np.testing.assert_array_equal(same, inliers)
    p2[:30] = rng.uniform(0, 300, (30, 2))
    _, chance = ransac_homography(p1, p2, threshold=1.5, max_iterations=1765)
    assert chance is None or chance.sum() <= 8


def test_pipeline_refinement_removes_only_wrong_matches():
    seq = astronaut_sequence(2, seed=7)
    unchecked = {"refine.coherence_px": 0.0, "refine.edge_asymmetry": 0.0}  # RANSAC's alone
    raw = FrameMatcher(pipeline_config(unchecked))
    refined = FrameMatcher(pipeline_config({**unchecked, "refine.model": "homography"}))
    for matcher in (raw, refined):
        matcher.process(seq.frames[0], 0)
    a, b = raw.process(seq.frames[1], 33_000_000), refined.process(seq.frames[1], 33_000_000)
    assert a.refined_out == 0 and b.refined_out == len(a.matches) - len(b.matches)
    ok_a = seq.correct(0, a.keypoints1[a.matches[:, 0]], a.keypoints2[a.matches[:, 1]])
    ok_b = seq.correct(0, b.keypoints1[b.matches[:, 0]], b.keypoints2[b.matches[:, 1]])
    # Measured: 0.971 of the raw matches are right (14 wrong), 1.0 after refinement.
    assert (~ok_a).sum() >= 5 and ok_b.mean() >= 0.99 and (~ok_b).sum() <= 0.25 * (~ok_a).sum()
    # The occluder moves differently from the background: its correct matches are outliers of
    # the camera homography too. Every right match that refinement drops lies on it.
    kept = {tuple(m) for m in b.matches}
    lost_right = np.array(
        [a.keypoints1[i] for (i, j), ok in zip(a.matches, ok_a) if ok and (i, j) not in kept]
    )
    x0, y0, x1, y1 = seq.boxes[0]
    assert len(lost_right) > 0
    assert np.all(
        (lost_right[:, 0] >= x0 - 2)
        & (lost_right[:, 0] < x1 + 2)
        & (lost_right[:, 1] >= y0 - 2)
        & (lost_right[:, 1] < y1 + 2)
    )


def test_the_edge_check_allows_a_match_of_two_detections_twice_a_placements_asymmetry():
    """Four matches, each point to itself, on a frame whose right part is blended half with
    another picture: opposite halves 0.14 / 0.38 / 0.93 / 0.00 apart. With
    ``refine.edge_asymmetry`` 0.3 a placement of the track rescue (put to a fraction of a
    pixel) must stay within 0.3, a match of two detections (each put to a pixel) within 0.6.
    """
    from skimage import data

    from dac_ros.dac import DacResult
    from dac_ros.frames import Frame
    from dac_ros.pair_matching import DETECTED_ASYMMETRY_FACTOR, edge_checked
    from dac_ros.susan import SusanFeatures

    gray = cv2.resize(data.camera(), (200, 200), interpolation=cv2.INTER_AREA)
    other = gray.copy()
    gravel = cv2.resize(data.gravel(), (99, 200), interpolation=cv2.INTER_AREA)
    other[:, 101:] = np.clip(0.5 * gray[:, 101:] + 0.5 * gravel, 0, 255).astype(np.uint8)
    xy = np.array([[100, 60], [100, 140], [100, 100], [40, 100]], np.float32)
    features = SusanFeatures(xy, np.ones(4, np.float32), np.ones(4, np.float32), np.zeros((4, 2)))

    def frame(image):
        return Frame((200, 200), features, np.zeros((4, 1)), None, 0, gray=image)

    matches = np.repeat(np.arange(4)[:, None], 2, axis=1)
    none = np.zeros(4, bool)
    result = DacResult(
        matches, none, none, np.arange(4), np.arange(4), np.zeros(4), 1, True, "converged",
        1.0, np.zeros((4, 1)), np.zeros((4, 1)),
    )  # fmt: skip
    config = pipeline_config({"refine.edge_asymmetry": 0.3})
    assert DETECTED_ASYMMETRY_FACTOR == 2.0

    def kept(placed):
        checked, dropped = edge_checked(result, frame(gray), frame(other), other, config, placed)
        assert dropped == 4 - len(checked.matches)
        return checked.matches[:, 0].tolist()

    assert kept(None) == [0, 1, 3]  # detections: within 0.6
    assert kept(matches) == [0, 3]  # placements: within 0.3
    assert kept(matches[[0, 2, 3]]) == [0, 1, 3]  # 1 was not placed
    assert kept(np.zeros((0, 2), np.int64)) == [0, 1, 3]
    off = pipeline_config({"refine.edge_asymmetry": 0.0})
    assert edge_checked(result, frame(gray), frame(other), other, off, matches)[1] == 0
