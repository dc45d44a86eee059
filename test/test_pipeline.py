"""Frame-to-frame pipeline on a real image seen by a moving camera, resets, settings."""

from dataclasses import replace

import cv2
import numpy as np
import pytest

from dac_ros import pipeline as pipeline_module
from dac_ros import susan
from dac_ros.config import SETTINGS, load_yaml_settings, pipeline_config
from dac_ros.pipeline import FrameMatcher
from dac_ros.testing import astronaut_sequence
from dac_ros.tracks import DEFAULT_RESCUE


def ns(seconds: float) -> int:
    return round(seconds * 1e9)


@pytest.fixture(scope="module")
def sequence():
    return astronaut_sequence(5, seed=1)


def test_consecutive_frames_match_with_known_motion(sequence):
    matcher = FrameMatcher()
    assert matcher.process(sequence.frames[0], ns(0.0)) is None
    covered_occluded = []
    for t in range(1, len(sequence.frames)):
        result = matcher.process(sequence.frames[t], ns(t / 30))
        m = result.matches
        correct = sequence.correct(t - 1, result.keypoints1[m[:, 0]], result.keypoints2[m[:, 1]])
        # Measured on this sequence: precision 0.984-0.991, 665-942 correct of 1000 features.
        assert correct.mean() >= 0.95, (t, correct.mean())
        assert correct.sum() >= 500
        assert (result.sequence1, result.sequence2) == (t - 1, t)
        assert result.stamp1_ns == ns((t - 1) / 30) and not result.reset_before
        # background features that the moving patch covers in the next frame must come out
        # occluded; those within half the alignment's window of the patch's outline are left
        # out: the window sees the outline, which moves with the patch, so the alignment
        # carries them with it (as KLT would), while the truth (a point outside the box moves
        # with the background) counts them as covered
        _, visible = sequence.expected(t - 1, result.keypoints1)
        x0, y0, x1, y1 = sequence.boxes[t - 1]
        x, y = result.keypoints1[:, 0], result.keypoints1[:, 1]
        band = max(DEFAULT_RESCUE.window, DEFAULT_RESCUE.retry_window) // 2
        outline = (x >= x0 - band) & (x < x1 + band) & (y >= y0 - band) & (y < y1 + band)
        covered_occluded += result.dac.occluded1[~visible & ~outline].tolist()
    assert len(covered_occluded) >= 20 and np.mean(covered_occluded) >= 0.8


def test_previous_frame_work_is_reused(sequence, monkeypatch):
    calls = []
    real_detect = susan.susan_features
    monkeypatch.setattr(
        susan,
        "susan_features",
        lambda gray, **kw: calls.append(gray.shape) or real_detect(gray, **kw),
    )
    matcher = FrameMatcher()
    for t, frame in enumerate(sequence.frames):
        matcher.process(frame, ns(t / 30))
    # each frame once at full size; every pair, the first included, has the motion of the
    # track rescue's alignment as its prior, so no coarse pass detects at half size
    assert calls.count((480, 640)) == len(sequence.frames)
    assert calls.count((240, 320)) == 0


def test_resets_on_size_change_time_backwards_jump_and_request(sequence):
    matcher = FrameMatcher(pipeline_config({"pipeline.max_time_gap": 5.0}))
    frame = sequence.frames[0]
    matcher.process(frame, ns(10.0))
    assert matcher.process(frame[:, :600], ns(10.1)) is None
    assert "frame size changed from 640x480 to 600x480" in matcher.last_reset_reason
    matcher.process(frame[:, :600], ns(10.2))  # pairs again
    assert matcher.process(frame[:, :600], ns(9.0)) is None
    assert "time went backwards by 1.200 s" in matcher.last_reset_reason
    assert matcher.process(frame[:, :600], ns(20.0)) is None
    assert "time jumped forward by 11.000 s" in matcher.last_reset_reason
    result = matcher.process(frame[:, :600], ns(20.1))
    assert result.reset_before
    assert not matcher.process(frame[:, :600], ns(20.2)).reset_before
    matcher.reset()
    assert not matcher.has_previous and matcher.process(frame, ns(20.3)) is None


def test_automatic_time_gap_follows_the_frame_rate(sequence):
    small = [f[::4, ::4].copy() for f in sequence.frames]  # 160x120: fast
    slow = FrameMatcher()  # max_time_gap 0: automatic
    assert slow.process(small[0], ns(0.0)) is None
    results = [slow.process(small[k % 5], ns(5.0024 * k)) for k in range(1, 6)]
    assert all(r is not None for r in results)  # a 0.2 Hz camera is not a time jump
    assert slow.time_gap_limit() == 10 * 5.0024
    fast = FrameMatcher()
    for k in range(5):
        fast.process(small[k], ns(k / 30))
    assert fast.time_gap_limit() == 1.0  # ten intervals would be 0.33 s; the floor is 1 s
    assert fast.process(small[0], ns(4 / 30 + 1.5)) is None
    assert "time jumped forward by 1.500 s (> 1 s)" in fast.last_reset_reason


def test_frame_id_change_resets_and_resets_in_a_row_are_counted(sequence):
    small = [f[::4, ::4].copy() for f in sequence.frames]
    matcher = FrameMatcher()
    matcher.process(small[0], ns(1.0), source="left")
    assert matcher.process(small[1], ns(1.1), source="right") is None
    assert matcher.last_reset_reason == "frame_id changed from 'left' to 'right'"
    assert matcher.resets_in_a_row == 1
    for k in range(2, 5):  # stamps going backwards on every frame: every one resets
        assert matcher.process(small[k], ns(1.0 - 0.1 * k), source="right") is None
    assert matcher.resets_in_a_row == 4
    assert matcher.process(small[0], ns(2.0), source="right") is not None
    assert matcher.resets_in_a_row == 0


def test_detection_settings_change_resets_but_matching_settings_do_not(sequence):
    matcher = FrameMatcher()
    matcher.process(sequence.frames[0], ns(0.0))
    assert matcher.set_config(pipeline_config({"dac.max_epochs": 3})) is False
    assert matcher.has_previous
    assert matcher.set_config(pipeline_config({"susan.brightness_threshold": 25.0})) is True
    assert not matcher.has_previous and matcher.last_reset_reason == "detection settings changed"
    matcher.process(sequence.frames[1], ns(0.1))
    assert matcher.set_config(pipeline_config({"detector": "good_features"})) is True
    assert matcher.last_reset_reason == "detection settings changed"


def test_bad_frames_raise_value_error():
    with pytest.raises(ValueError, match="frame must be"):
        FrameMatcher().process(np.zeros((4, 4, 3), np.uint8))


def test_blank_frames_give_empty_results():
    matcher = FrameMatcher()
    matcher.process(np.zeros((120, 160), np.uint8), ns(0.0))
    result = matcher.process(np.zeros((120, 160), np.uint8), ns(0.1))
    assert result.matches.shape == (0, 2) and result.keypoints1.shape == (0, 2)


@pytest.mark.parametrize(
    "values,match",
    [
        (
            {"susan.brightness_threshold": 0.0},
            r"susan.brightness_threshold=0.0 is outside \[1.0, 255.0\]",
        ),
        ({"susan.mode": "harris"}, "susan.mode='harris' is not one of"),
        ({"susan.nms_size": 6}, "nms_size must be 5 or 7"),
        ({"dac.max_epochs": 2.5}, "dac.max_epochs must be an integer"),
        ({"dac.alpha_initial": "fast"}, "dac.alpha_initial must be a number"),
        ({"attributes.names": ["colour"]}, "unknown attribute names"),
        ({"no.such": 1}, r"unknown setting 'no.such'"),
    ],
)
def test_invalid_settings_name_the_setting(values, match):
    with pytest.raises(ValueError, match=match):
        pipeline_config(values)


@pytest.mark.ros
def test_installed_yaml_holds_every_default(tmp_path):
    import sys
    from pathlib import Path

    from dac_ros.config import parameter_file_text

    path = Path(sys.prefix) / "share" / "dac_ros" / "config" / "dac.yaml"
    assert path.read_text() == parameter_file_text()  # generated from the table, not drifted
    source = Path(__file__).resolve().parents[1] / "config" / "dac.yaml"
    assert source.read_text() == parameter_file_text(), "regenerate: python -m dac_ros.config"
    flat = load_yaml_settings(path)
    for setting in SETTINGS:
        assert flat[setting.name] == setting.default, setting.name
    bad = tmp_path / "bad.yaml"
    bad.write_text("other_node:\n  ros__parameters: {}\n")
    with pytest.raises(ValueError, match="no 'dac_node: ros__parameters:' section"):
        load_yaml_settings(bad)
    with pytest.raises(ValueError, match="cannot read parameter file"):
        load_yaml_settings(tmp_path / "missing.yaml")


def test_package_face_exports_the_api_and_its_examples_run(sequence):
    import doctest

    import dac_ros
    from dac_ros import FrameMatcher as exported
    from dac_ros import dac, susan
    from dac_ros.pipeline import FrameMatcher as defined

    assert exported is defined and set(dac_ros.__all__) <= set(dir(dac_ros))
    for module in (dac_ros, dac, susan):
        result = doctest.testmod(module)
        assert result.attempted > 0 and result.failed == 0, module.__name__
    colour = cv2.cvtColor(sequence.frames[0], cv2.COLOR_GRAY2BGR)
    result = dac_ros.match_images(colour, sequence.frames[1])
    m = result.matches
    assert sequence.correct(0, result.keypoints1[m[:, 0]], result.keypoints2[m[:, 1]]).mean() >= 0.9
    with pytest.raises(ValueError, match="images differ in size: 640x480 and 320x480"):
        dac_ros.match_images(sequence.frames[0], sequence.frames[1][:, :320])


def test_library_defaults_are_the_pipelines_and_presets_are_the_papers():
    from dac_ros.attributes import PAPER_ATTRIBUTES, AttributeConfig
    from dac_ros.dac import DacConfig
    from dac_ros.susan import SusanConfig

    config = pipeline_config()
    assert config.susan == SusanConfig() and config.attributes == AttributeConfig()
    assert config.dac == replace(DacConfig(), spatial_columns=(0, 1))  # x, y come first
    assert AttributeConfig.paper().names == PAPER_ATTRIBUTES
    assert DacConfig.paper().alpha == (0.3, 0.03) and DacConfig.paper().delta is None
    assert SusanConfig.reference().presmooth == 0 and SusanConfig.reference().max_features is None
    # the paper's readings are not node parameters
    assert not {s.name for s in SETTINGS} & {
        "dac.schedule",
        "dac.time_unit",
        "dac.neighbourhood",
        "dac.update",
    }


@pytest.mark.ros
def test_stamps_are_carried_exactly_in_integer_nanoseconds(sequence):
    from builtin_interfaces.msg import Time
    from std_msgs.msg import Header

    from dac_ros.ros_messages import MessageMatcher, numpy_to_imgmsg

    frames = MessageMatcher(pipeline_config())
    stamps = [(1_765_000_000, 123_456_789), (1_765_000_000, 156_790_123)]  # float s lose ns here
    pairs = [
        frames.process(
            numpy_to_imgmsg(
                frame, "mono8", Header(stamp=Time(sec=sec, nanosec=nanosec), frame_id="cam")
            )
        )
        for frame, (sec, nanosec) in zip(sequence.frames, stamps)
    ]
    assert pairs[0] is None
    assert pairs[1].result.stamp1_ns == 1_765_000_000_123_456_789
    previous = pairs[1].correspondences.previous_stamp
    assert (previous.sec, previous.nanosec) == stamps[0]
    with pytest.raises(ValueError, match=r"stamp_ns must be integer nanoseconds, got 1\.5"):
        FrameMatcher().process(sequence.frames[0], 1.5)


def test_one_version_in_package_xml_and_the_package():
    import re
    from pathlib import Path

    import dac_ros

    package_xml = (Path(__file__).resolve().parents[1] / "package.xml").read_text()
    assert re.search(r"<version>([^<]+)</version>", package_xml).group(1) == dac_ros.__version__


def test_overlay_draws_scaled_arrows_and_a_legend_with_the_counts(sequence):
    from dac_ros.overlay import OVERLAY_MOTION_SCALE, draw_matches, draw_pair, pair_caption

    matcher = FrameMatcher()
    matcher.process(sequence.frames[0], ns(0.0))
    result = matcher.process(sequence.frames[1], ns(1 / 30))
    dac = result.dac
    caption = pair_caption(
        len(dac.matches),
        int(dac.occluded1.sum()),
        int(dac.occluded2.sum()),
        dac.epochs,
        dac.stop_reason,
        12.34,
        OVERLAY_MOTION_SCALE,
    )
    assert caption[0] == f"green: {len(dac.matches)} matches, arrows x3"
    assert caption[3] == f"DAC {dac.epochs} epochs ({dac.stop_reason}), 12.3 ms"
    canvas = draw_pair(sequence.frames[1], result)
    assert canvas.shape == (480, 640, 3)
    plain = draw_matches(
        sequence.frames[1],
        result.keypoints1,
        result.keypoints2,
        dac.matches,
        dac.occluded1,
        dac.occluded2,
    )
    legend = (slice(0, 60), slice(0, 200))
    assert canvas[legend].mean() < 0.6 * plain[legend].mean()  # the darkened legend box
    # one match drawn alone: the scaled arrow reaches 3x the motion back from the feature
    i, j = dac.matches[0]
    blank = np.zeros((480, 640), np.uint8)
    none1, none2 = np.zeros(len(result.keypoints1), bool), np.zeros(len(result.keypoints2), bool)
    one = draw_matches(
        blank, result.keypoints1, result.keypoints2, dac.matches[:1], none1, none2, motion_scale=3.0
    )
    tail = result.keypoints2[j] - 3.0 * (result.keypoints2[j] - result.keypoints1[i])
    x, y = (round(v) for v in tail)
    assert one[max(y - 1, 0) : y + 2, max(x - 1, 0) : x + 2].any()


def test_frames_replayed_without_description_leave_the_state_of_a_full_run():
    """describe=False books a frame (resets, intervals, sequence) without detecting: pairs
    after a replayed stretch equal a full run's, a reset inside the stretch included.
    """
    seq = astronaut_sequence(8, seed=4)
    stamps = [k * 100_000_000 + (5_000_000_000 if k >= 3 else 0) for k in range(8)]  # a jump
    # settings under which a pair depends on its two frames only (no stream prior, no rescue)
    pairwise = pipeline_config({"prior.mode": "coarse", **RESCUES["off"]})
    assert not pipeline_module.depends_on_history(pairwise)
    assert pipeline_module.depends_on_history(pipeline_config())
    full, replayed = FrameMatcher(pairwise), FrameMatcher(pairwise)
    expected = [full.process(f, s, sequence=k) for k, (f, s) in enumerate(zip(seq.frames, stamps))]
    got = [
        replayed.process(f, s, sequence=k, describe=k >= 4)
        for k, (f, s) in enumerate(zip(seq.frames, stamps))
    ]
    assert expected[3] is None and expected[4].reset_before
    assert got[:5] == [None] * 5  # frame 4 is described; its pair needs frame 3's features
    for a, b in zip(expected[5:], got[5:]):
        assert (a.sequence1, a.sequence2, a.reset_before) == (
            b.sequence1,
            b.sequence2,
            b.reset_before,
        )
        np.testing.assert_array_equal(a.matches, b.matches)


def test_automatic_threshold_is_the_median_of_recent_frames_and_restarts_at_a_reset():
    """One dark frame does not move t; a lasting halving of the contrast is followed from the
    third frame on; a reset forgets the frames before it.
    """
    seq = astronaut_sequence(12, seed=2)

    def gain(frame, factor):
        return (frame.astype(np.float64) * factor).round().astype(np.uint8)

    frames = [
        gain(f, 0.4) if k == 3 else gain(f, 0.5) if k >= 6 else f for k, f in enumerate(seq.frames)
    ]
    # (fill_steps 0: the t of the window, not lowered for frames short of corners)
    config = pipeline_config({"susan.auto_threshold": 3.0, "susan.fill_steps": 0})
    raw = [config.susan.threshold_for(f) for f in frames]
    matcher = FrameMatcher(config)
    pairs = {}
    for k, frame in enumerate(frames):
        if k == 10:
            matcher.reset("test")
        pairs[k] = matcher.process(frame, ns(k / 30))
    assert pairs[0] is None and pairs[10] is None
    used = {k: pairs[k].thresholds for k in (*range(1, 10), 11)}
    for k in range(1, 10):
        assert used[k][1] == pytest.approx(np.median(raw[max(0, k - 4) : k + 1]))
        assert used[k][0] == pytest.approx(used[k - 1][1] if k > 1 else raw[0])
    assert raw[3] < 0.5 * raw[2] and used[3][1] > 0.9 * min(raw[:3])  # the dark frame: ignored
    assert used[7][1] < 0.6 * raw[5]  # the lasting change: followed by frame 7
    assert used[11] == pytest.approx((raw[10], np.median(raw[10:12])))  # after the reset
    fixed = FrameMatcher(
        pipeline_config({"susan.brightness_threshold": 12.0, "susan.auto_threshold": 0.0})
    )
    fixed.process(frames[0], 0)
    assert fixed.process(frames[1], ns(1 / 30)).thresholds == (12.0, 12.0)


def test_a_stalled_pair_keeps_its_states_for_later_epochs_and_leaves_few_unconfirmed():
    """What ``converged: false`` with ``stop_reason == "stalled"`` means on real frames: more
    epochs change no state and no match; the features in no match and not occluded are few,
    and most of them claim a feature that is confirmed with another one.
    """
    seq = astronaut_sequence(2, seed=3)
    config = pipeline_config({"prior.mode": "cold"})  # a prior ends DAC by an epoch limit
    stalled = match_two(seq.frames, config)
    assert stalled.dac.stop_reason == "stalled" and not stalled.dac.converged
    longer = match_two(
        seq.frames, replace(config, dac=replace(config.dac, max_epochs=25, stop_when_stalled=False))
    )
    assert longer.dac.stop_reason == "max_epochs" and longer.dac.epochs == 25
    np.testing.assert_array_equal(longer.dac.state1, stalled.dac.state1)
    np.testing.assert_array_equal(longer.dac.state2, stalled.dac.state2)
    np.testing.assert_array_equal(longer.matches, stalled.matches)
    state1, state2 = stalled.dac.state1, stalled.dac.state2
    live = np.concatenate([np.flatnonzero(state1 >= 0), np.flatnonzero(state2 >= 0)])
    lost = []  # per unconfirmed feature: is its winner confirmed with another feature?
    for mine, theirs in ((state1, state2), (state2, state1)):
        for i in np.flatnonzero(mine >= 0):
            winner = mine[i]
            if theirs[winner] != i:
                lost.append(theirs[winner] >= 0 and mine[theirs[winner]] == winner)
    # measured: 67 of 1907 (3.5 %), 90 % of them claiming a confirmed feature (at the delta
    # floor of the runs with a prior, prior.cold_delta_final 0: 10 of 1822, all of them)
    assert 0 < len(lost) <= 0.04 * len(live)
    assert np.mean(lost) >= 0.85


def match_two(frames, config):
    matcher = FrameMatcher(config)
    matcher.process(frames[0], 0)
    return matcher.process(frames[1], 33_000_000)


def test_track_ids_are_inherited_on_every_match_unique_and_fresh_after_a_reset():
    from dac_ros.pipeline import TRACK_ID_STRIDE

    seq = astronaut_sequence(7, seed=6)
    matcher = FrameMatcher()
    results = []
    for k, frame in enumerate(seq.frames):
        if k == 4:
            matcher.reset("test")
        results.append(matcher.process(frame, ns(k / 30)))
    assert results[0] is None and results[4] is None
    pairs = [r for r in results if r is not None]
    seen = set()
    for k, r in enumerate(results):
        if r is None:
            continue
        assert r.track_ids1.dtype == np.uint64 and len(r.track_ids2) == len(r.keypoints2)
        i, j = r.matches[:, 0], r.matches[:, 1]
        np.testing.assert_array_equal(r.track_ids2[j], r.track_ids1[i])
        fresh = np.setdiff1d(np.arange(len(r.keypoints2)), j)
        np.testing.assert_array_equal(
            r.track_ids2[fresh], k * TRACK_ID_STRIDE + fresh.astype(np.uint64) + 1
        )
        assert len(np.unique(r.track_ids2)) == len(r.track_ids2)
        assert np.all(r.track_lengths2[fresh] == 1)
        if k - 1 >= 0 and results[k - 1] is not None:
            previous = results[k - 1]
            np.testing.assert_array_equal(r.track_ids1, previous.track_ids2)
            np.testing.assert_array_equal(r.track_lengths2[j], previous.track_lengths2[i] + 1)
        else:  # the first frame after the start or a reset: every track starts there
            np.testing.assert_array_equal(
                r.track_ids1,
                (k - 1) * TRACK_ID_STRIDE + np.arange(1, len(r.keypoints1) + 1, dtype=np.uint64),
            )
            assert np.all(r.track_lengths2[j] == 2)
        started = set(r.track_ids2[fresh].tolist())
        assert not started & seen  # never reused
        seen |= started | set(r.track_ids1.tolist())
    assert max(p.track_lengths2.max() for p in pairs[:3]) == 4  # frames 0-3, no reset
    assert results[5].reset_before
    assert not set(results[5].track_ids1.tolist()) & set(results[3].track_ids2.tolist())


#: The track rescue by alignment, on and off, with the detector without its fill
#: (``susan.fill_steps`` 0), so that the detections alone find fewer of the tracks.
RESCUES = {
    "off": {"pipeline.rescue_alignment": False},
    "alignment": {"pipeline.rescue_alignment": True},
}
for _settings in RESCUES.values():
    _settings["susan.fill_steps"] = 0


def _track_continuation(settings: dict, frames: int = 6, seed: int = 8):
    """(share of the tracks seen in frames t-2 and t-1 that go on in frame t, correct links,
    link precision) over an astronaut sequence, checking the track-id contract on the way.
    """
    seq = astronaut_sequence(frames, seed=seed)
    matcher = FrameMatcher(pipeline_config(settings))
    assert matcher.config.prior.mode == "stream"
    links = right = established = kept = 0
    previous = None
    for t, frame in enumerate(seq.frames):
        r = matcher.process(frame, ns(t / 30))
        if r is None:
            continue
        assert len(r.keypoints2) <= matcher.config.susan.max_features
        ok = seq.correct(t - 1, r.keypoints1[r.matches[:, 0]], r.keypoints2[r.matches[:, 1]])
        links += len(ok)
        right += int(ok.sum())
        if previous is not None:
            tracked = np.flatnonzero(previous.track_lengths2 >= 2)
            established += len(tracked)
            kept += int(np.isin(tracked, r.matches[:, 0]).sum())
            np.testing.assert_array_equal(r.track_ids1, previous.track_ids2)
        previous = r
    return kept / established, right, right / links


def test_rescue_keeps_more_tracks_alive_with_correct_links():
    """The track rescue's alignment makes more tracks continue from frame to frame at the
    same link precision.
    """
    got = {name: _track_continuation(settings) for name, settings in RESCUES.items()}
    (off, off_right, off_precision) = got["off"]
    # Measured: 0.795 of the tracks continue per frame without the rescue, 0.981 with it;
    # 2334 and 4347 correct links; precision 0.975 and 0.980.
    assert got["alignment"][0] >= off + 0.15, got
    assert got["alignment"][1] >= 1.6 * off_right, got
    assert got["alignment"][2] >= off_precision - 0.01, got


def test_the_defaults_rescue_by_alignment():
    assert pipeline_config().rescue_alignment


def test_track_trails_follow_the_ids_and_restart_after_a_reset():
    from dac_ros.overlay import TrackTrails, draw_pair

    seq = astronaut_sequence(6, seed=6)
    matcher, trails = FrameMatcher(), TrackTrails(length=4)
    history: dict[int, list] = {}
    for t, frame in enumerate(seq.frames[:5]):
        result = matcher.process(frame, ns(t / 30))
        if result is None:
            continue
        if t == 1:
            for track, point in zip(result.track_ids1.tolist(), result.keypoints1):
                history[track] = [tuple(point)]
        history = {
            track: history.get(track, [])[-3:] + [tuple(point)]
            for track, point in zip(result.track_ids2.tolist(), result.keypoints2)
        }
        trails.update(result)
    assert sorted(history) == trails.ids.tolist()
    for track, trail in zip(trails.ids.tolist(), trails.points):
        drawn = trail[~np.isnan(trail[:, 0])]
        np.testing.assert_allclose(drawn, np.array(history[track]), atol=1e-4)
    assert max(len(h) for h in history.values()) == 4  # tracks seen in all of frames 1-4
    assert draw_pair(seq.frames[4], result, trails).shape == (480, 640, 3)
    blank = np.zeros((480, 640, 3), np.uint8)
    trails.draw(blank)
    for trail in trails.points[(~np.isnan(trails.points[:, :, 0])).sum(axis=1) == 4]:
        x, y = np.rint(trail[0]).astype(int)
        assert blank[y, x].any()  # each full trail is drawn from its oldest position
    matcher.reset("test")
    matcher.process(seq.frames[0], ns(10.0))
    after = matcher.process(seq.frames[1], ns(10.0 + 1 / 30))
    trails.update(after)
    assert np.all(np.isnan(trails.points[:, :-2]))  # at most two positions after the reset


@pytest.mark.parametrize(
    "height, width", [(480, 640), pytest.param(1080, 1920, marks=pytest.mark.slow)]
)
def test_every_feature_budget_from_50_to_2000_matches(sequence, height, width):
    """Issue 21: max_features 200-700 crashed on 640x480 (and 200-300 on 1920x1080) when the
    features left the gate narrow. Every budget in steps of 50 (640x480) or 150 (1920x1080),
    over a pair of the moving sequence (scaled up for the larger frames).
    """
    frames = [cv2.resize(f, (width, height)) for f in sequence.frames[:2]]
    scale = width / 640.0
    for budget in range(50, 2001, 50 if width == 640 else 150):
        matcher = FrameMatcher(pipeline_config({"susan.max_features": budget}))
        matcher.process(frames[0], ns(0.0))
        result = matcher.process(frames[1], ns(1 / 30))
        assert len(result.keypoints1) <= budget and len(result.keypoints2) <= budget
        m = result.matches
        correct = sequence.correct(
            0, result.keypoints1[m[:, 0]] / scale, result.keypoints2[m[:, 1]] / scale
        )
        assert len(m) >= 0.3 * min(budget, len(result.keypoints1)), (budget, len(m))
        assert correct.mean() >= 0.85, (budget, correct.mean())


def test_a_frame_over_budget_before_dac_is_skipped_and_the_next_matches_the_previous():
    import time

    from dac_ros.budget import OverBudget

    seq = astronaut_sequence(4, seed=9)
    matcher, reference = FrameMatcher(), FrameMatcher()
    assert matcher.process(seq.frames[0], 0) is None
    with pytest.raises(OverBudget, match="over the time budget in pre-smoothing"):
        matcher.process(seq.frames[1], 33_000_000, deadline=time.perf_counter() - 1.0)
    result = matcher.process(seq.frames[2], 66_000_000)
    assert result is not None and (result.sequence1, result.sequence2) == (0, 2)
    reference.process(seq.frames[0], 0)
    expected = reference.process(seq.frames[2], 66_000_000)
    assert np.array_equal(result.matches, expected.matches)
    assert not result.reset_before and matcher.resets_in_a_row == 0


def test_skipped_frames_are_booked_so_a_slow_consumer_sees_no_time_jump():
    seq = astronaut_sequence(2, seed=9)
    period = 33_333_333
    booked, unbooked = FrameMatcher(), FrameMatcher()
    for matcher in (booked, unbooked):
        for k in range(3):
            matcher.process(seq.frames[k % 2], k * period)
    for k in range(3, 90):  # 3 s of frames a slow node dropped
        booked.skip(k * period)
    assert booked.process(seq.frames[0], 90 * period) is not None
    assert booked.last_reset_reason is None and booked.time_gap_limit() == 1.0
    assert unbooked.process(seq.frames[0], 90 * period) is None
    assert unbooked.last_reset_reason.startswith("time jumped forward by 2.9")


def test_match_images_names_the_closest_setting_for_a_typo():
    from dac_ros import match_images

    image = np.zeros((40, 40), np.uint8)
    with pytest.raises(
        ValueError,
        match=r"unknown setting 'susan.max_feature' \(did you mean "
        r"'susan.max_features'\?\)",
    ):
        match_images(image, image, {"susan.max_feature": 300})


def _pair_figures(pair):
    if pair is None:
        return None
    return (
        pair.keypoints1.tobytes(),
        pair.keypoints2.tobytes(),
        pair.matches.tobytes(),
        pair.thresholds,
        pair.track_ids2.tobytes(),
        pair.prior,
        pair.reset_before,
    )


def test_detection_ahead_on_a_second_thread_gives_the_results_of_one_thread():
    """Frames detected on a worker thread while the pair before is matched (as the node and
    dac_bag do with threads >= 2) give the pairs of a plain run, through changes of contrast
    (the threshold window), a reset and a change of detection settings; the detections
    that no longer fit are redone, the others used.
    """
    from concurrent.futures import ThreadPoolExecutor

    seq = astronaut_sequence(10, seed=3)
    frames = [
        (f.astype(np.float64) * (0.5 if k >= 4 else 1.0)).round().astype(np.uint8)
        for k, f in enumerate(seq.frames)
    ]
    config = pipeline_config({"susan.auto_threshold": 3.0, "susan.max_features": 400})
    changed = pipeline_config({"susan.auto_threshold": 3.0, "susan.max_features": 300})

    def run(ahead: bool):
        matcher = FrameMatcher(config)
        pairs = []
        with ThreadPoolExecutor(1) as pool:
            future = pool.submit(matcher.detect_ahead, frames[0], stamp_ns=0) if ahead else None
            for k, frame in enumerate(frames):
                detection = future.result() if ahead else None
                if ahead and k + 1 < len(frames):
                    future = pool.submit(
                        matcher.detect_ahead,
                        frames[k + 1],
                        after=detection,
                        stamp_ns=ns((k + 1) / 30),
                    )
                if k == 6:
                    matcher.reset("test")
                if k == 8:
                    matcher.set_config(changed)
                pairs.append(matcher.process(frame, ns(k / 30), detection=detection))
        return matcher, pairs

    plain_matcher, plain = run(ahead=False)
    matcher, ahead = run(ahead=True)
    assert [_pair_figures(p) for p in ahead] == [_pair_figures(p) for p in plain]
    assert sum(p is not None for p in plain) == 7  # frames 0, 6 and 8 start again
    assert plain_matcher.detections_used == plain_matcher.detections_redone == 0
    # redone: frame 6 (the reset emptied the threshold window), frame 8 (other settings) and
    # frame 9 if its detection, started before the change, read the old settings
    assert matcher.detections_redone in (2, 3)
    assert matcher.detections_used == len(frames) - matcher.detections_redone
    # the track rescue's alignment done ahead too, from the frame before's basis: frames 0-5
    # always (later ones as the reset and the new settings let them)
    assert plain_matcher.rescues_used == 0 and matcher.rescues_used >= 6
    assert all(
        p.timings_ms["detect_ahead"] > 0
        for p in ahead
        if p is not None and p.sequence2 not in (6, 8, 9)
    )
    with pytest.raises(ValueError, match="another frame"):
        matcher.process(frames[0].copy(), detection=matcher.detect_ahead(frames[0]))


@pytest.mark.child
def test_the_detection_process_gives_this_process_detection_and_says_when_it_fails():
    import os
    import signal

    from dac_ros.budget import OverBudget
    from dac_ros.detection_worker import DetectionWorker
    from dac_ros.pipeline import detect_frame

    frames = astronaut_sequence(2, seed=5).frames
    config = pipeline_config({"susan.max_features": 500})
    worker = DetectionWorker()
    try:
        for window in (None, [7.5], [3.0, 4.0, 30.0, 5.0, 6.0]):
            here = detect_frame(frames[1], config, window)
            there = worker.detect(frames[1], config, window)
            assert there.gray is frames[1] and there.threshold == here.threshold
            for name in ("xy", "response", "usan_area", "centroid_offset"):
                np.testing.assert_array_equal(
                    getattr(there.features, name), getattr(here.features, name)
                )
            np.testing.assert_array_equal(there.smoothed, here.smoothed)
            np.testing.assert_array_equal(there.coarse, here.coarse)
        with pytest.raises(OverBudget):
            worker.detect(frames[0], config, None, budget=-1.0)
        matcher = FrameMatcher(config)
        first = matcher.detect_ahead(frames[0], worker=worker, stamp_ns=0)
        second = matcher.detect_ahead(frames[1], after=first, worker=worker, stamp_ns=ns(1 / 30))
        matcher.process(frames[0], 0, detection=first)
        pair = matcher.process(frames[1], ns(1 / 30), detection=second)
        assert matcher.detections_used == 2 and len(pair.matches) > 100
        assert matcher.rescues_used == 2  # the alignment done in the worker process too
        from dac_ros.attributes import attributes_seen_from, compute_attributes
        from dac_ros.frames import frame_attributes

        np.testing.assert_array_equal(
            second.attributes, compute_attributes(frames[1], second.rescued, config.attributes)
        )
        raw, aligned = frame_attributes(frames[1], second.rescued, second.alignment, config)
        np.testing.assert_array_equal(second.attributes, raw)
        np.testing.assert_array_equal(second.aligned_attributes, aligned)
        # seen from the homography, but for the occluder's placements, which keep their own
        # motion (coherent off the homography: parallax.coherent_seen_from_first)
        homography = second.alignment.motion.homography
        seen = attributes_seen_from(
            frames[1], second.rescued, second.attributes, homography, config.attributes
        )
        differs = np.any(aligned != seen, axis=1)
        assert 0 < differs.sum() <= 0.1 * len(differs)
        np.testing.assert_array_equal(aligned[:, 2:], seen[:, 2:])  # only x and y
        plain = FrameMatcher(config)
        plain.process(frames[0], 0)
        assert _pair_figures(plain.process(frames[1], ns(1 / 30))) == _pair_figures(pair)
        os.kill(worker._process.pid, signal.SIGKILL)
        worker._process.join(10)
        with pytest.raises(RuntimeError, match="detection process is gone"):
            worker.detect(frames[0], config, None)
    finally:
        worker.close()


def test_a_rescue_done_ahead_with_other_settings_is_done_again():
    """Settings that change no detection (no reset) but the rescue or the attributes: the
    rescue done ahead with the old ones is not used, and the pair equals a plain run's.
    """
    frames = astronaut_sequence(3, seed=5).frames
    config = pipeline_config({"susan.max_features": 400})
    changed = pipeline_config({"susan.max_features": 400, "prior.fit_threshold": 2.0})
    matcher, plain = FrameMatcher(config), FrameMatcher(changed)
    for k in range(2):
        plain.process(frames[k], ns(k / 30))
        matcher.process(frames[k], ns(k / 30))
    ahead = matcher.detect_ahead(frames[2], stamp_ns=ns(2 / 30))
    assert ahead.rescued is not None and ahead.config == config
    matcher.set_config(changed)  # not structural: no reset
    used = matcher.rescues_used
    pair = matcher.process(frames[2], ns(2 / 30), detection=ahead)
    assert matcher.rescues_used == used and matcher.detections_used >= 1
    assert _pair_figures(pair) == _pair_figures(plain.process(frames[2], ns(2 / 30)))
