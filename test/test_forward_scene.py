"""The ray-cast forward-driving scene (dac_ros.forward_scene): its truth agrees with the
images it renders, it tells visible from hidden from out of view, a moving box carries its
points, and DAC is scored on it as bench/forward.py scores it.
"""

import cv2
import numpy as np
import pytest
from skimage import data

from dac_ros.config import pipeline_config
from dac_ros.forward_scene import (
    HIDDEN,
    OUT_OF_VIEW,
    VISIBLE,
    box,
    corridor,
    make_forward_sequence,
)
from dac_ros.pipeline import FrameMatcher
from dac_ros.visibility import OCCLUDED
from dac_ros.visibility import OUT_OF_VIEW as OUT

pytestmark = pytest.mark.slow


def scene(moving=(0.0, 0.0, 0.0)):
    gray = cv2.cvtColor(data.astronaut(), cv2.COLOR_RGB2GRAY)
    walls = [data.brick(), data.grass(), data.camera(), data.moon(), gray]
    rectangles = corridor(*walls)
    rectangles += box((-1.9, 0.4, 2.2), (-0.9, 1.5, 3.0), gray)  # passed on the left
    rectangles += box((-0.3, 0.3, 6.0), (0.4, 1.0, 6.6), data.coins(), velocity=moving)
    return rectangles


@pytest.fixture(scope="module")
def drive():
    """320 x 240, 8 frames, 0.15 m a frame past the near box."""
    return make_forward_sequence(scene(), 8, size=(320, 240), focal=250.0, speed=0.15, seed=4)


def test_the_truth_agrees_with_what_is_rendered(drive):
    for t in (0, 4):
        points = cv2.goodFeaturesToTrack(drive.frames[t], 400, 0.01, 5).reshape(-1, 2)
        moved, codes = drive.truth(t, points)
        found, ok, _ = cv2.calcOpticalFlowPyrLK(
            drive.frames[t],
            drive.frames[t + 1],
            points.astype(np.float32).reshape(-1, 1, 2),
            None,
            winSize=(15, 15),
            maxLevel=3,
        )
        visible = (codes == VISIBLE) & (ok.ravel() == 1)
        error = np.linalg.norm(found.reshape(-1, 2) - moved, axis=1)[visible]
        # (the misses are mostly corners on a depth edge, whose pixel sees the far side)
        assert visible.sum() > 200 and np.mean(error < 1.0) > 0.85 and np.median(error) < 0.3
    # a pixel's 3D point projects back onto itself, at the depth the ray cast gives
    grid = np.mgrid[5:315:10, 5:235:10].reshape(2, -1).T.astype(float)
    world, which = drive.points_3d(3, grid)
    back, depth = drive.project(3, world)
    assert np.all(which >= 0) and np.abs(back - grid).max() < 1e-6
    assert np.allclose(depth, drive.cast(3, grid)[0])


def test_visible_hidden_and_out_of_view_are_told_apart(drive):
    grid = np.mgrid[1:319:3, 1:239:3].reshape(2, -1).T.astype(float)
    # three frames on, the strips the near box covers are wider than the edge rule's pixel
    codes = np.concatenate([drive.visibility(t, grid, t + 3) for t in range(5)])
    counts = np.bincount(codes, minlength=3)
    assert counts[VISIBLE] > 0.7 * len(codes) and counts[HIDDEN] > 10 and counts[OUT_OF_VIEW] > 300
    # out of view: near the edges, where forward motion pushes points out
    moved, codes = drive.truth(2, grid)
    out = codes == OUT_OF_VIEW
    assert np.all(
        (moved[out, 0] < 0) | (moved[out, 0] > 319) | (moved[out, 1] < 0) | (moved[out, 1] > 239)
    )
    # hidden: in the frame, but a nearer surface is there in the next frame
    hidden = np.flatnonzero(codes == HIDDEN)
    if len(hidden):
        _, depth = drive.project(3, drive.points_3d(2, grid[hidden])[0])
        seen, _ = drive.cast(3, moved[hidden])
        assert np.all(seen < depth)


def test_a_moving_box_carries_its_points():
    still = make_forward_sequence(scene(), 2, size=(320, 240), focal=250.0, speed=0.0, seed=1)
    moving = make_forward_sequence(
        scene(moving=(0.05, 0.0, 0.0)), 2, size=(320, 240), focal=250.0, speed=0.0, seed=1
    )
    face = np.array([[0.05, 0.65, 6.0]])  # the middle of the box's front face
    centre, depth = still.project(0, face)
    _, which = moving.cast(0, centre)
    assert moving.rectangles[which[0]].velocity == (0.05, 0.0, 0.0)
    before, _ = still.truth(0, centre)
    after, codes = moving.truth(0, centre)
    assert codes[0] == VISIBLE
    # 5 cm sideways at that depth: 250 * 0.05 / depth px further right than the still box
    assert after[0, 0] - before[0, 0] == pytest.approx(250 * 0.05 / depth[0], rel=0.05)


def test_dac_on_the_drive_is_scored_against_the_truth(drive):
    matcher = FrameMatcher()
    correct, matched, flagged, right, not_visible, kinds_right = 0, 0, 0, 0, 0, 0
    for t, frame in enumerate(drive.frames):
        result = matcher.process(frame, t * 100_000_000)
        if result is None:
            continue
        i, j = result.matches[:, 0], result.matches[:, 1]
        good = drive.correct(t - 1, result.keypoints1[i], result.keypoints2[j])
        correct, matched = correct + good.sum(), matched + len(good)
        codes = drive.visibility(t - 1, result.keypoints1)
        states = result.states1
        says = (states == OCCLUDED) | (states == OUT)
        flagged += says.sum()
        right += (says & (codes != VISIBLE)).sum()
        not_visible += (codes != VISIBLE).sum()
        both = says & (codes != VISIBLE)
        kinds_right += ((states[both] == OUT) == (codes[both] == OUT_OF_VIEW)).sum()
    # measured: 760 correct a pair at 0.994
    assert correct / matched > 0.98 and correct / 7 > 600, (correct, matched)
    # the published map of frame 1 (OCCLUDED or OUT_OF_VIEW) against the truth; measured:
    # precision 0.83 (124 of 150), recall 0.89 (of 139), the kinds told apart 0.98 (DAC's
    # own map: recall 0.91 at precision 0.22)
    assert right / flagged >= 0.8 and right / not_visible >= 0.85, (flagged, right, not_visible)
    assert kinds_right / right >= 0.9


def test_the_edge_check_drops_corners_that_straddle_two_surfaces():
    """Corners that a nearer surface's outline makes with the texture behind it slide along
    the outline as the surfaces move apart; the check of both halves of each match's
    neighbourhood (refine.edge_asymmetry) drops most of the wrong matches they give and few
    right ones.
    """

    def gray(name):
        image = getattr(data, name)()
        return cv2.cvtColor(image, cv2.COLOR_RGB2GRAY) if image.ndim == 3 else image

    rectangles = corridor(*(gray(n) for n in ("grass", "brick", "chelsea", "moon", "coffee")))
    rectangles += box((-1.9, 0.4, 2.8), (-0.9, 1.5, 3.6), gray("astronaut"))
    rectangles += box((0.7, -0.3, 5.0), (1.8, 1.5, 6.2), gray("rocket"))
    walk = make_forward_sequence(rectangles, 10, speed=0.07, seed=1)  # 640 x 480, slowly
    counts = {}
    for asymmetry in (0.0, 0.3):  # off, the default
        matcher = FrameMatcher(pipeline_config({"refine.edge_asymmetry": asymmetry}))
        right = wrong = 0
        for t, frame in enumerate(walk.frames):
            result = matcher.process(frame, t * 100_000_000)
            if result is None:
                continue
            i, j = result.matches[:, 0], result.matches[:, 1]
            good = walk.correct(t - 1, result.keypoints1[i], result.keypoints2[j])
            right, wrong = right + good.sum(), wrong + (~good).sum()
        counts[asymmetry] = (int(right), int(wrong))
    (right_off, wrong_off), (right_on, wrong_on) = counts[0.0], counts[0.3]
    # measured: 8266 right and 171 wrong without the check, 8133 and 124 with it (0.6: 8191
    # and 161)
    assert wrong_on <= 0.8 * wrong_off and right_on >= 0.98 * right_off, counts
