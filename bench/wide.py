"""Two images that no tracker relates: large motion, a turn, a viewpoint change, stereo.

    .venv/bin/python bench/wide.py [--scenes tuned|held-out|both]

What every first pair after a start or a reset is, and every ``dac_match`` of two photos:
DAC as :func:`dac_ros.pipeline.match_images` runs it (the defaults), against ORB(1000) + BF
cross-check, SIFT(1000) + ratio 0.8 and KLT (GFTT 1000 + 3-level LK, forward-backward) on the same
pairs, at 3 px against the exact truth. Beside DAC, what its parts give alone: the track
rescue's alignment (frame 1's features where it places them in frame 2, taken as matches:
no DAC), and DAC without it (the coarse pass's prior and DAC on SUSAN's corners:
``pipeline.rescue_alignment: false``); and the paper's path (``prior.mode: cold``, no
alignment: neither a prior nor the coarse pass).

Cases, each pair degraded as in ``bench/quality.py`` (noise, a brightness change, an
occluding patch):

1. Beyond a pyramid's reach: every picture moved by 100 px / 12 deg, 140 px / 20 deg,
   200 px / 30 deg and 60 px with a 90 deg turn (:data:`STEPS`; direction and sign random).
2. Viewpoint: the picture as a plane seen from a camera (f = 500 px) that has moved round it
   by 40 deg (:func:`viewpoint_homography`; about a random axis in the image plane).
3. The motorcycle stereo pair (rectified, disparities of its ground truth). 7.3 % of its
   pixels have no disparity, mostly along depth edges where corners sit: a match of a
   feature there counts as wrong in P@3, is not scored in "P@3 where known" (Middlebury's
   rule) and takes the nearest known disparity within 1.5 px "at edges".
4. Consecutive frames (``bench/quality.py``'s small motion), with each scene's correct count
   against KLT's: the smooth and the sparse scenes are where a detector runs short.

Scenes: ``tuned`` are the pictures of ``bench/quality.py`` (the project's defaults were
chosen on them); ``held-out`` are scikit-image pictures that no setting was chosen on.
"""

from __future__ import annotations

import argparse

import cv2
import numpy as np

from checks import alignment_method
from common import HELD_OUT_PICTURES, gray_pictures
from quality import (
    NATURAL_PICTURES,
    PAPERS_START,
    _cv_result,
    dac_method,
    degraded_case,
    edge_markdown,
    klt_method,
    orb_method,
    run_cases,
    scene_markdown,
    stereo_case,
    sweep_case,
    warped_case,
)

#: Beyond the pyramid's reach: (translation px, rotation deg) per step.
STEPS = ((100, 12), (140, 20), (200, 30), (60, 90))
#: The viewpoint change: the camera moved round the plane by this many degrees.
VIEWPOINT_DEG = 40.0

#: The consecutive-frame motion of ``bench/quality.py`` (rotation <= 5 deg, scale 0.95-1.05,
#: translation <= 20 px), last, so that it leaves the other sets' draws as they were.
CONSECUTIVE = "consecutive frames (small motion)"
DAC = "DAC (defaults)"
ALIGNMENT_ONLY = "alignment's placements alone (no DAC)"
WITHOUT_ALIGNMENT = "DAC without the alignment"
PAPERS_PATH = "DAC cold start, no alignment (the paper's path)"
PEERS = ("ORB(1000) + BF cross-check", "SIFT(1000) + ratio 0.8", "KLT (GFTT 1000 + LK, fwd-bwd)")


def viewpoint_homography(size, degrees: float, axis_deg: float, focal: float = 500.0):
    """(3, 3): the image of a fronto-parallel plane, seen after the camera has moved round
    the plane's centre point by ``degrees`` about an axis in the image plane at
    ``axis_deg`` from the x axis: ``H = K (R + (I - R) c n^T / d) K^-1`` with the plane
    ``n^T X = d`` (n = z, c = (0, 0, d)), K of ``focal`` px centred on the image.
    """
    w, h = size
    K = np.array([[focal, 0, w / 2], [0, focal, h / 2], [0, 0, 1.0]])
    axis = np.array([np.cos(np.deg2rad(axis_deg)), np.sin(np.deg2rad(axis_deg)), 0.0])
    R, _ = cv2.Rodrigues(axis * np.deg2rad(degrees))
    c = np.array([0.0, 0.0, 1.0])  # d = 1: H does not depend on it
    H = K @ (R + np.outer((np.eye(3) - R) @ c, [0.0, 0.0, 1.0])) @ np.linalg.inv(K)
    return H / H[2, 2]


def viewpoint_case(name, gray, rng):
    h, w = gray.shape
    H = viewpoint_homography(
        (w, h), VIEWPOINT_DEG * rng.choice([-1, 1]), rng.uniform(0, 180), focal=500.0 * w / 640
    )
    return degraded_case(name, gray, rng, H)


def sift_method(g1, g2):
    """SIFT at DAC's budget (1000 features) and Lowe's ratio test (0.8)."""
    sift = cv2.SIFT_create(1000)
    k1, d1 = sift.detectAndCompute(g1, None)
    k2, d2 = sift.detectAndCompute(g2, None)
    pairs = []
    if d1 is not None and d2 is not None and len(d2) >= 2:
        for candidates in cv2.BFMatcher(cv2.NORM_L2).knnMatch(d1, d2, k=2):
            if len(candidates) == 2 and candidates[0].distance < 0.8 * candidates[1].distance:
                pairs.append((candidates[0].queryIdx, candidates[0].trainIdx))
    return _cv_result(k1, k2, pairs)


def methods():
    return {
        DAC: (dac_method({}), False),
        ALIGNMENT_ONLY: (alignment_method, True),
        WITHOUT_ALIGNMENT: (dac_method({"pipeline.rescue_alignment": False}), False),
        PAPERS_PATH: (dac_method(PAPERS_START), False),
        PEERS[0]: (orb_method, False),
        PEERS[1]: (sift_method, False),
        PEERS[2]: (klt_method, True),
    }


def table_markdown(title, tables):
    """One row per case set (``tables``: its label -> run_cases's table): correct@3 and P@3
    per method, and DAC's time per pair as a multiple of ORB + BF's.
    """
    names = list(next(iter(tables.values())))
    lines = [
        f"### {title}",
        "",
        "| case | " + " | ".join(names) + " | DAC ms / ORB ms |",
        "|---|" + "---|" * (len(names) + 1),
    ]
    for label, table in tables.items():
        cells = [f"{table[m]['correct']:.0f} @ {table[m]['p@3']:.3f}" for m in names]
        ratio = table[DAC]["ms"] / max(table[PEERS[0]]["ms"], 1e-9)
        cells.append(f"{table[DAC]['ms']:.0f} / {table[PEERS[0]]['ms']:.0f} ({ratio:.2f}x)")
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def scenes_run(images, rng):
    """Every case set on ``images`` ((name, gray) list): label -> run_cases's table."""
    tables = {}
    for translation, rotation in STEPS:
        label = f"{translation} px / {rotation:g} deg"
        print(label, flush=True)
        cases = [sweep_case(n, g, rng, translation, rotation) for n, g in images]
        tables[label] = run_cases(cases, methods())
    print("viewpoint", flush=True)
    tables[f"viewpoint, {VIEWPOINT_DEG:g} deg out of plane"] = run_cases(
        [viewpoint_case(n, g, rng) for n, g in images], methods()
    )
    print("consecutive", flush=True)
    tables[CONSECUTIVE] = run_cases(
        [warped_case(n, g, rng, (0, 5), (0.95, 1.05), 20 * g.shape[1] / 640) for n, g in images],
        methods(),
    )
    return tables


def main(argv=None):
    parser = argparse.ArgumentParser()
    parser.add_argument("--scenes", choices=("tuned", "held-out", "both"), default="both")
    args = parser.parse_args(argv)
    cv2.setNumThreads(1)
    sections = []
    scene_sets = {
        "tuned": ("Tuned", NATURAL_PICTURES, 0),
        "held-out": ("Held-out", HELD_OUT_PICTURES, 1),
    }
    for key, (label, pictures, seed) in scene_sets.items():
        if args.scenes in (key, "both"):
            images = list(gray_pictures(pictures).items())
            tables = scenes_run(images, np.random.default_rng(seed))
            sections.append(
                table_markdown(
                    f"{label} scenes ({', '.join(pictures)}): mean correct@3 @ P@3 per pair",
                    tables,
                )
            )
            sections.append(
                scene_markdown(
                    f"{label} scenes, {CONSECUTIVE}",
                    tables[CONSECUTIVE],
                    [DAC, ALIGNMENT_ONLY, PAPERS_PATH, PEERS[0], PEERS[2]],
                    PEERS[2],
                )
            )
    print("stereo", flush=True)
    stereo = run_cases([stereo_case()], methods())
    sections.append(
        table_markdown("Motorcycle stereo (rectified): correct@3 @ P@3", {"motorcycle": stereo})
    )
    sections.append(edge_markdown("Motorcycle stereo", stereo))
    print("\n\n".join(sections))


if __name__ == "__main__":
    main()
