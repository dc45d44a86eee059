"""The track rescue's parts: SUSAN values at given positions, the alignment that finds a
track's neighbourhood again, and the features the rescue adds to a frame.
"""

import cv2
import numpy as np
import pytest
from skimage.data import astronaut

from dac_ros import susan, tracks
from dac_ros.config import pipeline_config
from dac_ros.pipeline import FrameMatcher
from dac_ros.testing import astronaut_sequence, moved_pair
from dac_ros.tracks import (
    DEFAULT_RESCUE,
    aligned_positions,
    aligned_rescue,
    aligned_through,
)

#: The astronaut at 4 x its size: a frame moved by a multiple of 1/4 px is a crop of it moved
#: by whole pixels, averaged back down (no interpolation error in the truth).
FINE = cv2.resize(
    cv2.cvtColor(astronaut(), cv2.COLOR_RGB2GRAY), None, fx=4, fy=4, interpolation=cv2.INTER_CUBIC
)


def _frame(dx: float = 0.0, dy: float = 0.0) -> np.ndarray:
    """(240, 320) uint8: the crop at (120, 100) of the astronaut moved by (dx, dy) px."""
    x, y = round(4 * (120 - dx)), round(4 * (100 - dy))
    crop = FINE[y : y + 4 * 240, x : x + 4 * 320]
    return cv2.resize(crop, (320, 240), interpolation=cv2.INTER_AREA)


GRAY = cv2.resize(FINE[400 : 400 + 960, 480 : 480 + 1280], (320, 240), interpolation=cv2.INTER_AREA)
FRAME = _frame()


def _corners(image: np.ndarray, count: int = 400, margin: int = 30) -> np.ndarray:
    """(N, 2) float64 corners at least ``margin`` px inside ``image``."""
    found = cv2.goodFeaturesToTrack(image, count, 0.01, 7).reshape(-1, 2).astype(np.float64)
    h, w = image.shape
    inside = np.all((found >= margin) & (found < [w - margin, h - margin]), axis=1)
    return found[inside]


def test_features_at_the_detectors_corners_give_the_detectors_values():
    detector = susan.SusanConfig(subpixel=False, max_features=300)
    features = detector.detect(GRAY)
    smoothed = detector.presmoothed(GRAY)
    again = susan.features_at(smoothed, features.xy, t=features.threshold)
    assert len(features) >= 200
    np.testing.assert_array_equal(again.xy, features.xy)
    np.testing.assert_array_equal(again.response, features.response)
    np.testing.assert_array_equal(again.usan_area, features.usan_area)
    np.testing.assert_array_equal(again.centroid_offset, features.centroid_offset)
    assert again.threshold == features.threshold


def test_features_at_refuses_positions_the_mask_would_leave():
    image = np.zeros((20, 30), np.uint8)
    assert len(susan.features_at(image, [[4.6, 4.6], [24.4, 14.4]])) == 2  # pixels 5 and 24
    for bad in ([4.4, 10.0], [10.0, 14.6], [np.nan, 10.0]):
        with pytest.raises(ValueError, match=r"xy\[1\] = .* is not at least 5 px inside the 30x20"):
            susan.features_at(image, [[10.0, 10.0], bad])
    with pytest.raises(ValueError, match="at least 7 px"):
        susan.features_at(image, [[6.0, 10.0]], mode="quick")
    with pytest.raises(ValueError, match="mode must be 'full' or 'quick'"):
        susan.features_at(image, [[10.0, 10.0]], mode="edges")


@pytest.mark.parametrize(
    ("shift", "guess_error"),
    [((3.25, -2.75), (0.0, 0.0)), ((3.25, -2.75), (4.0, -3.0)), ((21.5, 12.75), (-18.0, -9.0))],
    ids=["exact-guess", "guess-5px-off", "guess-20px-off"],
)
@pytest.mark.parametrize("window", [DEFAULT_RESCUE.window, DEFAULT_RESCUE.retry_window])
def test_alignment_finds_a_known_subpixel_shift(shift, guess_error, window):
    """The pyramid finds the neighbourhood from a prediction up to about 20 px off; found
    positions lie within 0.2 px of the truth (the median within 0.05: 8-bit frames). The
    narrower window finds slightly fewer (measured: 188-190 of 191 at 9 px, all at 13 px;
    within 0.2 px 94-95 % against 96-97 %).
    """
    origins = _corners(FRAME)
    moved = _frame(*shift)
    truth = origins + shift
    found = aligned_positions(FRAME, moved, origins, truth + guess_error, window=window)
    error = np.linalg.norm(found - truth, axis=1)
    assert len(origins) >= 100
    assert np.mean(np.isfinite(error)) >= (0.98 if window < 13 else 1.0)
    assert np.nanmedian(error) <= 0.05, np.sort(error)[::-1][:10]
    assert np.mean(error <= 0.2) >= (0.93 if window < 13 else 0.95), np.sort(error)[::-1][:10]
    assert np.all(np.isnan(error) | (error <= 0.5))  # a found position is never far off


def test_alignment_drops_neighbourhoods_that_changed():
    """Where the frame shows something else (an occluder), the forward-backward check fails
    and no position is given; elsewhere positions are found.
    """
    origins = _corners(FRAME)
    moved = _frame(2.0, 1.0)
    rng = np.random.default_rng(3)
    occluder = cv2.GaussianBlur(rng.integers(0, 256, (50, 70)).astype(np.uint8), (0, 0), 1.5)
    moved[95:145, 125:195] = occluder
    moved_to = origins + (2.0, 1.0)
    hidden = np.all(moved_to >= (125, 95), axis=1) & np.all(moved_to < (195, 145), axis=1)
    # the pyramid's top levels see far: only points 40 px off or more are sure to be unaffected
    near = np.all(moved_to >= (125 - 40, 95 - 40), axis=1) & np.all(moved_to < (235, 185), axis=1)
    clear = ~near
    found = aligned_positions(FRAME, moved, origins, origins + (2.0, 1.0))
    lost = np.isnan(found[:, 0])
    assert hidden.sum() >= 10 and clear.sum() >= 20
    assert lost[hidden].mean() >= 0.9, lost[hidden].mean()
    assert lost[clear].mean() <= 0.05, lost[clear].mean()


@pytest.mark.jit_only
def test_the_rescue_places_the_previous_features_spaced_and_within_the_budget():
    """After two frames, the third gets features where the previous frame's features are
    found, after the detections it keeps: none of those within ``rescue.spacing_px`` of a placed
    one (the same corner), placed ones as far from each other; max_features holds.
    """
    seq = astronaut_sequence(3, seed=5)
    for max_features in (1000, 300):
        config = pipeline_config({"susan.max_features": max_features})
        matcher = FrameMatcher(config)
        for t in range(2):
            matcher.process(seq.frames[t], t * 33_000_000)
        previous, basis = matcher._previous, matcher._basis
        smoothed = config.susan.presmoothed(seq.frames[2])
        detected = config.susan.detect(smoothed, t=previous.features.threshold, presmoothed=True)
        with_rescue, own, alignment = aligned_rescue(
            seq.frames[2], smoothed, detected, basis, config, stamp_ns=2 * 33_000_000
        )
        assert len(alignment.found) >= 0.9 * len(previous.features)
        is_detection = (with_rescue.xy[:, None] == detected.xy[None]).all(axis=2)
        kept = int(np.argmin(is_detection.any(axis=1)))  # the detections kept, then the rest
        head, tail = with_rescue.xy[:kept], with_rescue.xy[kept:]
        assert not is_detection[kept:].any() and len(tail) >= 0.5 * min(max_features, 600)
        assert len(with_rescue) <= max_features
        order = np.flatnonzero(is_detection[:kept].any(axis=0))
        assert np.all(np.diff(order) > 0)  # the kept detections in their order, strongest first
        if len(head):
            gaps = np.linalg.norm(head[:, None] - tail[None], axis=2)
            assert gaps.min() >= DEFAULT_RESCUE.spacing_px
        gaps = np.linalg.norm(tail[:, None] - tail[None], axis=2) + np.diag(np.full(len(tail), 9))
        assert gaps.min() >= DEFAULT_RESCUE.spacing_px
        # the placed features lie where the previous frame's features truly went
        truth, _ = seq.expected(1, previous.features.xy)
        nearest = np.linalg.norm(tail[:, None] - truth[None], axis=2).min(axis=1)
        assert np.mean(nearest <= 0.5) >= 0.9, np.mean(nearest <= 0.5)
        # the basis for the next frame: these features, the placed ones one frame older
        np.testing.assert_array_equal(own.xy, with_rescue.xy.astype(np.float64))
        assert np.all(own.ages[:kept] == 1) and np.all(own.ages[kept:] >= 2)
        assert own.stamp_ns == 2 * 33_000_000 and own.interval_s == pytest.approx(0.033)
        assert own.motion is not None and own.gray is not seq.frames[2]
        np.testing.assert_array_equal(own.gray, seq.frames[2])


@pytest.mark.jit_only
def test_without_a_frame_before_the_rescue_adds_nothing_and_starts_the_basis():
    seq = astronaut_sequence(3, seed=5)
    config = pipeline_config()
    smoothed = config.susan.presmoothed(seq.frames[2])
    detected = config.susan.detect(smoothed, presmoothed=True)
    features, own, alignment = aligned_rescue(seq.frames[2], smoothed, detected, None, config)
    assert features is detected and alignment is None
    np.testing.assert_array_equal(own.xy, detected.xy.astype(np.float64))
    assert np.all(own.ages == 1) and not own.displacement.any() and own.motion is None
    off = pipeline_config({"pipeline.rescue_alignment": False})
    assert aligned_rescue(seq.frames[2], smoothed, detected, own, off) == (detected, None, None)


@pytest.mark.jit_only
def test_the_rescue_takes_its_numbers_from_the_rescue_settings():
    """The ``rescue.*`` settings reach the alignment: a forward-backward check that no
    position passes places nothing, a window of the retry's size finds what the default does.
    """
    seq = astronaut_sequence(3, seed=5)
    outcomes = {}
    for name, settings in {
        "defaults": {},
        "no round trip passes": {"rescue.round_trip_px": 0.0},
        "13 px everywhere": {"rescue.window": 13},
    }.items():
        config = pipeline_config(settings)
        basis = None
        for frame in seq.frames[:2]:
            smoothed = config.susan.presmoothed(frame)
            detected = config.susan.detect(smoothed, presmoothed=True)
            _, basis, alignment = aligned_rescue(frame, smoothed, detected, basis, config)
        outcomes[name] = len(alignment.found)
    assert outcomes["defaults"] >= 800 and outcomes["no round trip passes"] == 0, outcomes
    assert abs(outcomes["13 px everywhere"] - outcomes["defaults"]) <= 0.05 * outcomes["defaults"]
    with pytest.raises(ValueError, match=r"rescue\.window=1 is outside"):
        pipeline_config({"rescue.window": 1})


@pytest.mark.jit_only
def test_a_pair_says_which_features_the_rescue_placed_and_where():
    """``PairResult.placements``: each of the previous frame's features the alignment placed,
    with the current feature it became: where the truth puts it, each feature at most once,
    the placed ones after the detections; DAC's matches are mostly placements. None without
    the rescue.
    """
    seq = astronaut_sequence(4, seed=5)
    matcher = FrameMatcher(pipeline_config())
    results = [matcher.process(frame, t * 33_000_000) for t, frame in enumerate(seq.frames)]
    for t, result in enumerate(results[1:], start=1):
        i, j = result.placements.T
        assert result.placements.dtype == np.int64
        assert len(np.unique(i)) == len(i) and len(np.unique(j)) == len(j)
        assert len(i) >= 0.8 * len(result.keypoints1), (t, len(i))
        truth, visible = seq.expected(t - 1, result.keypoints1[i])
        error = np.linalg.norm(truth - result.keypoints2[j], axis=1)
        assert np.mean(error[visible] <= 0.5) >= 0.9, (t, np.mean(error[visible] <= 0.5))
        assert j.min() == len(result.keypoints2) - len(j)  # the placed ones come last
        placed = {tuple(pair) for pair in result.placements.tolist()}
        share = np.mean([tuple(pair) in placed for pair in result.matches.tolist()])
        assert share >= 0.9, (t, share)
    off = FrameMatcher(pipeline_config({"pipeline.rescue_alignment": False}))
    unplaced = [off.process(frame, t * 33_000_000) for t, frame in enumerate(seq.frames[:2])]
    assert unplaced[1].placements.shape == (0, 2)


@pytest.mark.jit_only
def test_the_rescue_reads_nothing_of_dacs_matches():
    """A frame's alignment is a function of the frame before's basis alone (what the
    detection worker has while DAC matches that frame): with DAC's results of the pair
    before changed (no matches at all), the next frame gets the same features.
    """
    from dataclasses import replace

    seq = astronaut_sequence(4, seed=5)
    outcomes = []
    for spoil in (False, True):
        matcher = FrameMatcher()
        for t in range(3):
            if spoil and t == 2:
                previous = matcher._previous
                matcher._previous = replace(
                    previous, track_lengths=np.ones_like(previous.track_lengths)
                )
                matcher._memory.clear()
            pair = matcher.process(seq.frames[t], t * 33_000_000)
        outcomes.append(pair.keypoints2)
    np.testing.assert_array_equal(outcomes[0], outcomes[1])
    assert len(outcomes[0]) >= 600


@pytest.mark.jit_only
def test_features_beyond_the_searchs_reach_are_aligned_again_from_the_motion_it_found():
    """Two frames and no prediction (a first pair): the search from where the features were
    finds the near ones; the others are aligned again from where the homography of those puts
    them, and land where the camera motion took them.
    """
    frame1, frame2, motion = moved_pair(70.0, 10.0, seed=2)
    config = pipeline_config()
    smoothed1, smoothed2 = (config.susan.presmoothed(f) for f in (frame1, frame2))
    detected1 = config.susan.detect(smoothed1, presmoothed=True)
    _, basis, _ = aligned_rescue(frame1, smoothed1, detected1, None, config)
    detected2 = config.susan.detect(smoothed2, presmoothed=True)
    _, _, alignment = aligned_rescue(frame2, smoothed2, detected2, basis, config)
    searched = aligned_positions(  # the rescue's first pass, without a prediction
        frame1,
        frame2,
        basis.xy,
        basis.xy,
        window=DEFAULT_RESCUE.search_window,
        levels=DEFAULT_RESCUE.search_levels,
    )
    by_search = np.all(np.isfinite(searched), axis=1)
    truth = cv2.perspectiveTransform(basis.xy.reshape(1, -1, 2), motion)[0]
    right_by_search = (np.linalg.norm(searched - truth, axis=1) <= 1.0).sum()
    truth = cv2.perspectiveTransform(alignment.origins.reshape(1, -1, 2), motion)[0]
    right = (np.linalg.norm(alignment.found - truth, axis=1) <= 1.0).sum()
    added = len(alignment.found) - by_search.sum()
    # measured: the search 320 found, 181 within 1 px; then 550 found, 380 within 1 px
    assert added >= 0.5 * by_search.sum()
    assert right - right_by_search >= 0.8 * added


@pytest.mark.parametrize(("translation", "degrees"), [(8.0, 2.0), (40.0, 8.0)])
def test_a_first_pair_searches_a_probe_and_aligns_the_rest_from_its_motion(
    translation, degrees, monkeypatch
):
    """No prediction, a motion the search reaches: the probe (``rescue.search_probe``
    features) is searched with the wide window and the pyramid; the rest start where the
    motion the probe's placements agree on puts them (and few are searched after that), and
    land where the camera took them.
    """
    frame1, frame2, motion = moved_pair(translation, degrees, seed=3)
    config = pipeline_config()
    smoothed1, smoothed2 = (config.susan.presmoothed(f) for f in (frame1, frame2))
    detected1 = config.susan.detect(smoothed1, presmoothed=True)
    _, basis, _ = aligned_rescue(frame1, smoothed1, detected1, None, config)
    windows = []
    aligned = tracks.aligned_positions

    def spied(before, now, origins, expected, **how):
        windows.append((how["window"], how["levels"], len(origins)))
        return aligned(before, now, origins, expected, **how)

    monkeypatch.setattr(tracks, "aligned_positions", spied)
    detected2 = config.susan.detect(smoothed2, presmoothed=True)
    _, _, alignment = aligned_rescue(frame2, smoothed2, detected2, basis, config)
    wide = (DEFAULT_RESCUE.search_window, DEFAULT_RESCUE.search_levels)
    searched = sum(n for window, levels, n in windows if (window, levels) == wide)
    truth = cv2.perspectiveTransform(alignment.origins.reshape(1, -1, 2), motion)[0]
    right = np.linalg.norm(alignment.found - truth, axis=1) <= 1.0
    # measured: 1000 features, 200 + 7 / 200 + 58 searched; 994 / 941 found, 99.5 / 95.0 %
    # within 1 px
    probe = DEFAULT_RESCUE.search_probe
    assert len(basis.xy) >= 900 and probe <= searched <= probe + 0.1 * len(basis.xy)
    assert alignment.motion is not None
    assert len(right) >= 0.88 * len(basis.xy) and right.mean() >= 0.93


def test_under_a_turn_the_windows_cannot_follow_the_frame_warped_back_aligns_them():
    """The alignment's windows only shift: started right where a 60 degree turn takes them,
    few converge there; in frame 2 warped back by the motion (:func:`aligned_through`) they
    align as under no motion at all.
    """
    frame1, frame2, motion = moved_pair(30.0, 60.0, seed=4)
    origins = pipeline_config().susan.detect(frame1).xy.astype(np.float64)
    truth = cv2.perspectiveTransform(origins.reshape(1, -1, 2), motion)[0]
    how = {"window": DEFAULT_RESCUE.retry_window, "levels": 3}
    direct = aligned_positions(frame1, frame2, origins, truth, **how)
    through = aligned_through(frame1, frame2, origins, motion, how)
    right_direct = (np.linalg.norm(direct - truth, axis=1) <= 1.0).sum()
    right_through = (np.linalg.norm(through - truth, axis=1) <= 1.0).sum()
    # measured: 0 and 650 of 741 within 1 px
    assert right_direct <= 0.2 * len(origins) and right_through >= 0.7 * len(origins)


@pytest.mark.parametrize(("translation", "degrees"), [(150.0, 90.0), (200.0, -30.0)])
def test_a_first_pair_beyond_the_searchs_reach_is_aligned_from_the_coarse_pass(
    translation, degrees
):
    """No prediction and a motion beyond the pyramid's reach (and the windows' turn): the
    search finds nothing to fit, the coarse pass finds the motion, and frame 1's features are
    placed where the camera took them.
    """
    frame1, frame2, motion = moved_pair(translation, degrees, seed=2)
    config = pipeline_config()
    smoothed1, smoothed2 = (config.susan.presmoothed(f) for f in (frame1, frame2))
    _, basis, _ = aligned_rescue(
        frame1, smoothed1, config.susan.detect(smoothed1, presmoothed=True), None, config
    )
    detected2 = config.susan.detect(smoothed2, presmoothed=True)
    _, _, alignment = aligned_rescue(frame2, smoothed2, detected2, basis, config)
    truth = cv2.perspectiveTransform(alignment.origins.reshape(1, -1, 2), motion)[0]
    right = np.linalg.norm(alignment.found - truth, axis=1) <= 1.0
    # measured: 437 found, 432 within 1 px (90 deg); 341, 329 (-30 deg)
    assert alignment.motion is not None and len(right) >= 300 and right.mean() >= 0.95


def test_with_a_deadline_the_alignment_works_in_blocks_with_the_same_positions(monkeypatch):
    """At 4096 x 2160 with 20 000 features and a 0.2 s budget the rescue ran 0.5-1.06 s: its
    Lucas-Kanade calls checked no deadline. They now check it every ALIGNMENT_BLOCK points.
    """
    import time

    from dac_ros import tracks
    from dac_ros.budget import OverBudget

    origins = _corners(FRAME, count=2000, margin=12)
    origins = np.concatenate([origins + offset for offset in np.arange(6)[:, None] * 0.25])
    moved = _frame(2.5, -1.25)
    whole = aligned_positions(FRAME, moved, origins, origins + [2.5, -1.25])
    checks = []
    real_check = tracks.check
    monkeypatch.setattr(tracks, "ALIGNMENT_BLOCK", 500)
    monkeypatch.setattr(
        tracks, "check", lambda deadline, stage: (checks.append(stage), real_check(deadline, stage))
    )
    later = time.perf_counter() + 3600.0
    blocks = aligned_positions(FRAME, moved, origins, origins + [2.5, -1.25], deadline=later)
    np.testing.assert_array_equal(blocks, whole)  # bit for bit, NaN where not found
    assert checks == ["track rescue"] * -(-len(origins) // 500)
    with pytest.raises(OverBudget) as passed:
        aligned_positions(FRAME, moved, origins, origins, deadline=time.perf_counter() - 1)
    assert passed.value.stage == "track rescue"


def test_only_shifts_tells_a_shift_from_a_turn_and_survives_a_points_horizon():
    """The rest of the search is aligned where the probe's motion puts it only where that
    motion turns a window by less than rescue.shift_corner_px at its corners.
    """
    from dac_ros.tracks import _only_shifts

    corner = DEFAULT_RESCUE.shift_corner_px

    points = np.array([[100.0, 100.0], [320.0, 240.0], [600.0, 400.0]])
    shift = np.array([[1.0, 0, 30], [0, 1, -12], [0, 0, 1]])
    turn = np.vstack([cv2.getRotationMatrix2D((320.0, 240.0), 10.0, 1.0), [0, 0, 1]])
    half_a_degree = np.vstack([cv2.getRotationMatrix2D((320.0, 240.0), 0.5, 1.0), [0, 0, 1]])
    horizon = np.array([[1.0, 0, 0], [0, 1, 0], [-0.01, 0, 1.0]])  # w = 0 at x = 100
    assert _only_shifts(shift, points, 21, corner).all()
    assert _only_shifts(half_a_degree, points, 21, corner).all()
    assert not _only_shifts(turn, points, 21, corner).any()
    assert _only_shifts(horizon, points, 21, corner).tolist() == [False, False, False]
    # a 21 px window turned by t rad moves its corners by about 10.5 * sqrt(2) * t px
    degrees = np.rad2deg(corner / (10.5 * np.sqrt(2)))
    just_inside = np.vstack([cv2.getRotationMatrix2D((0.0, 0.0), 0.95 * degrees, 1.0), [0, 0, 1]])
    assert _only_shifts(just_inside, points, 21, corner).all()
