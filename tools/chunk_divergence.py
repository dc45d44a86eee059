#!/usr/bin/env python3
"""How far a bag chunk that replays the frames before it stays from a whole run.

    .venv/bin/python tools/chunk_divergence.py [--frames 140] [--start 100]

The stream prior and the track rescue make a pair depend on every frame before it, so
``dac_bag`` keeps a bag in one unit (docs/design.md). This measures what cutting would cost:
the pipeline (defaults) over the synthetic astronaut sequence from frame 0, and again from
``start - K`` for several K replayed in full; for the pairs from ``start`` on, how many are
the same, and the share of the whole run's matches (frame-1 and frame-2 positions) within
0.05 px and 0.5 px of one of the chunk's (median and least over the pairs).
"""

from __future__ import annotations

import argparse

import cv2
import numpy as np
from scipy.spatial import cKDTree

from dac_ros.pipeline import FrameMatcher, warm_up
from dac_ros.testing import astronaut_sequence

REPLAYED = (3, 10, 40)


def pairs(frames, stamps, first: int) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """Per frame index k >= first + 1: its pair's matches as (M, 4) [x1, y1, x2, y2] px and
    frame 1's not-visible flags.
    """
    matcher = FrameMatcher()
    out = {}
    for k in range(first, len(frames)):
        result = matcher.process(frames[k], stamps[k])
        if result is not None:
            i, j = result.matches.T
            out[k] = (
                np.hstack([result.keypoints1[i], result.keypoints2[j]]),
                result.not_visible1.copy(),
            )
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=140)
    parser.add_argument("--start", type=int, default=100)
    args = parser.parse_args()
    cv2.setNumThreads(1)
    warm_up()
    frames = astronaut_sequence(args.frames, seed=4).frames
    stamps = [10**9 + k * 33_333_333 for k in range(args.frames)]
    whole = pairs(frames, stamps, 0)
    compared = range(args.start, args.frames)
    for replayed in REPLAYED:
        chunk = pairs(frames, stamps, args.start - replayed)
        same = sum(
            np.array_equal(whole[k][0], chunk[k][0]) and np.array_equal(whole[k][1], chunk[k][1])
            for k in compared
        )
        near = {0.05: [], 0.5: []}
        for k in compared:
            distance, _ = cKDTree(chunk[k][0]).query(whole[k][0])
            for px, shares in near.items():
                shares.append(float(np.mean(distance < px)))
        print(
            f"{replayed} frames replayed: {same} of {len(compared)} pairs the same; whole run's "
            "matches within "
            + ", ".join(
                f"{px} px: median {np.median(s):.3f}, least {min(s):.3f}" for px, s in near.items()
            )
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
