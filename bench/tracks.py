"""Feature tracks over real frames under known motion: DAC's track ids against a chained KLT
tracker, same frames, same process.

    .venv/bin/python bench/tracks.py [--frames 40]

Data: for each of three real pictures (scikit-image's astronaut, coffee, chelsea) three
sequences from ``dac_ros.synthetic_sequence`` with exact ground truth, a textured occluder
crossing the view and sensor noise of 2 grey levels:
- slow pan: about 2 px and up to 0.2 deg per frame;
- hand-held: 15 to 35 px per frame (speeding up and slowing down every 10 frames) along a
  loop, rotation jitter up to 2.5 deg per frame, zoom jitter 0.3 %;
- reversing pan: 25 px per frame, reversing at a quarter and at three quarters of the frames.

Methods
-------
- DAC: ``FrameMatcher`` with the pipeline's defaults (motion prior and track rescue by
  alignment on), and with the previous defaults (:data:`PREVIOUS_DEFAULTS`: every
  pair a cold start, no rescue); a track is the chain of keypoints sharing a track id
  (``PairResult.track_ids1/2``). Beside it, the same stream's track rescue without DAC:
  its placements (``PairResult.placements``) chained into tracks, what a KLT front end
  would make of them (its time per frame is the stream's).
- KLT (VINS-style), at DAC's budget: goodFeaturesToTrack(1000, 0.01, 10) topped up every
  frame to 1000 features at least 10 px from the tracked ones, pyramidal LK (21x21, 3
  levels) with a forward-backward check (1 px); a track ends when LK or the check fails.
  Also with each link checked as ``bench/checks.py`` checks placements (a 9 x 9 NCC, a
  RANSAC homography, a RANSAC fundamental matrix): a link that fails ends its track.

Scores: a track is *correct for n frames* when its first n positions all lie within 3 px of
the true trajectory of its first position (``SyntheticSequence.expected`` applied frame by
frame; a position that becomes hidden or leaves the view ends the truth). Reported: tracks
correct for >= 10 frames, link precision (the share of consecutive-frame links whose second
position is within 3 px of where the first one moved), the track-length distribution and the
median time per frame.
"""

from __future__ import annotations

import argparse
import time

import cv2
import numpy as np

from dac_ros.config import pipeline_config
from dac_ros.pipeline import FrameMatcher
from dac_ros.synthetic_sequence import make_sequence

from checks import CHECKS
from common import TUNED_SCENES, gray_pictures

PICTURES = ("astronaut", "coffee", "chelsea")
#: The DAC (defaults) stream's placements chained without DAC (:func:`placement_tracks`).
PLACEMENTS = "DAC's placements alone, chained (no DAC)"
LONG = 10
LENGTH_BINS = ((1, 1), (2, 4), (5, 9), (10, 19), (20, 10**9))


def sequences(n_frames: int):
    """{(kind, scene): SyntheticSequence}: three kinds of camera motion on each picture."""
    sources = gray_pictures(PICTURES, size=(1024, 768))
    t = np.arange(n_frames)
    out = {}
    for k, (name, source) in enumerate(sources.items()):
        out["slow pan", name] = make_sequence(
            source, n_frames, seed=k, step_px=2.0, rotation_deg=0.2, scale_step=0.001
        )
        speed = 25 + 10 * np.sin(2 * np.pi * t / 10)  # 15..35 px per frame
        heading = 2 * np.pi * (t / 20 + k / 3)  # a loop every 20 frames
        out["hand-held", name] = make_sequence(
            source,
            n_frames,
            seed=k,
            rotation_deg=2.5,
            scale_step=0.003,
            zoom=1.5,
            steps=np.column_stack([speed * np.cos(heading), speed * np.sin(heading)]),
        )
        sign = np.where((t >= n_frames // 4) & (t < 3 * n_frames // 4), -1.0, 1.0)
        direction = np.array([np.cos(k), np.sin(k)])
        out["reversing pan", name] = make_sequence(
            source,
            n_frames,
            seed=k,
            rotation_deg=0.5,
            scale_step=0.002,
            zoom=1.5,
            steps=25.0 * sign[:, None] * direction,
        )
    return out


#: The defaults before issue 23: every pair a cold start (delta's floor dac.delta_final, as
#: then), no track rescue.
PREVIOUS_DEFAULTS = {
    "prior.mode": "cold",
    "prior.cold_delta_final": 0.0,
    "pipeline.rescue_alignment": False,
}


def dac_tracks(frames, settings=None):
    """({track id: [(frame, x, y), ...]}, per-frame ms) from the pipeline's track ids; the
    same stream's placements chained into tracks are kept for :func:`placement_tracks`.
    """
    matcher = FrameMatcher(pipeline_config(settings))
    tracks: dict[int, list] = {}
    placed: dict[int, list] = {}
    ids = np.zeros(0, np.int64)
    times = []
    for t, frame in enumerate(frames):
        start = time.perf_counter()
        result = matcher.process(frame, t * 33_333_333)
        times.append(1000 * (time.perf_counter() - start))
        if result is not None:
            add_pair_to_tracks(tracks, t, result)
            ids = _chain_placements(placed, t, result, ids)
    _PLACED[id(frames)] = (placed, times[1:])
    return tracks, times[1:]


#: The placements' tracks of the last :func:`dac_tracks` run on each frame list (by its id).
_PLACED: dict[int, tuple[dict, list]] = {}


def placement_tracks(frames):
    """The track rescue's placements of the DAC (defaults) stream on ``frames`` (run first)
    chained into tracks, as a KLT front end would chain them without DAC: a current feature
    placed from previous feature i continues i's track, any other starts one. The ms per
    frame are the stream's.
    """
    return _PLACED[id(frames)]


def _chain_placements(placed: dict, t: int, result, previous_ids: np.ndarray) -> np.ndarray:
    """Append frame ``t``'s keypoints to the placements' ``placed`` tracks; returns the
    current frame's track ids (``previous_ids``: the previous frame's, empty at the start or
    after a reset).
    """
    if t == 1 or result.reset_before or len(previous_ids) != len(result.keypoints1):
        previous_ids = np.arange(len(result.keypoints1)) + max(placed, default=-1) + 1
        for track, (x, y) in zip(previous_ids.tolist(), result.keypoints1):
            placed.setdefault(track, []).append((t - 1, float(x), float(y)))
    ids = np.arange(len(result.keypoints2)) + max(placed, default=-1) + 1
    i, j = result.placements.T
    ids[j] = previous_ids[i]
    for track, (x, y) in zip(ids.tolist(), result.keypoints2):
        placed.setdefault(track, []).append((t, float(x), float(y)))
    return ids


def add_pair_to_tracks(tracks: dict, t: int, result) -> None:
    """Append a pair's keypoints (frame ``t``; frame t - 1 too after a reset or at the
    start) to ``tracks`` {track id: [(frame, x, y), ...]} by their track ids.
    """
    if t == 1 or result.reset_before:
        for track, (x, y) in zip(result.track_ids1.tolist(), result.keypoints1):
            tracks.setdefault(track, []).append((t - 1, float(x), float(y)))
    for track, (x, y) in zip(result.track_ids2.tolist(), result.keypoints2):
        tracks.setdefault(track, []).append((t, float(x), float(y)))


def top_up(frame, alive, ids, next_id, count, min_distance):
    """New goodFeaturesToTrack(0.01) corners at least ``min_distance`` px from the ``alive``
    (N, 2) points, up to ``count`` in all, with new ids: (alive, ids, next_id).
    """
    if len(alive) >= count:
        return alive, ids, next_id
    mask = np.full(frame.shape, 255, np.uint8)
    for x, y in alive:
        cv2.circle(mask, (round(x), round(y)), min_distance, 0, -1)
    new = cv2.goodFeaturesToTrack(frame, count - len(alive), 0.01, min_distance, mask=mask)
    if new is None:
        return alive, ids, next_id
    new = new.reshape(-1, 2)
    return (
        np.vstack([alive, new]).astype(np.float32),
        ids + list(range(next_id, next_id + len(new))),
        next_id + len(new),
    )


def klt_tracks(frames, count=1000, min_distance=10, check=None):
    """Chained KLT with forward-backward check and top-up (VINS-Mono's feature tracker);
    with ``check`` (``bench/checks.py``'s ``(g1, g2, p1, p2, matches) -> matches``) a link
    must also pass it (VINS-Mono's is a fundamental-matrix RANSAC), else its track ends.
    """
    lk = dict(
        winSize=(21, 21),
        maxLevel=3,
        criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01),
    )
    tracks: dict[int, list] = {}
    alive = np.zeros((0, 2), np.float32)
    ids: list[int] = []
    next_id = 0
    times = []
    previous = None
    for t, frame in enumerate(frames):
        start = time.perf_counter()
        if previous is not None and len(alive):
            moved, ok, _ = cv2.calcOpticalFlowPyrLK(
                previous, frame, alive.reshape(-1, 1, 2), None, **lk
            )
            back, ok_back, _ = cv2.calcOpticalFlowPyrLK(frame, previous, moved, None, **lk)
            good = (
                (ok.ravel() == 1)
                & (ok_back.ravel() == 1)
                & (np.linalg.norm((back - alive.reshape(-1, 1, 2)).reshape(-1, 2), axis=1) < 1.0)
            )
            if check is not None:
                links = np.flatnonzero(good)
                kept = check(previous, frame, alive, moved.reshape(-1, 2), np.c_[links, links])
                good = np.zeros_like(good)
                good[kept[:, 0]] = True
            alive = moved.reshape(-1, 2)[good]
            ids = [i for i, keep in zip(ids, good) if keep]
        alive, ids, next_id = top_up(frame, alive, ids, next_id, count, min_distance)
        times.append(1000 * (time.perf_counter() - start))
        for track, (x, y) in zip(ids, alive):
            tracks.setdefault(track, []).append((t, float(x), float(y)))
        previous = frame
    return tracks, times[1:]


def score(sequence, tracks):
    """Tracks correct for >= LONG frames, link precision, length histogram."""
    long_correct, links, right_links, lengths = 0, 0, 0, []
    for observations in tracks.values():
        lengths.append(len(observations))
        points = np.array([(x, y) for _, x, y in observations])
        frames = [t for t, _, _ in observations]
        for k in range(len(observations) - 1):
            links += 1
            right_links += bool(
                sequence.correct(frames[k], points[k : k + 1], points[k + 1 : k + 2])[0]
            )
        truth, correct_for = points[0:1].copy(), 1
        for k in range(1, len(observations)):
            truth, visible = sequence.expected(frames[k - 1], truth)
            if not visible[0] or np.linalg.norm(truth[0] - points[k]) > 3.0:
                break
            correct_for += 1
        long_correct += correct_for >= LONG
    histogram = [sum(low <= n <= high for n in lengths) for low, high in LENGTH_BINS]
    return long_correct, right_links / max(links, 1), histogram, len(tracks)


def main(argv=None):
    parser = argparse.ArgumentParser()
    parser.add_argument("--frames", type=int, default=40)
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="a setting for the DAC (defaults) rows (repeatable)",
    )
    args = parser.parse_args(argv)
    import yaml

    settings = {
        name: yaml.safe_load(value) for name, value in (item.split("=", 1) for item in args.set)
    }
    if settings:
        print(f"settings of the DAC (defaults) rows: {settings}\n")
    cv2.setNumThreads(1)
    FrameMatcher().process(np.zeros((480, 640), np.uint8))  # JIT compilation outside timing
    bins = " | ".join(f"{low}-{high}" if high < 10**9 else f">= {low}" for low, high in LENGTH_BINS)
    print(
        f"## Tracks over {args.frames} frames, 640x480 (tracks correct for >= {LONG} "
        f"frames within 3 px, link precision at 3 px, track lengths in frames)\n"
    )
    print(f"{TUNED_SCENES}\n")
    print(
        f"| scene | method | correct for >= {LONG} | link precision | tracks | {bins} | "
        f"ms per frame |"
    )
    print("|---|---|---|---|---|" + "---|" * len(LENGTH_BINS) + "---|")
    totals = {}
    methods = (
        ("DAC (defaults)", lambda frames: dac_tracks(frames, settings)),
        (PLACEMENTS, placement_tracks),
        (
            "DAC, previous defaults (cold start, no rescue)",
            lambda frames: dac_tracks(frames, PREVIOUS_DEFAULTS),
        ),
        ("KLT chained", klt_tracks),
        *(
            (f"KLT chained {label}", lambda frames, check=check: klt_tracks(frames, check=check))
            for label, check in CHECKS.items()
        ),
    )
    for (kind, name), sequence in sequences(args.frames).items():
        for method, run in methods:
            tracks, times = run(sequence.frames)
            long_correct, precision, histogram, count = score(sequence, tracks)
            total = totals.setdefault((kind, method), [0, [], []])
            total[0] += long_correct
            total[1].append(precision)
            total[2] += times
            print(
                f"| {kind}: {name} | {method} | {long_correct} | {precision:.3f} | {count} | "
                + " | ".join(map(str, histogram))
                + f" | {np.median(times):.1f} |",
                flush=True,
            )
    print(
        f"\n| sequence | method | correct for >= {LONG}, all scenes | mean link precision | "
        "ms per frame |"
    )
    print("|---|---|---|---|---|")
    for (kind, method), (long_correct, precisions, times) in totals.items():
        print(
            f"| {kind} | {method} | {long_correct} | {np.mean(precisions):.3f} | "
            f"{np.median(times):.1f} |"
        )


if __name__ == "__main__":
    main()
