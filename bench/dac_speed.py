"""DAC matcher speed on real features: time per frame pair against N, the fitted growth
exponent, and OpenCV's brute-force Hamming cross-check on ORB descriptors in the same run.

    .venv/bin/python bench/dac_speed.py

The frames are two consecutive 1280x960 views of a mosaic of four real pictures
(scikit-image's astronaut, camera, coffee and rocket) under a moving camera with an occluder
(``dac_ros.synthetic_sequence``, exact ground truth). For each N the N strongest SUSAN corners
(t = 5, presmooth 1 px) of each frame get the pipeline's attributes and ``dac.match`` runs with
the pipeline's DAC defaults. The peer detects N ORB features per frame and computes their
descriptors outside the timing; only ``BFMatcher(NORM_HAMMING, crossCheck=True).match`` is
timed. A first table does the same for the pipeline's own features of a 640x480 pair, a last
one times ``susan.susan_features``' ``min_distance`` spacing step.

The stream table is DAC as the node runs it: ``FrameMatcher`` on bench/node_speed.py's 40
frames (640x480, the defaults: the alignment's prior and its warm schedules), with each
``dac.match`` call's inputs kept; each call is then timed again, in turn with ORB's
cross-check on the same two frames at the pair's N (median of 7 each).
"""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np

from dac_ros import dac, susan
from dac_ros.attributes import compute_attributes, normalise_pair
from dac_ros.config import pipeline_config
from dac_ros.synthetic_sequence import make_sequence
from dac_ros.testing import astronaut_sequence

from common import gray_pictures, interleaved_ms, timed

SIZES = (500, 1000, 2000, 4000)
SEEDS = (0, 1, 2)
FRAME_SIZE = (1280, 960)


def mosaic_sequence():
    """Two consecutive 1280x960 frames of a 2x2 mosaic of real 640x480 pictures."""
    tiles = list(gray_pictures(["astronaut", "camera", "coffee", "rocket"]).values())
    source = np.vstack([np.hstack(tiles[:2]), np.hstack(tiles[2:])])
    return make_sequence(source, 2, size=FRAME_SIZE, seed=0)


def fitted_exponent(sizes, times) -> float:
    """The exponent p of t ~ N^p, least squares in log-log."""
    return float(np.polyfit(np.log(sizes), np.log(times), 1)[0])


def bf_cross_check_ms(frames, n):
    """Median ms of BFMatcher(NORM_HAMMING, crossCheck=True) on ORB(n) descriptors of two
    frames (computed outside the timing), and the descriptor counts.
    """
    orb = cv2.ORB_create(n)
    (_, d1), (_, d2) = (orb.detectAndCompute(f, None) for f in frames)
    matcher = cv2.BFMatcher(cv2.NORM_HAMMING, crossCheck=True)
    ms, _ = timed(lambda: matcher.match(d1, d2), repeat=11)
    return ms, len(d1), len(d2)


def stream_dac_calls(frames, config):
    """The inputs (pos1, z1, pos2, z2, DacConfig) of every ``dac.match`` call a FrameMatcher
    makes on ``frames``, and the priors of its pairs.
    """
    from dac_ros import pair_matching
    from dac_ros.pipeline import FrameMatcher

    calls, priors = [], []
    matcher = FrameMatcher(config)
    kept = pair_matching.match

    def keeping(pos1, z1, pos2, z2, *, config, deadline=None, cancel=None):
        calls.append((pos1.copy(), z1.copy(), pos2.copy(), z2.copy(), config))
        return kept(pos1, z1, pos2, z2, config=config, deadline=deadline, cancel=cancel)

    pair_matching.match = keeping
    try:
        for k, frame in enumerate(frames):
            pair = matcher.process(frame, 10**9 + k * 33_333_333)
            if pair is not None:
                priors.append(pair.prior)
    finally:
        pair_matching.match = kept
    return calls, priors


def stream_table(config):
    """DAC per pair in the node's stream against ORB's cross-check at the same N, the two
    timed in turn on each pair (``interleaved_ms``) so that the machine's moods hit both.
    """
    from node_speed import sequence_frames

    frames = sequence_frames()
    calls, priors = stream_dac_calls(frames, config)
    dac_ms, bf_ms, ratios, epochs, sizes = [], [], [], [], []
    matcher = cv2.BFMatcher(cv2.NORM_HAMMING, crossCheck=True)
    for k, (pos1, z1, pos2, z2, dac_config) in enumerate(calls):
        n = max(len(pos1), len(pos2))
        orb = cv2.ORB_create(n)
        (_, d1), (_, d2) = (orb.detectAndCompute(f, None) for f in frames[k : k + 2])
        times = interleaved_ms(
            {
                "dac": lambda: dac.match(pos1, z1, pos2, z2, config=dac_config),
                "bf": lambda: matcher.match(d1, d2),
            },
            repeat=7,
        )
        dac_ms.append(times["dac"])
        bf_ms.append(times["bf"])
        ratios.append(times["dac"] / times["bf"])
        epochs.append(dac.match(pos1, z1, pos2, z2, config=dac_config).epochs)
        sizes.append(n)
    shares = {p: priors.count(p) for p in dict.fromkeys(priors)}
    print("## DAC in a stream, the node's way (640x480, 40 frames, defaults, one thread)\n")
    print(
        "| pairs | DAC calls | features (median) | DAC ms (median) | p90 ms | epochs (median) "
        "| ORB BF cross-check ms (same N, median) | DAC / BF (median of the pairs) |\n"
        "|---|---|---|---|---|---|---|---|"
    )
    print(
        f"| {len(priors)} | {len(calls)} | {int(np.median(sizes))} | {np.median(dac_ms):.2f} | "
        f"{np.percentile(dac_ms, 90):.2f} | {np.median(epochs):g} | {np.median(bf_ms):.2f} | "
        f"{np.median(ratios):.2f} |\n"
    )
    print("priors: " + ", ".join(f"{n} {p}" for p, n in shares.items()) + "\n")


def main():
    cv2.setNumThreads(1)
    config = pipeline_config()
    stream_table(config)
    print("## DAC on the pipeline's features of a 640x480 real pair (one thread)\n")
    print(
        "| features | DAC ms | epochs | stop | matches | ORB BF cross-check ms (same N) "
        "| DAC / BF |\n|---|---|---|---|---|---|---|"
    )
    small = astronaut_sequence(2, seed=0)
    f1, f2 = (config.susan.detect(f) for f in small.frames)
    z1, z2, _ = normalise_pair(
        *(
            compute_attributes(f, feats, config.attributes)
            for f, feats in zip(small.frames, (f1, f2))
        ),
        config.attributes,
    )
    ms, result = timed(lambda: dac.match(f1.xy, z1, f2.xy, z2, config=config.dac))
    bf, _, _ = bf_cross_check_ms(small.frames, max(len(f1), len(f2)))
    print(
        f"| {len(f1)}/{len(f2)} | {ms:.1f} | {result.epochs} | {result.stop_reason} | "
        f"{len(result.matches)} | {bf:.2f} | {ms / bf:.2f} |\n"
    )

    seq = mosaic_sequence()
    print(
        f"## DAC against N on real features ({FRAME_SIZE[0]}x{FRAME_SIZE[1]}, one thread, "
        "pipeline defaults)\n"
    )
    print(
        "| N | DAC ms | ms per epoch | epochs (seeds 0, 1, 2) | matches | correct (3 px) "
        "| ORB BF cross-check ms | DAC / BF |\n|---|---|---|---|---|---|---|---|"
    )
    dac_times, epoch_times, bf_times = [], [], []
    for n in SIZES:
        features = [susan.susan_features(f, t=5, presmooth=1.0, max_features=n) for f in seq.frames]
        z1, z2, _ = normalise_pair(
            *(
                compute_attributes(f, feats, config.attributes)
                for f, feats in zip(seq.frames, features)
            ),
            config.attributes,
        )
        f1, f2 = features
        runs = []  # (median ms, result) per presentation-order seed
        for seed in SEEDS:
            seeded = replace(config.dac, seed=seed)
            runs.append(
                timed(
                    lambda: dac.match(f1.xy, z1, f2.xy, z2, config=seeded),
                    repeat=5 if n > 1000 else 11,
                )
            )
        ms = float(np.median([run[0] for run in runs]))
        per_epoch = float(np.median([run[0] / run[1].epochs for run in runs]))
        result = runs[0][1]
        i, j = result.matches.T
        correct = seq.correct(0, f1.xy[i], f2.xy[j]).sum()

        bf, n1, n2 = bf_cross_check_ms(seq.frames, n)
        dac_times.append(ms)
        epoch_times.append(per_epoch)
        bf_times.append(bf)
        epochs = ", ".join(str(run[1].epochs) for run in runs)
        print(
            f"| {len(f1)}/{len(f2)} | {ms:.1f} | {per_epoch:.1f} | {epochs} | {len(i)} | "
            f"{correct} | {bf:.2f} ({n1}/{n2}) | {ms / bf:.2f} |",
            flush=True,
        )
    print(
        f"\nfitted exponent between N = {SIZES[0]} and {SIZES[-1]}: DAC t ~ N^"
        f"{fitted_exponent(SIZES, dac_times):.2f} per pair, N^"
        f"{fitted_exponent(SIZES, epoch_times):.2f} per epoch; BF cross-check t ~ N^"
        f"{fitted_exponent(SIZES, bf_times):.2f}"
    )
    print(
        "(DAC ms: median over the seeds of each seed's median time; matches and correct are "
        "seed 0's. The epoch count varies with the seed: the stall rule needs an epoch "
        "without any state change.)"
    )

    print("\n## SUSAN feature spacing (min_distance 8 px, all corners of frame 0 at t = 5)\n")
    print(
        "| corners | detect ms, no spacing | detect ms, min_distance 8 | kept |\n|---|---|---|---|"
    )
    frame = seq.frames[0]
    plain, everything = timed(lambda: susan.susan_features(frame, t=5, presmooth=1.0), repeat=5)
    spaced, kept = timed(
        lambda: susan.susan_features(frame, t=5, presmooth=1.0, min_distance=8), repeat=5
    )
    print(f"| {len(everything)} | {plain:.1f} | {spaced:.1f} | {len(kept)} |")


if __name__ == "__main__":
    main()
