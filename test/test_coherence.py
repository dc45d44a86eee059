"""The check of each match against its neighbours' motion (dac_ros.coherence)."""

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from skimage import data

from dac_ros.coherence import MIN_NEIGHBOURS, coherent, residuals
from dac_ros.config import pipeline_config
from dac_ros.pipeline import match_images


def _two_motions(seed: int):
    """Matches on a 640 x 480 frame: the background under a small homography, a box
    (200 x 150 px) moving 25 px on its own, 5 % of the matches wrong by 4-9 px.

    Returns sites, moved (M, 2) px, wrong (M,) bool and on_box (M,) bool.
    """
    rng = np.random.default_rng(seed)
    sites = rng.uniform([0, 0], [640, 480], (900, 2))
    angle, scale = np.deg2rad(2.0), 1.02
    rotation = scale * np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    centre = np.array([320.0, 240.0])
    moved = (sites - centre) @ rotation.T + centre + [6.0, -4.0]
    on_box = np.all((sites >= [300, 200]) & (sites < [500, 350]), axis=1)
    moved[on_box] = sites[on_box] + [25.0, 10.0]
    wrong = rng.random(len(sites)) < 0.05
    direction = rng.uniform(0, 2 * np.pi, wrong.sum())
    size = rng.uniform(4.0, 9.0, wrong.sum())
    moved[wrong] += np.column_stack([np.cos(direction), np.sin(direction)]) * size[:, None]
    return sites, moved, wrong, on_box


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_wrong_matches_are_dropped_and_both_motions_kept(seed):
    """No global model: the box's own motion is kept like the background's, and the matches
    a few px off their neighbours' motion are dropped.
    """
    sites, moved, wrong, on_box = _two_motions(seed)
    keep = coherent(sites, moved, 3.0)
    # measured: 98-100 % of the wrong ones dropped, 99.4-99.6 % of the right ones kept,
    # 95-99 % of those on the box (the losses at its outline)
    assert (~keep[wrong]).mean() >= 0.95
    assert keep[~wrong].mean() >= 0.99
    assert keep[on_box & ~wrong].mean() >= 0.94


def test_a_match_without_enough_neighbours_is_not_judged():
    sites = np.array([[10.0, 10.0], [300.0, 300.0], [600.0, 40.0]])
    moved = sites + [[0.0, 0.0], [50.0, 0.0], [0.0, -30.0]]
    first, beside = residuals(sites, moved)
    assert first.tolist() == [0.0, 0.0, 0.0] and np.all(np.isinf(beside))
    assert coherent(sites, moved, 1.0).all()


def test_a_lone_match_beside_a_group_is_judged_by_the_group():
    """MIN_NEIGHBOURS matches moving alike around one that moves 6 px otherwise."""
    ring = 10.0 * np.column_stack(
        [np.cos(np.arange(MIN_NEIGHBOURS + 2)), np.sin(np.arange(MIN_NEIGHBOURS + 2))]
    )
    sites = np.vstack([[100.0, 100.0], 100.0 + ring])
    moved = sites + [5.0, 5.0]
    moved[0] += [6.0, 0.0]
    first, _ = residuals(sites, moved)
    assert first[0] == pytest.approx(6.0, abs=1e-6) and np.allclose(first[1:], 0, atol=1e-6)
    assert coherent(sites, moved, 4.0).tolist() == [False] + [True] * len(ring)


def test_the_tolerance_must_be_positive_and_the_arrays_alike():
    with pytest.raises(ValueError, match="tolerance_px must be > 0"):
        coherent(np.zeros((3, 2)), np.zeros((3, 2)), 0.0)
    with pytest.raises(ValueError, match="differ"):
        residuals(np.zeros((3, 2)), np.zeros((2, 2)))


@settings(max_examples=60, deadline=None)
@given(
    n=st.integers(0, 40),
    spread=st.sampled_from([0.0, 1e-3, 5.0, 300.0]),
    line=st.booleans(),
    seed=st.integers(0, 2**16),
)
def test_any_small_degenerate_or_shifted_set_gives_one_flag_per_match(n, spread, line, seed):
    """Empty sets, coincident sites (spread 0), sites on one line, far-off coordinates."""
    rng = np.random.default_rng(seed)
    sites = 1e4 + rng.uniform(0, spread, (n, 2)) if spread else np.full((n, 2), 7.0)
    if line:
        sites[:, 1] = 3.0
    moved = sites + rng.normal(0, 2.0, (n, 2))
    first, beside = residuals(sites, moved)
    keep = coherent(sites, moved, 4.0)
    assert first.shape == beside.shape == keep.shape == (n,)
    assert np.all(np.isfinite(first)) and np.all(first >= 0) and keep.dtype == bool


def _warped_pair(name: str, seed: int):
    """A skimage picture at 640 x 480 and the same under a small homography (rotation <= 4
    deg, scale 0.96-1.04, shift <= 15 px), brighter, with noise; and the homography.
    """
    picture = getattr(data, name)()
    gray = picture if picture.ndim == 2 else cv2.cvtColor(picture, cv2.COLOR_RGB2GRAY)
    gray = cv2.resize(gray, (640, 480))
    rng = np.random.default_rng(seed)
    angle, scale = np.deg2rad(rng.uniform(-4, 4)), rng.uniform(0.96, 1.04)
    turn = [
        [scale * np.cos(angle), -scale * np.sin(angle), 0],
        [scale * np.sin(angle), scale * np.cos(angle), 0],
        [0, 0, 1],
    ]
    centre = np.array([[1, 0, 320], [0, 1, 240], [0, 0, 1.0]])
    motion = centre @ np.array(turn) @ np.linalg.inv(centre)
    motion[:2, 2] += rng.uniform(-15, 15, 2)
    second = cv2.warpPerspective(
        gray, motion, (640, 480), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT_101
    )
    second = second * 1.1 - 8 + rng.normal(0, 2, second.shape)
    x0, y0 = (int(v) for v in rng.uniform([40, 40], [450, 330]))
    second[y0 : y0 + 110, x0 : x0 + 150] = cv2.resize(gray[::-1, ::-1][:240, :320], (150, 110))
    return gray, np.clip(second, 0, 255).astype(np.uint8), motion, (x0, y0, x0 + 150, y0 + 110)


def test_in_the_pipeline_it_drops_wrong_matches_counted_and_not_occluded():
    """Pictures under small homographies: the check drops wrong matches (counted in
    refined_out; their features are not occluded in DAC's map) and hardly a correct one.
    """
    wrong, correct = {4.0: 0, 0.0: 0}, {4.0: 0, 0.0: 0}
    pictures = ("brick", "rocket", "chelsea", "coffee", "camera", "retina")
    for name, seed in ((name, seed) for name in pictures for seed in (0, 1)):
        frame1, frame2, motion, (x0, y0, x1, y1) = _warped_pair(name, seed)
        pairs = {
            px: match_images(frame1, frame2, config=pipeline_config({"refine.coherence_px": px}))
            for px in (4.0, 0.0)
        }
        for px, pair in pairs.items():
            ends = cv2.perspectiveTransform(
                pair.keypoints1[pair.matches[:, 0]].reshape(1, -1, 2).astype(np.float64), motion
            )[0]
            right = np.linalg.norm(ends - pair.keypoints2[pair.matches[:, 1]], axis=1) <= 3
            hidden = np.all((ends >= [x0 - 3, y0 - 3]) & (ends < [x1 + 3, y1 + 3]), axis=1)
            wrong[px] += int((~right & ~hidden).sum())
            correct[px] += int(right.sum())
        on, off = pairs[4.0], pairs[0.0]
        assert len(off.matches) - len(on.matches) == on.refined_out - off.refined_out
        gone = np.setdiff1d(off.matches[:, 0], on.matches[:, 0])
        assert not on.dac.occluded1[gone].any()
    # measured: 13 wrong matches (their point visible) without the check, 5 with it; 10070
    # correct against 10071
    assert wrong[4.0] <= 0.5 * wrong[0.0] and wrong[0.0] >= 8
    assert correct[4.0] >= 0.995 * correct[0.0]
