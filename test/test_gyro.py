"""Gyro-aided prediction: integration against exact rotations, the buffer's faults, the
camera-IMU rotation, distortion, and the pipeline's use (and rejection) of a gyro prior.
"""

import cv2
import numpy as np
import pytest
from skimage import data

from dac_ros import gyro
from dac_ros.camera import CameraModel
from dac_ros.config import pipeline_config
from dac_ros.gyro import GyroBuffer, GyroConfig, rotation_from_rates, rotation_homography
from dac_ros.pipeline import FrameMatcher
from dac_ros.synthetic_sequence import camera_rotation, make_rotation_sequence

SIZE = (640, 480)


@pytest.fixture(scope="module")
def camera():
    """A camera turning at up to 10 degrees per frame over a real picture, exact gyro."""
    source = cv2.resize(data.astronaut()[..., 1], (1024, 768))
    return make_rotation_sequence(
        source, 12, gyro_noise=0.0, gyro_bias=(0, 0, 0), noise=0, roll_deg=6.0
    )


def stamps_of(camera):
    return [round(t * 1e9) for t in camera.frame_times]


def filled(camera, config=None, rates=None):
    buffer = GyroBuffer(config)
    for t, rate in zip(camera.gyro_times, camera.gyro_rates if rates is None else rates):
        assert buffer.add(round(t * 1e9), rate) is None
    return buffer


def true_motion(camera, t):
    sequence = camera.sequence
    return sequence.homographies[t + 1] @ np.linalg.inv(sequence.homographies[t])


GRID = np.stack(np.meshgrid(np.linspace(20, 620, 7), np.linspace(20, 460, 5)), -1).reshape(-1, 2)


def moved(homography, points=GRID):
    return cv2.perspectiveTransform(points[None].astype(np.float64), homography)[0]


def test_integrated_rotation_predicts_the_exact_image_motion(camera):
    buffer = filled(camera)
    model = CameraModel(camera.k, np.zeros(0), "plumb_bob")
    stamps = stamps_of(camera)
    largest = 0.0
    for t in range(len(stamps) - 1):
        estimate, why = buffer.rotation_between(stamps[t], stamps[t + 1])
        assert estimate is not None, why
        assert estimate.samples >= 20  # 200 Hz over 0.1 s
        predicted, residual = rotation_homography(model, estimate.rotation, SIZE)
        assert residual == 0.0
        truth = moved(true_motion(camera, t))
        largest = max(largest, np.abs(truth - GRID).max())
        np.testing.assert_allclose(moved(predicted), truth, atol=0.05)
    assert largest > 80  # the motion is large: up to 10 degrees a frame


def test_constant_rate_integrates_to_the_exact_rotation():
    times = np.linspace(0, 1, 11)
    rates = np.tile([0.0, 0.3, 0.0], (11, 1))  # 0.3 rad/s about y
    rotation = rotation_from_rates(times, rates, 0.25, 0.75)
    expected = camera_rotation(np.degrees(0.15), 0.0)
    np.testing.assert_allclose(rotation, expected, atol=1e-12)


def test_the_imu_axes_are_turned_into_the_cameras(camera):
    # An IMU with x forward, y left, z up: camera axes x right, y down, z forward.
    r_ci = np.array([[0, -1, 0], [0, 0, -1], [1, 0, 0]], float)  # camera <- IMU
    quaternion = cv2.Rodrigues(r_ci)[0].ravel()
    angle = np.linalg.norm(quaternion)
    xyz = quaternion / angle * np.sin(angle / 2)
    config = GyroConfig(camera_from_imu=(*xyz, np.cos(angle / 2)))
    np.testing.assert_allclose(config.rotation, r_ci, atol=1e-12)
    imu_rates = camera.gyro_rates @ r_ci  # w_imu = R_ci^T w_camera, row-wise
    in_camera = filled(camera)
    in_imu = filled(camera, config, imu_rates)
    stamps = stamps_of(camera)
    a, _ = in_camera.rotation_between(stamps[3], stamps[4])
    b, _ = in_imu.rotation_between(stamps[3], stamps[4])
    np.testing.assert_allclose(b.rotation, a.rotation, atol=1e-12)


def test_time_offset_shifts_the_imu_clock(camera):
    late = GyroBuffer(GyroConfig(time_offset=0.5))
    for t, rate in zip(camera.gyro_times, camera.gyro_rates):
        late.add(round((t - 0.5) * 1e9), rate)  # the IMU's clock runs 0.5 s behind
    stamps = stamps_of(camera)
    a, _ = filled(camera).rotation_between(stamps[2], stamps[3])
    b, _ = late.rotation_between(stamps[2], stamps[3])
    np.testing.assert_allclose(b.rotation, a.rotation, atol=1e-9)


def test_faults_give_no_rotation_and_say_why(camera):
    stamps = stamps_of(camera)
    buffer = GyroBuffer()
    assert buffer.rotation_between(stamps[1], stamps[2]) == (
        None,
        "no IMU sample at or before the previous frame",
    )
    for t, rate in zip(camera.gyro_times, camera.gyro_rates):
        if t < camera.frame_times[5]:
            buffer.add(round(t * 1e9), rate)
    estimate, why = buffer.rotation_between(stamps[4], stamps[5])
    assert estimate is None and why == "no IMU sample yet at or after the frame"
    assert "not after the previous one" in buffer.add(int(camera.frame_times[1] * 1e9), (0, 0, 0))
    assert "not 3 finite numbers" in buffer.add(
        int(camera.frame_times[6] * 1e9), (0, float("nan"), 0)
    )
    assert "is beyond 200 rad/s" in buffer.add(int(camera.frame_times[6] * 1e9), (0, 1e308, 0))
    assert "from the camera's clock" in buffer.add(
        int(camera.frame_times[6] * 1e9) + 31 * 10**9, (0, 0, 0), camera_clock_ns=stamps[4]
    )
    gap = GyroBuffer()
    for t, rate in zip(camera.gyro_times, camera.gyro_rates):
        if not camera.frame_times[2] + 0.02 < t < camera.frame_times[2] + 0.09:
            gap.add(round(t * 1e9), rate)
    estimate, why = gap.rotation_between(stamps[2], stamps[3])
    assert estimate is None and why.startswith("a gap of 7") and "imu.max_gap 50 ms" in why
    ok, _ = gap.rotation_between(stamps[3], stamps[4])
    assert ok is not None  # the next interval is whole again


def test_a_clock_jump_back_restarts_the_buffer_and_a_non_finite_rotation_is_none(
    camera, monkeypatch
):
    stamps = stamps_of(camera)
    buffer = GyroBuffer()
    assert buffer.add(stamps[0] + 10**18, (0, 0, 0)) is None  # 31 years ahead, no frame yet
    whole = filled(camera)
    for t, rate in zip(camera.gyro_times, camera.gyro_rates):
        assert buffer.add(round(t * 1e9), rate) is None
    assert buffer.jumps == 1 and len(buffer) == len(whole)
    a, _ = buffer.rotation_between(stamps[2], stamps[3])
    b, _ = whole.rotation_between(stamps[2], stamps[3])
    np.testing.assert_allclose(a.rotation, b.rotation, atol=1e-12)
    # whatever overflows in the integration, the pair falls back to no gyro
    monkeypatch.setattr(gyro, "rotation_from_rates", lambda *args: np.full((3, 3), np.inf))
    estimate, why = buffer.rotation_between(stamps[2], stamps[3])
    assert estimate is None and why == "the rotation integrated from the IMU samples is not finite"


def test_bad_configs_are_refused():
    with pytest.raises(ValueError, match="unit quaternion"):
        GyroConfig(camera_from_imu=(0, 0, 0, 2))
    with pytest.raises(ValueError, match="time_offset"):
        GyroConfig(time_offset=5.0)


def test_with_distortion_the_homography_follows_undistort_rotate_distort():
    k = np.array([[500.0, 0, 319.5], [0, 500, 239.5], [0, 0, 1]])
    d = np.array([-0.05, 0.01, 0.0, 0.0, 0.0])
    model = CameraModel(k, d, "plumb_bob")
    rotation = camera_rotation(3.0, 1.0, 0.5)
    homography, residual = rotation_homography(model, rotation, SIZE)
    rays = np.column_stack([model.normalise(GRID), np.ones(len(GRID))]) @ rotation
    truth = cv2.projectPoints(rays, np.zeros(3), np.zeros(3), k, d)[0].reshape(-1, 2)
    error = np.linalg.norm(moved(homography) - truth, axis=1)
    assert residual < 1.5 and error.max() < 1.5
    exact = k @ rotation.T @ np.linalg.inv(k)
    assert np.abs(moved(exact) - truth).max() > error.max()  # the distortion mattered


#: The gyro prior as the pair's prior: without the track rescue's alignment, whose motion
#: (seeded by the gyro's prediction) comes first otherwise; with the detector without its
#: fill (``susan.fill_steps`` 0), so each pair has fewer matches and the gyro's share shows.
WITHOUT_ALIGNMENT = {
    "pipeline.rescue_alignment": False,
    "susan.fill_steps": 0,
}


def run_pairs(camera, gyro, settings=None):
    """[(correct, matches, prior, rejected)] per pair, ``gyro(t)`` the pair's homography."""
    matcher, out = FrameMatcher(pipeline_config(settings)), []
    stamps = stamps_of(camera)
    for t, frame in enumerate(camera.sequence.frames[:6]):
        result = matcher.process(frame, stamps[t], gyro_homography=gyro(t) if t else None)
        if result is None:
            continue
        m = result.matches
        correct = camera.sequence.correct(
            t - 1, result.keypoints1[m[:, 0]], result.keypoints2[m[:, 1]]
        )
        out.append((int(correct.sum()), len(m), result.prior, result.priors_rejected))
    return out


def _gyros(camera):
    """The pair's gyro homography ``gyro(t)``, and two wrong gyros: reversed, and stuck
    (right for two pairs, then reporting no rotation: a stale zero).
    """
    model = CameraModel(camera.k, np.zeros(0), "plumb_bob")
    buffer = filled(camera)
    stamps = stamps_of(camera)

    def gyro(t):
        estimate, _ = buffer.rotation_between(stamps[t - 1], stamps[t])
        return rotation_homography(model, estimate.rotation, SIZE)[0]

    def reversed_gyro(t):
        return np.linalg.inv(gyro(t))

    def stuck_gyro(t):
        return gyro(t) if t <= 2 else np.eye(3)

    return gyro, reversed_gyro, stuck_gyro


def test_the_pipeline_uses_a_gyro_prior_and_drops_a_wrong_one(camera):
    """Without the alignment the gyro's prediction is each pair's prior. The coarse pass (first
    pair) and the stream prior find nearly the same motion on this sequence, so the gyro
    costs nothing and gains little here (measured: 1461 correct over five pairs with it,
    1454 without; the first pair 266 against the coarse pass's 258); what it adds in the
    defaults is the alignment's start (the next test).
    """
    gyro, reversed_gyro, stuck_gyro = _gyros(camera)
    with_gyro = run_pairs(camera, gyro, WITHOUT_ALIGNMENT)
    without = run_pairs(camera, lambda t: None, WITHOUT_ALIGNMENT)
    assert [p[2] for p in with_gyro] == ["gyro"] * 5
    assert "gyro" not in [p[2] for p in without]
    assert all(c >= 0.95 * m for c, m, _, _ in with_gyro)  # precision
    assert sum(c for c, *_ in with_gyro) >= sum(c for c, *_ in without)
    assert with_gyro[0][0] >= without[0][0]
    # Wrong gyros: each wrong prediction is rejected by its own matches and the pair falls
    # back (stream, coarse pass), so no pair is lost against running without the gyro.
    reversed_run = run_pairs(camera, reversed_gyro, WITHOUT_ALIGNMENT)
    stuck_run = run_pairs(camera, stuck_gyro, WITHOUT_ALIGNMENT)
    for wrong in (reversed_run, stuck_run):
        for correct, matches, _prior, _rejected in wrong:
            assert correct >= 0.94 * matches  # as without the gyro (0.95-0.98 here)
        assert sum(c for c, *_ in wrong) >= 0.97 * sum(c for c, *_ in without)
    assert all(prior != "gyro" and rejected >= 1 for _, _, prior, rejected in reversed_run)
    assert [p[2] for p in stuck_run[:2]] == ["gyro", "gyro"]
    assert all(prior != "gyro" and rejected >= 1 for _, _, prior, rejected in stuck_run[2:])


def test_the_gyro_seeds_the_track_alignment_and_a_wrong_one_costs_nothing(camera):
    """With the defaults the gyro's prediction is where the rescue's alignment starts, and
    every pair takes the aligned motion as its prior. The features that a start without the
    gyro misses are aligned again from the motion the others found (rescue.retry_same_px), so
    both find as many (measured: 4282 with the gyro, 4254 without, over five pairs); with
    that retry off and the whole search run from where the features were (no probe whose
    motion starts the rest), the gyro's start is what finds them (4282 against 3978). A
    reversed or stuck gyro is never the accepted prior and loses no correct matches.
    """
    gyro, reversed_gyro, stuck_gyro = _gyros(camera)
    with_gyro = run_pairs(camera, gyro)
    without = run_pairs(camera, lambda t: None)
    assert [p[2] for p in with_gyro] == [p[2] for p in without] == ["aligned"] * 5
    assert all(c >= 0.95 * m for c, m, _, _ in with_gyro)
    assert sum(c for c, *_ in with_gyro) >= 0.98 * sum(c for c, *_ in without)
    every_start_tried = {"rescue.retry_same_px": 1e6, "rescue.search_probe": 10**5}
    seeded = run_pairs(camera, gyro, every_start_tried)
    unseeded = run_pairs(camera, lambda t: None, every_start_tried)
    assert sum(c for c, *_ in seeded) >= 1.05 * sum(c for c, *_ in unseeded)
    for wrong in (run_pairs(camera, reversed_gyro), run_pairs(camera, stuck_gyro)[2:]):
        assert all(c >= 0.94 * m and prior != "gyro" for c, m, prior, _ in wrong)
    reversed_run = run_pairs(camera, reversed_gyro)
    assert sum(c for c, *_ in reversed_run) >= 0.97 * sum(c for c, *_ in without)


def test_a_gyro_homography_must_be_a_finite_3x3(camera):
    matcher = FrameMatcher()
    matcher.process(camera.sequence.frames[0], 0)
    with pytest.raises(ValueError, match="gyro_homography must be a finite 3x3"):
        matcher.process(camera.sequence.frames[1], 10**8, gyro_homography=np.eye(2))


@pytest.mark.bags
def test_dac_bag_with_an_imu_topic_uses_the_gyro(camera, tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    from rosbags.highlevel import AnyReader

    from dac_ros.bags import typestore_with_dac_messages
    from dac_ros.testing import write_image_bag

    first = 5 * 10**9
    gyro_ns = first + np.round(camera.gyro_times * 1e9).astype(np.int64)
    keep = np.ones(len(gyro_ns), bool)
    keep[(camera.gyro_times > 0.42) & (camera.gyro_times < 0.49)] = False  # a gap in frame 5
    source = write_image_bag(
        tmp_path / "in",
        camera.sequence.frames,
        first_stamp_ns=first,
        camera_info={"k": camera.k.ravel().tolist(), "d": [], "distortion_model": "plumb_bob"},
        imu=(gyro_ns[keep], camera.gyro_rates[keep]),
    )
    exe = Path(sys.executable).parent / "dac_bag"
    without_alignment = tmp_path / "params.yaml"  # the gyro prior as each pair's prior
    without_alignment.write_text(
        "/**:\n  ros__parameters:\n    pipeline:\n      rescue_alignment: false\n"
    )
    done = subprocess.run(
        [
            str(exe),
            str(source),
            "--topic",
            "/camera/image_raw",
            "--out",
            str(tmp_path / "out"),
            "--imu-topic",
            "/imu",
            "--params",
            str(without_alignment),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    assert (
        f"imu: {keep.sum()} samples from /imu, gyro for 10 pairs, 1 without (first: a gap of 7"
    ) in done.stdout
    with AnyReader([tmp_path / "out"], default_typestore=typestore_with_dac_messages()) as bag:
        priors = [
            bag.deserialize(raw, c.msgtype).motion_prior
            for c, _, raw in bag.messages()
            if c.topic == "/correspondences"
        ]
    assert priors[4] != "gyro" and priors[:4] + priors[5:] == ["gyro"] * 10, priors
    missing = subprocess.run(
        [
            str(exe),
            str(source),
            "--topic",
            "/camera/image_raw",
            "--out",
            str(tmp_path / "out2"),
            "--imu-topic",
            "/gyro",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert missing.returncode == 2
    assert "no sensor_msgs/Imu topic /gyro in the bag (Imu topics: /imu)" in missing.stderr
