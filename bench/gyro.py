"""Gyro-aided matching on a camera that only rotates: DAC with and without the gyro against a
chained KLT with and without the gyro's prediction, same frames, same gyro, same process.

    .venv/bin/python bench/gyro.py [--frames 40]

Data: ``dac_ros.synthetic_sequence.make_rotation_sequence`` on three real pictures
(scikit-image's astronaut, coffee, chelsea at 1024 x 768): 640 x 480 frames at 10 Hz, f = 500
px, yaw +-20 deg and pitch +-8 deg oscillating (and, in the "with roll" rows, roll +-6 deg),
so the exact motion of every pixel is H = K R^T K^-1; two speeds, peak yaw rate 5 and 10 deg
per frame (44 and 88 px; the 10 deg one is beyond a 3-level pyramid's reach of about 60 px).
The gyro samples at 200 Hz the true body rate plus a constant bias (0.002, -0.003, 0.001)
rad/s and white noise of 0.003 rad/s per sample (a consumer MEMS IMU); the rotation between
frames is integrated from it (``GyroBuffer``) and becomes the homography of
``rotation_homography`` (no distortion here).

Methods, 1000 features each:
- DAC with gyro: ``FrameMatcher.process(..., gyro_homography=...)``, the defaults otherwise;
- DAC: the defaults (the stream prior, the coarse pass);
- KLT chained (as bench/tracks.py: goodFeaturesToTrack(1000, 0.01, 10) topped up every frame,
  pyramidal LK 21x21, 3 levels, forward-backward 1 px), and the same seeded with the gyro:
  the predicted positions as LK's initial flow (``OPTFLOW_USE_INITIAL_FLOW``), forward and
  backward.

Scores (bench/tracks.py's): tracks correct for >= 10 frames within 3 px, link precision, and
per pair the correct matches (links, for KLT) within 3 px, median over the pairs.
"""

from __future__ import annotations

import argparse
import time

import cv2
import numpy as np

from dac_ros.camera import CameraModel
from dac_ros.gyro import GyroBuffer, rotation_homography
from dac_ros.pipeline import FrameMatcher
from dac_ros.synthetic_sequence import make_rotation_sequence

from common import TUNED_SCENES, gray_pictures
from tracks import LONG, add_pair_to_tracks, score, top_up

PICTURES = ("astronaut", "coffee", "chelsea")
SPEEDS = (
    ("5 deg/frame", 25.1, 0.0),
    ("10 deg/frame", 12.57, 0.0),
    ("10 deg/frame with roll", 12.57, 6.0),
)


def gyro_predictions(camera):
    """Per frame t >= 1: the homography frame t-1 -> t predicted from the gyro samples."""
    buffer = GyroBuffer()
    for time_s, rate in zip(camera.gyro_times, camera.gyro_rates):
        buffer.add(round(time_s * 1e9), rate)
    model = CameraModel(camera.k, np.zeros(0), "plumb_bob")
    stamps = [round(t * 1e9) for t in camera.frame_times]
    out = [None]
    for t in range(1, len(stamps)):
        estimate, why = buffer.rotation_between(stamps[t - 1], stamps[t])
        assert estimate is not None, why
        out.append(rotation_homography(model, estimate.rotation, (640, 480))[0])
    return stamps, out


def dac_run(camera, with_gyro: bool):
    """(tracks, correct matches per pair, ms per frame)."""
    stamps, predictions = gyro_predictions(camera)
    sequence = camera.sequence
    matcher = FrameMatcher()
    tracks: dict[int, list] = {}
    correct, times = [], []
    for t, frame in enumerate(sequence.frames):
        start = time.perf_counter()
        result = matcher.process(
            frame, stamps[t], gyro_homography=predictions[t] if with_gyro else None
        )
        times.append(1e3 * (time.perf_counter() - start))
        if result is None:
            continue
        add_pair_to_tracks(tracks, t, result)
        m = result.matches
        correct.append(
            int(
                sequence.correct(
                    t - 1, result.keypoints1[m[:, 0]], result.keypoints2[m[:, 1]]
                ).sum()
            )
        )
    return tracks, correct, times[1:]


def klt_run(camera, with_gyro: bool, count=1000, min_distance=10):
    """Chained KLT (bench/tracks.py's), optionally seeded with the gyro's prediction."""
    _, predictions = gyro_predictions(camera)
    sequence = camera.sequence
    lk = dict(
        winSize=(21, 21),
        maxLevel=3,
        criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01),
    )
    tracks: dict[int, list] = {}
    alive = np.zeros((0, 2), np.float32)
    ids: list[int] = []
    next_id, previous = 0, None
    correct, times = [], []
    for t, frame in enumerate(sequence.frames):
        start = time.perf_counter()
        if previous is not None and len(alive):
            points = alive.reshape(-1, 1, 2)
            if with_gyro:
                guess = cv2.perspectiveTransform(points, predictions[t]).astype(np.float32)
                moved, ok, _ = cv2.calcOpticalFlowPyrLK(
                    previous, frame, points, guess.copy(), flags=cv2.OPTFLOW_USE_INITIAL_FLOW, **lk
                )
                back_guess = cv2.perspectiveTransform(moved, np.linalg.inv(predictions[t])).astype(
                    np.float32
                )
                back, ok_back, _ = cv2.calcOpticalFlowPyrLK(
                    frame, previous, moved, back_guess, flags=cv2.OPTFLOW_USE_INITIAL_FLOW, **lk
                )
            else:
                moved, ok, _ = cv2.calcOpticalFlowPyrLK(previous, frame, points, None, **lk)
                back, ok_back, _ = cv2.calcOpticalFlowPyrLK(frame, previous, moved, None, **lk)
            good = (
                (ok.ravel() == 1)
                & (ok_back.ravel() == 1)
                & (np.linalg.norm((back - points).reshape(-1, 2), axis=1) < 1.0)
            )
            correct.append(
                int(sequence.correct(t - 1, alive[good], moved.reshape(-1, 2)[good]).sum())
            )
            alive = moved.reshape(-1, 2)[good]
            ids = [i for i, keep in zip(ids, good) if keep]
        alive, ids, next_id = top_up(frame, alive, ids, next_id, count, min_distance)
        times.append(1e3 * (time.perf_counter() - start))
        for track, (x, y) in zip(ids, alive):
            tracks.setdefault(track, []).append((t, float(x), float(y)))
        previous = frame
    return tracks, correct, times[1:]


METHODS = (
    ("DAC with gyro", lambda c: dac_run(c, True)),
    ("DAC without gyro", lambda c: dac_run(c, False)),
    ("KLT chained, gyro-seeded", lambda c: klt_run(c, True)),
    ("KLT chained", lambda c: klt_run(c, False)),
)


def main(argv=None):
    parser = argparse.ArgumentParser()
    parser.add_argument("--frames", type=int, default=40)
    args = parser.parse_args(argv)
    cv2.setNumThreads(1)
    FrameMatcher().process(np.zeros((480, 640), np.uint8))  # JIT compilation outside timing
    pictures = gray_pictures(PICTURES, size=(1024, 768))
    print(
        f"## A rotating camera, {args.frames} frames at 10 Hz, 640x480, f = 500 px, a "
        "consumer gyro at 200 Hz\n"
    )
    print(f"{TUNED_SCENES}\n")
    print(
        f"| motion | scene | method | correct for >= {LONG} | link precision | correct per "
        "pair (median) | tracks | ms per frame |"
    )
    print("|---|---|---|---|---|---|---|---|")
    totals = {}
    for label, period, roll in SPEEDS:
        for k, (name, source) in enumerate(pictures.items()):
            camera = make_rotation_sequence(
                source, args.frames, period_frames=period, roll_deg=roll, seed=k
            )
            for method, run in METHODS:
                tracks, correct, times = run(camera)
                long_correct, precision, _, count = score(camera.sequence, tracks)
                total = totals.setdefault((label, method), [0, [], [], []])
                total[0] += long_correct
                total[1].append(precision)
                total[2] += correct
                total[3] += times
                print(
                    f"| {label} | {name} | {method} | {long_correct} | {precision:.3f} | "
                    f"{np.median(correct):.0f} | {count} | {np.median(times):.1f} |",
                    flush=True,
                )
    print(
        f"\n| motion | method | correct for >= {LONG}, all scenes | mean link precision | "
        "correct per pair (median) | ms per frame |"
    )
    print("|---|---|---|---|---|---|")
    for (label, method), (long_correct, precisions, correct, times) in totals.items():
        print(
            f"| {label} | {method} | {long_correct} | {np.mean(precisions):.3f} | "
            f"{np.median(correct):.0f} | {np.median(times):.1f} |"
        )


if __name__ == "__main__":
    main()
