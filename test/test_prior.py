"""Predict, then match (dac_ros.prior and the pipeline's use of it): the coarse pass, the
description of a frame seen from another's geometry, the stream prior and its fallbacks on a
pan that reverses and on a cut to another scene.
"""

from dataclasses import replace

import cv2
import numpy as np
import pytest

from dac_ros import pair_matching
from dac_ros import prior as prior_module
from dac_ros.attributes import attributes_seen_from, compute_attributes
from dac_ros.config import pipeline_config
from dac_ros.pipeline import FrameMatcher, coarse_motion, downscaled, match_images
from dac_ros.prior import (
    MotionPrior,
    PriorConfig,
    cold_dac_config,
    fit_motion,
    scaled_homography,
    transformed,
    warm_dac_config,
)
from dac_ros.synthetic_sequence import make_sequence
from dac_ros.testing import moved_pair

FRAME_NS = 33_333_333
#: The stream's and the coarse pass's priors alone: without the track rescue's alignment,
#: whose motion comes first otherwise (and the paper's cold start without it: SUSAN's
#: corners only).
STREAM_ONLY = {"pipeline.rescue_alignment": False}
#: The cold start at the delta floor of the runs with a prior (dac.delta_final): what the
#: pipeline falls back to where every prior fails, and a comparison of the prior alone
#: (``prior.cold_delta_final`` widens the sphere of prior.mode cold: test_cold_mode_*).
COLD = {"prior.mode": "cold", "prior.cold_delta_final": 0.0, "pipeline.rescue_alignment": False}


def correct_matches(pair, motion, tolerance=3.0):
    """(M,) bool: matches within ``tolerance`` px of where ``motion`` (3, 3) takes them."""
    i, j = pair.matches[:, 0], pair.matches[:, 1]
    error = np.linalg.norm(transformed(motion, pair.keypoints1[i]) - pair.keypoints2[j], axis=1)
    return error <= tolerance


def interior_grid():
    x, y = np.meshgrid(np.arange(80, 561, 40), np.arange(80, 401, 40))
    return np.column_stack([x.ravel(), y.ravel()]).astype(np.float64)


def test_scaled_homography_maps_coarse_pixel_centres_to_full_ones():
    coarse = np.array([[1.0, 0, 3], [0, 1, -2], [0, 0, 1]])
    full = scaled_homography(coarse, 2)
    # coarse pixel (x, y) covers full pixels 2x, 2x + 1: its centre is 2x + 0.5
    points = np.array([[10.0, 20.0], [0.0, 0.0]])
    np.testing.assert_allclose(
        transformed(full, 2 * points + 0.5), 2 * transformed(coarse, points) + 0.5
    )


def test_fit_motion_needs_support_and_a_share_of_the_matches():
    rng = np.random.default_rng(0)
    p1 = rng.uniform(0, 600, (100, 2))
    p2 = p1 + [12.0, -7.0]
    fit = fit_motion(p1, p2, threshold=1.0, min_support=20, min_inlier_ratio=0.5)
    assert fit.support == 100 and fit.residual < 1e-4
    p2[:60] = rng.uniform(0, 600, (60, 2))  # 40 % agree
    assert fit_motion(p1, p2, threshold=1.0, min_support=20, min_inlier_ratio=0.5) is None
    assert fit_motion(p1, p2, threshold=1.0, min_support=20).support >= 40
    assert fit_motion(p1[:10], p2[:10], threshold=1.0, min_support=20) is None


def test_fit_motion_stops_ransac_where_a_model_of_the_needed_share_would_have_been_found(
    monkeypatch,
):
    """A model must hold max(min_support / M, min_inlier_ratio) of the M matches; RANSAC
    would find one within log(0.001) / log(1 - q^4) samples if there were one (q = 0.8:
    14; q = 0.5: 108; q = 0.25: 1765; below 0.15: the 2000 of OpenCV's limit).
    """
    asked = []
    real = prior_module.ransac_homography
    monkeypatch.setattr(
        prior_module,
        "ransac_homography",
        lambda *a, **k: asked.append(k["max_iterations"]) or real(*a, **k),
    )
    rng = np.random.default_rng(2)
    p1 = rng.uniform(0, 600, (400, 2))
    p2 = p1 + [5.0, 3.0]
    p2[:300] = rng.uniform(0, 600, (300, 2))  # 25 % agree
    assert fit_motion(p1[:25], p2[:25], threshold=1.0, min_support=20) is None
    assert fit_motion(p1, p2, threshold=1.0, min_support=20, min_inlier_ratio=0.5) is None
    fit = fit_motion(p1, p2, threshold=1.0, min_support=20, min_inlier_ratio=0.25)
    assert fit is not None and fit.support == 100
    assert fit_motion(p1, p2, threshold=1.0, min_support=20).support == 100
    assert asked == [14, 108, 1765, 2000]


def test_the_coarse_pass_finds_a_50_px_8_degree_motion():
    frame1, frame2, motion = moved_pair(50, 8, seed=0)
    config = pipeline_config()
    prior = coarse_motion(downscaled(frame1, 2), downscaled(frame2, 2), 2, config)
    assert prior is not None and prior.source == "coarse"
    grid = interior_grid()
    error = np.linalg.norm(transformed(prior.homography, grid) - transformed(motion, grid), axis=1)
    # measured: 90th percentile 1.2 px on the grid, uncertainty 3.9 px
    assert np.percentile(error, 90) <= 3.0 and prior.uncertainty <= 8.0


def test_cold_dac_config_ends_delta_at_the_cold_floor():
    dac = pipeline_config().dac
    assert dac.delta == (1.0, 0.25)
    assert cold_dac_config(dac, PriorConfig()).delta == (1.0, 0.6)
    assert cold_dac_config(dac, PriorConfig(cold_delta_final=0.0)) is dac
    low = replace(dac, delta=(0.4, 0.1))
    assert cold_dac_config(low, PriorConfig()).delta == (0.6, 0.6)  # never below the floor
    heuristic = replace(dac, delta=None)  # the paper's constant: nothing to end
    assert cold_dac_config(heuristic, PriorConfig()) is heuristic
    with pytest.raises(ValueError, match="cold_delta_final"):
        PriorConfig(cold_delta_final=-0.1)


@pytest.mark.parametrize("seed", [0, 1])
def test_cold_mode_finds_more_matches_with_its_wider_delta_sphere(seed):
    """The paper's path (prior.mode cold, no rescue) on a small motion: with the map learning
    the whole motion, delta's floor of the runs with a prior leaves matchable features
    without a winner; prior.cold_delta_final's wider floor finds them.
    """
    frame1, frame2, motion = moved_pair(10, 2, seed=seed)
    paper = {"prior.mode": "cold", "pipeline.rescue_alignment": False}
    wide = correct_matches(match_images(frame1, frame2, paper), motion)
    narrow_floor = {**paper, "prior.cold_delta_final": 0.0}
    narrow = correct_matches(match_images(frame1, frame2, narrow_floor), motion)
    # measured: 669 / 691 correct at 0.970 / 0.973, against 599 / 605 at 0.987 / 0.987
    assert wide.sum() >= 1.1 * narrow.sum()
    assert wide.mean() >= 0.96 and narrow.mean() >= 0.98


@pytest.mark.parametrize("seed", [0, 1])
def test_two_images_50_px_8_degrees_apart_match_better_with_the_coarse_pass(seed):
    frame1, frame2, motion = moved_pair(50, 8, seed=seed)
    cold = match_images(frame1, frame2, COLD)
    warm = match_images(frame1, frame2, STREAM_ONLY)
    assert (cold.prior, warm.prior) == ("none", "coarse")
    cold_correct, warm_correct = correct_matches(cold, motion), correct_matches(warm, motion)
    # measured (seeds 0 / 1): cold 347 / 368 correct at 0.938 / 0.951; with the pass
    # 409 / 433 at 0.976 / 0.971 (prior.mode cold's own floor, prior.cold_delta_final 0.6:
    # 498 / 523 at 0.910 / 0.936)
    assert warm_correct.mean() >= 0.94
    assert warm_correct.sum() >= 1.1 * cold_correct.sum() and warm_correct.sum() >= 330
    assert warm.dac.epochs < cold.dac.epochs
    # with the defaults, frame 1's features found again in frame 2 by the rescue's alignment
    # join frame 2's corners and give the prior: measured 884 / 909 correct at 1.000 / 0.999
    aligned = match_images(frame1, frame2)
    aligned_correct = correct_matches(aligned, motion)
    assert aligned.prior == "aligned" and aligned.dac.epochs < cold.dac.epochs
    assert aligned_correct.mean() >= 0.98 and aligned_correct.sum() >= 1.3 * warm_correct.sum()


@pytest.mark.parametrize(("translation", "degrees"), [(20, -25), (150, 90), (150, 180), (200, 30)])
def test_the_coarse_pass_finds_any_turn_and_a_shift_beyond_the_pyramids_reach(translation, degrees):
    """The patches along the frame's axes tolerate about 10 degrees and the cold start's
    coordinates a few tens of px: it finds nothing. The coarse pass describes each feature
    in its own direction and without its coordinates: it finds the motion, DAC matches
    under it, and with the defaults the alignment places frame 1's features from it.
    """
    frame1, frame2, motion = moved_pair(translation, degrees, seed=1)
    cold = match_images(frame1, frame2, COLD)
    warm = match_images(frame1, frame2, STREAM_ONLY)
    aligned = match_images(frame1, frame2)
    assert (warm.prior, aligned.prior) == ("coarse", "aligned")
    # measured, correct @ P@3 cold / coarse / aligned: 20 px / -25 deg 0 / 365 @ 0.984 /
    # 677 @ 0.999; 150 px / 90 deg 0 / 358 @ 0.994 / 582 @ 1.0; 150 px / 180 deg
    # 0 / 397 @ 0.995 / 619 @ 1.0; 200 px / 30 deg 0 / 272 @ 0.978 / 514 @ 0.998
    assert correct_matches(cold, motion).sum() <= 5
    assert correct_matches(warm, motion).mean() >= 0.95
    assert correct_matches(warm, motion).sum() >= 250
    assert correct_matches(aligned, motion).mean() >= 0.98
    assert correct_matches(aligned, motion).sum() >= 1.5 * correct_matches(warm, motion).sum()


def periodic_pair(
    translation_px: float, degrees: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A brick wall (scikit-image's, 640 x 480) and the same turned by ``degrees`` about the
    centre and shifted by ``translation_px`` along x, each with 2 grey levels of noise: the
    frames and the motion (3, 3) frame 1 px -> frame 2 px.
    """
    from skimage.data import brick

    wall = cv2.resize(brick(), (640, 480), interpolation=cv2.INTER_AREA)
    motion = np.vstack([cv2.getRotationMatrix2D((320.0, 240.0), degrees, 1.0), [0, 0, 1]])
    motion[0, 2] += translation_px
    turned = cv2.warpPerspective(
        wall, motion, (640, 480), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT_101
    )
    rng = np.random.default_rng(3)
    frames = [
        np.clip(f + rng.normal(0, 2, f.shape), 0, 255).astype(np.uint8) for f in (wall, turned)
    ]
    return frames[0], frames[1], motion


@pytest.mark.parametrize(("translation", "degrees"), [(100, 12), (60, 90)])
def test_the_coarse_pass_finds_the_motion_of_a_periodic_texture(translation, degrees):
    """On a brick wall the coarse pass's search, with no coordinates to tell the repeats
    apart, gets only a fifth of its matches right (measured 30 of 120 at 100 px / 12 deg):
    its homography must explain 15 % of them, and the wall is then matched almost whole
    (measured 735 of 735 and 729 of 731 correct; with 25 %, no motion and no match).
    """
    frame1, frame2, motion = periodic_pair(translation, degrees)
    pair = match_images(frame1, frame2)
    assert pair.prior == "aligned"
    correct = correct_matches(pair, motion)
    assert correct.sum() >= 600 and correct.mean() >= 0.98


def viewpoint_homography(degrees: float, axis_deg: float, focal: float = 500.0) -> np.ndarray:
    """(3, 3): a fronto-parallel plane filling a 640 x 480 view, seen after the camera moved
    round the plane's centre by ``degrees`` about an axis in the image plane at ``axis_deg``
    (``K (R + (I - R) c n^T / d) K^-1``, c = (0, 0, d), n = z).
    """
    K = np.array([[focal, 0, 320.0], [0, focal, 240.0], [0, 0, 1]])
    axis = np.deg2rad(axis_deg)
    R, _ = cv2.Rodrigues(np.array([np.cos(axis), np.sin(axis), 0.0]) * np.deg2rad(degrees))
    c = np.array([0.0, 0.0, 1.0])
    H = K @ (R + np.outer((np.eye(3) - R) @ c, c)) @ np.linalg.inv(K)
    return H / H[2, 2]


@pytest.mark.parametrize(("degrees", "axis_deg"), [(40.0, 0.0), (-40.0, 90.0), (40.0, 45.0)])
def test_a_40_degree_viewpoint_change_is_matched_through_the_alignment(degrees, axis_deg):
    """The plane foreshortened by a 40 degree turn of the view: the alignment's placements,
    checked by DAC, give most of the frame (measured before the oriented coarse pass and the
    fill: 484 / 549 / 476 correct at 0.974 / 0.986 / 0.967; now 816 / 768 / 799 at
    0.996 / 0.988 / 0.986).
    """
    from skimage.data import astronaut

    frame1 = cv2.resize(cv2.cvtColor(astronaut(), cv2.COLOR_RGB2GRAY), (640, 480))
    motion = viewpoint_homography(degrees, axis_deg)
    frame2 = cv2.warpPerspective(frame1, motion, (640, 480))
    pair = match_images(frame1, frame2)
    correct = correct_matches(pair, motion)
    assert pair.prior == "aligned"
    assert correct.sum() >= 650 and correct.mean() >= 0.97


def test_a_frame_seen_from_the_other_ones_geometry_has_the_others_patches():
    """Under a 10 degree rotation the natural patches of corresponding features differ; seen
    through the motion they agree again, and the coordinates are those of frame 1.
    """
    frame1, frame2, motion = moved_pair(20, 10, seed=3, noise=0.0)
    config = pipeline_config().attributes
    detector = pipeline_config().susan
    features1 = detector.detect(frame1)
    features2 = detector.detect(frame2)
    raw1 = compute_attributes(frame1, features1, config)
    raw2 = compute_attributes(frame2, features2, config)
    before = raw2.copy()
    seen = attributes_seen_from(frame2, features2, raw2, motion, config)
    np.testing.assert_array_equal(raw2, before)  # the input is not modified
    back = transformed(np.linalg.inv(motion), features2.xy)
    np.testing.assert_allclose(seen[:, :2], back, atol=1e-9)
    # pairs: each frame-2 feature with the frame-1 feature nearest to where it came from
    distance = np.linalg.norm(back[:, None] - features1.xy[None].astype(np.float64), axis=2)
    nearest = distance.argmin(axis=1)
    close = distance[np.arange(len(back)), nearest] <= 0.75
    assert close.sum() >= 100
    patch = slice(2, None)
    natural = np.einsum("ij,ij->i", raw1[nearest[close], patch], raw2[close, patch])
    rotated = np.einsum("ij,ij->i", raw1[nearest[close], patch], seen[close, patch])
    # measured: median correlation 0.949 before, 0.995 seen through the motion
    assert np.median(rotated) >= 0.98
    assert 1 - np.median(rotated) <= 0.25 * (1 - np.median(natural))


def test_warm_schedules_start_at_the_priors_uncertainty():
    cold = pipeline_config().dac
    settings = PriorConfig()
    tight = warm_dac_config(cold, MotionPrior(np.eye(3), 1.0, "stream"), settings, 0.025)
    assert tight.rho == (25.0, 25.0)  # 5 px, clipped to prior.rho_final
    assert tight.delta == (pytest.approx(np.hypot(0.45, 0.05)), cold.delta[1])
    wide = warm_dac_config(cold, MotionPrior(np.eye(3), 500.0, "stream"), settings, 0.025)
    assert wide.rho == (cold.rho[0], 25.0) and wide.delta == cold.delta  # the cold start's
    assert (wide.alpha, wide.seed) == (cold.alpha, cold.seed)
    # delta 0.453 -> 0.25 reaches its floor in epoch 2, 1.0 -> 0.25 in epoch 4: one there
    assert (tight.max_epochs, wide.max_epochs) == (2, 4)
    unlimited = warm_dac_config(
        cold, MotionPrior(np.eye(3), 1.0, "stream"), PriorConfig(epochs_at_floor=0), 0.025
    )
    assert unlimited.max_epochs == cold.max_epochs
    # The aligned prior's own schedule: one epoch from hypot(0.30, 2 w u), whatever u
    aligned = MotionPrior(np.eye(3), 1.0, "aligned")
    one = warm_dac_config(cold, aligned, settings, 0.025)
    assert one.delta == (pytest.approx(np.hypot(0.30, 0.05)), cold.delta[1])
    assert one.max_epochs == 1 and one.rho == tight.rho
    as_others = warm_dac_config(cold, aligned, PriorConfig(aligned_epochs=0), 0.025)
    assert as_others.max_epochs == 2
    with pytest.raises(ValueError, match="aligned_epochs"):
        PriorConfig(aligned_epochs=-1)


def pan(n_frames, steps, seed=0):
    from skimage.data import astronaut

    source = cv2.resize(cv2.cvtColor(astronaut(), cv2.COLOR_RGB2GRAY), (1024, 768))
    return make_sequence(
        source, n_frames, seed=seed, rotation_deg=0.5, scale_step=0.002, zoom=1.5, steps=steps
    )


def pair_correct(sequence, t, pair):
    """(M,) bool: the pair's matches that are right for frames t - 1 -> t of sequence."""
    m = pair.matches
    return sequence.correct(t - 1, pair.keypoints1[m[:, 0]], pair.keypoints2[m[:, 1]])


def run(sequence, settings=None):
    """[(frame index, PairResult, correct (M,) bool)] for the sequence's pairs."""
    matcher = FrameMatcher(pipeline_config(settings))
    out = []
    for t, frame in enumerate(sequence.frames):
        pair = matcher.process(frame, t * FRAME_NS)
        if pair is not None:
            out.append((t, pair, pair_correct(sequence, t, pair)))
    return out


def test_a_pan_that_reverses_falls_back_and_loses_no_pair():
    """25 px per frame, reversing at frame 6: the stream prior (the previous pair's motion)
    is then 50 px off; its matches fail the check, the coarse pass takes over, and no pair
    has much fewer correct matches than the cold start's.
    """
    n = 10
    sign = np.where(np.arange(n) >= 6, -1.0, 1.0)
    sequence = pan(n, 25.0 * sign[:, None] * np.array([0.8, 0.6]))
    cold = run(sequence, COLD)
    warm = run(sequence, STREAM_ONLY)
    assert [p.prior for _, p, _ in warm] == ["coarse"] + ["stream"] * 4 + ["coarse"] + [
        "stream"
    ] * 3
    assert warm[5][1].priors_rejected >= 1 and warm[5][0] == 6
    for (t, _, cold_correct), (_, _pair, correct) in zip(cold, warm):
        # measured: 0.94-1.03 of the cold start's count, precision 0.942-0.986
        assert correct.sum() >= 0.8 * cold_correct.sum(), t
        assert correct.mean() >= 0.93, t
    # With the defaults the alignment starts from the stream prior and, for the features it
    # misses there, from their last displacement: every pair has the aligned motion, the
    # reversal included (measured: 0.94-1.05 of the count of the cold start with the rescue,
    # precision >= 0.991).
    cold_rescued = run(sequence, {"prior.mode": "cold"})
    aligned = run(sequence)
    assert [p.prior for _, p, _ in aligned] == ["aligned"] * (n - 1)
    for (t, _, cold_correct), (_, _pair, correct) in zip(cold_rescued, aligned):
        assert correct.sum() >= 0.9 * cold_correct.sum(), t
        assert correct.mean() >= 0.97, t


def test_a_cut_to_another_scene_costs_only_the_pair_across_the_cut():
    from skimage.data import coffee

    first = pan(5, np.tile([8.0, 3.0], (5, 1)))
    other = cv2.resize(cv2.cvtColor(coffee(), cv2.COLOR_RGB2GRAY), (1024, 768))
    second = make_sequence(other, 4, seed=1, step_px=6.0, rotation_deg=0.5, zoom=1.5)
    frames = first.frames + second.frames
    runs = []
    for settings in (STREAM_ONLY, COLD):
        matcher = FrameMatcher(pipeline_config(settings))
        runs.append([matcher.process(frame, t * FRAME_NS) for t, frame in enumerate(frames)])
    pairs, cold_pairs = runs
    cut = pairs[5]  # frames 4 -> 5
    assert cut.priors_rejected >= 1 and cut.prior != "stream"
    for t in (6, 7, 8):  # inside the new scene: as good as the cold start's stream
        correct = pair_correct(second, t - 5, pairs[t])
        cold = pair_correct(second, t - 5, cold_pairs[t])
        # measured: 208, 150, 330 correct against the cold start's 217, 172, 322, at
        # precision 0.90-0.97 (the cold start's 0.92-0.96)
        assert correct.sum() >= 0.8 * cold.sum(), t
        assert correct.mean() >= min(0.95, cold.mean() - 0.04), t
    assert pairs[7].prior in ("stream", "refit") and pairs[8].prior == "stream"
    # With the defaults nothing is found again across the cut (the alignment's checks fail,
    # DAC declares every feature occluded: measured 0 matches), and the new scene's pairs are
    # as good as the cold start's with the rescue: measured 252, 332, 585 correct at precision
    # 0.972-0.984, against 282, 367, 626 at 0.951-0.962 (the aligned prior's one epoch trades
    # a tenth of the count for precision; two epochs, prior.aligned_epochs 0, give the same).
    runs = []
    for settings in ({}, {"prior.mode": "cold", "prior.cold_delta_final": 0.0}):
        matcher = FrameMatcher(pipeline_config(settings))
        runs.append([matcher.process(frame, t * FRAME_NS) for t, frame in enumerate(frames)])
    aligned, cold_rescued = runs
    assert len(aligned[5].matches) <= 5 and aligned[5].prior != "aligned"
    for t in (6, 7, 8):
        correct = pair_correct(second, t - 5, aligned[t])
        cold = pair_correct(second, t - 5, cold_rescued[t])
        assert aligned[t].prior == "aligned", t
        assert correct.sum() >= 0.85 * cold.sum(), t
        assert correct.mean() >= max(0.94, cold.mean()), t


def test_frames_skipped_between_two_get_the_motion_once_per_interval():
    """A constant pan with frame 4 not processed (dropped by the node): the pair 3 -> 5 gets
    the previous motion twice, which its matches confirm.
    """
    sequence = pan(7, np.tile([10.0, 4.0], (7, 1)))
    matcher = FrameMatcher(pipeline_config(STREAM_ONLY))
    for t in (0, 1, 2, 3):
        matcher.process(sequence.frames[t], t * FRAME_NS)
    matcher.skip(4 * FRAME_NS)
    pair = matcher.process(sequence.frames[5], 5 * FRAME_NS)
    assert pair.prior == "stream" and pair.priors_rejected == 0
    i, j = pair.matches[:, 0], pair.matches[:, 1]
    truth = sequence.homographies[5] @ np.linalg.inv(sequence.homographies[3])
    error = np.linalg.norm(transformed(truth, pair.keypoints1[i]) - pair.keypoints2[j], axis=1)
    # measured: 0.95 within 3 px (the rest: on the occluder, which moves otherwise)
    assert (error <= 3).mean() >= 0.9 and (error <= 3).sum() >= 250


def test_the_stream_prior_is_dropped_by_a_reset(monkeypatch):
    sequence = pan(4, np.tile([10.0, 4.0], (4, 1)))
    matcher = FrameMatcher(pipeline_config(STREAM_ONLY))
    for t in range(3):
        matcher.process(sequence.frames[t], t * FRAME_NS)
    matcher.reset()
    calls = []
    real = pair_matching.coarse_motion
    monkeypatch.setattr(
        pair_matching, "coarse_motion", lambda *a, **k: calls.append(1) or real(*a, **k)
    )
    assert matcher.process(sequence.frames[3], 3 * FRAME_NS) is None
    pair = matcher.process(sequence.frames[2], 4 * FRAME_NS)  # back 10 px: a new motion
    assert pair.prior == "coarse" and calls == [1]


def test_prior_settings_are_checked_by_name():
    with pytest.raises(ValueError, match=r"prior\.mode='bogus' is not one of"):
        pipeline_config({"prior.mode": "bogus"})
    with pytest.raises(ValueError, match=r"prior.coarse_level=7 is outside \[0, 4\]"):
        pipeline_config({"prior.coarse_level": 7})
    config = pipeline_config({"prior.mode": "cold", "prior.min_support": 30})
    assert config.prior == PriorConfig(mode="cold", min_support=30)


def test_the_coarse_pass_runs_once_a_pair_when_the_alignment_searched_with_it(monkeypatch):
    """Where nothing predicted the motion, the track rescue's search runs the coarse pass;
    when DAC's turn for the coarse prior comes (here: the alignment's own prior left out), it
    takes that prior, not a second pass on the same frames, and matches as the second pass
    would have.
    """
    from dac_ros import coarse, tracks

    frame1, frame2, motion = moved_pair(150, 90, seed=1)
    calls = []
    real = coarse.coarse_motion

    def counted(*args, **kwargs):
        calls.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(coarse, "coarse_motion", counted)  # the search's
    monkeypatch.setattr(pair_matching, "coarse_motion", counted)  # the pair's
    monkeypatch.setattr(pair_matching, "aligned_prior", lambda alignment: None)
    pair = match_images(frame1, frame2)
    assert pair.prior == "coarse" and calls == [1]
    correct = correct_matches(pair, motion)
    assert correct.mean() >= 0.95 and correct.sum() >= 250
    # the search's result withheld: the pair runs the pass again, to the same matches
    search = tracks.searched_motion
    monkeypatch.setattr(tracks, "searched_motion", lambda *a, **k: (False, search(*a, **k)[1]))
    calls.clear()
    again = match_images(frame1, frame2)
    assert calls == [1, 1]
    np.testing.assert_array_equal(again.matches, pair.matches)
