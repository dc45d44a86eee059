"""Matching quality on real images with exact ground truth: DAC against the OpenCV peers.

    .venv/bin/python bench/quality.py [--out out/quality] [--pairs 3] [--sweep-only]

Data (all bundled with scikit-image, nothing downloaded):
1. Middlebury "motorcycle" stereo pair with ground-truth disparity. A match (x1, y1) -> (x2, y2)
   is correct within eps when |x2 - (x1 - d(x1, y1))| <= eps and |y2 - y1| <= eps. A feature
   of image 1 is occluded when its true position has no detected feature of image 2 within
   3 px or its disparity is unknown; a feature of image 2 when no feature of image 1 lands
   within 3 px of it.
2. Consecutive-frame motion: natural images warped by homographies of 30 Hz size (rotation
   <= 5 deg, scale 0.95-1.05, translation <= 20 px, mild perspective), with sensor noise, a
   brightness change and an occluding patch that appears in the second image.
3. Larger motion: the same with rotation 15-30 deg and scale 0.8-1.25.
4. Motion sweep: every natural image moved by exactly 5 px / 1 deg to 70 px / 10 deg
   (:data:`SWEEP`; translation in a random direction), degraded as in 2; DAC's defaults
   against KLT and ORB at 1000 features each (``--sweep-only`` runs just this).
5. Two depths: a window of another picture (a sixth of the frame) in front of each natural
   image, moving 15-45 px beyond the small camera motion of the rest (:func:`layered_case`):
   DAC with and without the parallax correction, KLT, ORB.
Methods on the same images: DAC (default pipeline, in which frame 2 also gets frame 1's
features where the track rescue's alignment finds them; the paper's start: a cold start on
SUSAN's corners alone; the paper's attribute list; variants),
mutual nearest neighbour and the optimal assignment on DAC's own attribute vectors, ORB(1000)
+ brute-force cross-check, SIFT + ratio test 0.8, KLT (goodFeaturesToTrack + pyramidal LK with a
forward-backward check); on the consecutive and larger motion, the track rescue's placements
alone (no DAC) and checked as a KLT front end would (``bench/checks.py``: NCC, RANSAC H and F;
their ms per pair is the check's alone). Writes Markdown tables and PNG plots to --out.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np
from scipy.spatial.distance import cdist

from dac_ros.attributes import PAPER_ATTRIBUTES, compute_attributes, normalise_pair
from dac_ros.config import pipeline_config
from dac_ros.pipeline import match_images
from dac_ros.refine import geometric_inliers

from baselines import mutual_nearest, optimal_assignment
from checks import alignment_method, checked_methods
from common import HELD_OUT_PICTURES, TUNED_SCENES, gray_pictures, homography_about_centre

EPSILONS = (1.0, 2.0, 3.0, 5.0)


@dataclass
class Case:
    """Two gray images and their exact geometry."""

    name: str
    gray1: np.ndarray
    gray2: np.ndarray
    project: object  # (N, 2) image-1 points -> (N, 2) true image-2 points (nan if unknown)
    hidden2: object  # (N, 2) image-2 points -> bool: on the occluder (no counterpart)
    # stereo only: as project, but a point whose pixel has no disparity takes the nearest
    # known pixel's within EDGE_PX (see stereo_case); None elsewhere
    project_at_edges: object = None
    # the homography image 1 -> image 2 of a warped case (None elsewhere)
    motion: np.ndarray | None = None


#: Every pair a cold start on SUSAN's corners alone, as in the paper: no motion prior and no
#: features found again by the track rescue's alignment.
PAPERS_START = {"prior.mode": "cold", "pipeline.rescue_alignment": False}


#: Stereo, read at depth edges: a feature whose own pixel has no disparity takes that of the
#: nearest pixel with one, if it lies within this many px (reported apart, for every method).
EDGE_PX = 1.5


def stereo_case():
    """The motorcycle pair. Its ground truth has no disparity at 7.3 % of the pixels (occluded
    in the right image, or unknown), mostly in bands along depth edges; corners sit on such
    edges, so 17 % of DAC's, KLT's and ORB's 1000 features (11 % of SIFT's) fall on such a
    pixel, most of them within a pixel of one with a disparity. ``project`` counts a match of
    such a feature as wrong (the benchmark's rule); ``project_at_edges`` gives it the disparity
    of the nearest known pixel within :data:`EDGE_PX`.
    """
    from scipy import ndimage
    from skimage.data import stereo_motorcycle

    left, right, disparity = stereo_motorcycle()
    gray1 = cv2.cvtColor(left, cv2.COLOR_RGB2GRAY)
    gray2 = cv2.cvtColor(right, cv2.COLOR_RGB2GRAY)
    unknown = ~np.isfinite(disparity)
    distance, (near_rows, near_cols) = ndimage.distance_transform_edt(unknown, return_indices=True)
    at_edges = disparity[near_rows, near_cols].astype(np.float64)
    at_edges[distance > EDGE_PX] = np.nan

    def projector(disparities):
        def project(points):
            cols = np.clip(np.rint(points[:, 0]).astype(int), 0, disparity.shape[1] - 1)
            rows = np.clip(np.rint(points[:, 1]).astype(int), 0, disparity.shape[0] - 1)
            d = disparities[rows, cols]
            out = np.column_stack([points[:, 0] - d, points[:, 1]])
            out[~np.isfinite(d)] = np.nan
            return out

        return project

    return Case(
        "motorcycle",
        gray1,
        gray2,
        projector(disparity.astype(np.float64)),
        lambda p: np.zeros(len(p), bool),
        projector(at_edges),
    )


NATURAL_PICTURES = (
    "astronaut",
    "camera",
    "coffee",
    "chelsea",
    "rocket",
    "brick",
    "page",
    "immunohistochemistry",
    "grass",  # a fine texture
)
#: Small frames, for the consecutive-frame set only: (name, picture, (width, height)).
SMALL_PICTURES = (("camera@224x144", "camera", (224, 144)),)

#: Settings every DAC method gets first (``--set``), e.g. the previous defaults.
DAC_DEFAULTS: dict = {}


def natural_images():
    return list(gray_pictures(NATURAL_PICTURES).items())


def small_images():
    return [
        (name, gray_pictures([picture], size)[picture]) for name, picture, size in SMALL_PICTURES
    ]


def homography(rng, size, rotation, scale, translation, perspective=2e-5):
    """A random camera motion: rotation in ``rotation`` deg (either sign), scale in ``scale``,
    translation up to ``translation`` px, perspective up to ``perspective``.
    """
    angle = rng.uniform(*rotation) * rng.choice([-1, 1])
    s = rng.uniform(*scale)
    tx, ty = rng.uniform(-translation, translation, 2)
    return homography_about_centre(
        size,
        angle,
        s,
        tx,
        ty,
        rng.uniform(-perspective, perspective),
        rng.uniform(-perspective, perspective),
    )


def warped_case(name, gray, rng, rotation, scale, translation):
    h, w = gray.shape
    return degraded_case(name, gray, rng, homography(rng, (w, h), rotation, scale, translation))


def sweep_case(name, gray, rng, translation, rotation):
    """A camera motion of exactly ``translation`` px (random direction) and ``rotation`` deg
    (random sign) about the centre, scale 1, mild perspective, degraded as the other cases.
    """
    h, w = gray.shape
    direction = rng.uniform(0, 2 * np.pi)
    H = homography_about_centre(
        (w, h),
        rotation * rng.choice([-1, 1]),
        1.0,
        translation * np.cos(direction),
        translation * np.sin(direction),
        rng.uniform(-2e-5, 2e-5),
        rng.uniform(-2e-5, 2e-5),
    )
    return degraded_case(name, gray, rng, H)


#: The motion sweep: (translation px, rotation deg) per step.
SWEEP = ((5, 1), (15, 2.5), (25, 4), (35, 5.5), (50, 8), (60, 9), (70, 10))


def degraded_case(name, gray, rng, H):
    """Image 2 = image 1 warped by H, with a brightness change, an occluding patch and noise."""
    h, w = gray.shape
    second = cv2.warpPerspective(
        gray, H, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT_101
    )
    second = second.astype(np.float64) * rng.uniform(0.85, 1.15) + rng.uniform(
        -15, 15
    )  # brightness
    # the occluding patch: 150 x 110 px with a 40 px margin on a 640 x 480 frame, scaled
    pw, ph, margin = round(150 * w / 640), round(110 * h / 480), round(40 * w / 640)
    x0 = int(rng.uniform(margin, w - pw - margin))
    y0 = int(rng.uniform(margin, h - ph - margin))
    patch = cv2.resize(np.ascontiguousarray(gray[::-1, ::-1][: h // 2, : w // 2]), (pw, ph))
    second[y0 : y0 + ph, x0 : x0 + pw] = patch
    second = np.clip(second + rng.normal(0, 2.0, second.shape), 0, 255).astype(np.uint8)
    box = (x0, y0, x0 + pw, y0 + ph)

    def inside_box(p, margin):
        return (
            (p[:, 0] >= box[0] - margin)
            & (p[:, 0] < box[2] + margin)
            & (p[:, 1] >= box[1] - margin)
            & (p[:, 1] < box[3] + margin)
        )

    def project(points):
        out = (
            cv2.perspectiveTransform(points.reshape(1, -1, 2).astype(np.float64), H)[0]
            if len(points)
            else points
        )
        bad = (
            inside_box(out, 3)
            | (out[:, 0] < 0)
            | (out[:, 0] > w - 1)
            | (out[:, 1] < 0)
            | (out[:, 1] > h - 1)
        )
        out = out.astype(np.float64)
        out[bad] = np.nan
        return out

    return Case(name, gray, second, project, lambda p: inside_box(p, 3), motion=H)


#: Two depths: the near layer's motion beyond the far one's (px).
LAYER_PARALLAX = (15.0, 30.0, 45.0)
#: ... and its window, px (w, h), a sixth of a 640 x 480 frame.
LAYER_SIZE = (280, 180)


def layered_case(name, far, near, rng, parallax):
    """A near layer in front of a far one: frame 2 sees ``far`` moved by a small camera motion
    H (up to 10 px, 1 deg, mild perspective) and a LAYER_SIZE window of ``near`` (another
    picture) moved by H's translation plus ``parallax`` px in a random direction, as a near
    object moves further under the same camera motion (or an object moving on its own).
    Truth: a frame-1 point on the near layer moves with it, one on the far layer by H; unknown
    (nan) within 3 px of the near layer's outline in frame 1, where the near layer covers the
    far point in frame 2, or out of the frame. Sensor noise as the other cases.
    """
    h, w = far.shape
    lw, lh = LAYER_SIZE
    x0 = int(rng.uniform(60, w - lw - 60))
    y0 = int(rng.uniform(40, h - lh - 40))
    tx, ty = rng.uniform(-10, 10, 2)
    H = homography_about_centre(
        (w, h), rng.uniform(-1, 1), 1.0, tx, ty, rng.uniform(-2e-5, 2e-5), rng.uniform(-2e-5, 2e-5)
    )
    direction = rng.uniform(0, 2 * np.pi)
    shift = np.array([tx, ty]) + parallax * np.array([np.cos(direction), np.sin(direction)])
    layer = np.zeros_like(far)
    source = cv2.resize(near, (w, h))
    layer[y0 : y0 + lh, x0 : x0 + lw] = source[y0 : y0 + lh, x0 : x0 + lw]
    inside1 = np.zeros((h, w), np.uint8)
    inside1[y0 : y0 + lh, x0 : x0 + lw] = 255
    move = np.float64([[1, 0, shift[0]], [0, 1, shift[1]]])
    layer2 = cv2.warpAffine(layer, move, (w, h), flags=cv2.INTER_LINEAR)
    inside2 = cv2.warpAffine(inside1, move, (w, h), flags=cv2.INTER_LINEAR) >= 128
    far2 = cv2.warpPerspective(
        far, H, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT_101
    )
    gray1 = np.where(inside1 > 0, layer, far)
    gray2 = np.where(inside2, layer2, far2).astype(np.float64)
    gray1 = np.clip(gray1 + rng.normal(0, 2.0, gray1.shape), 0, 255).astype(np.uint8)
    gray2 = np.clip(gray2 + rng.normal(0, 2.0, gray2.shape), 0, 255).astype(np.uint8)
    covered2 = cv2.dilate(inside2.astype(np.uint8), np.ones((7, 7), np.uint8)) > 0

    def in_window(p, margin):
        return (
            (p[:, 0] >= x0 - margin)
            & (p[:, 0] < x0 + lw + margin)
            & (p[:, 1] >= y0 - margin)
            & (p[:, 1] < y0 + lh + margin)
        )

    def project(points):
        points = np.asarray(points, np.float64).reshape(-1, 2)
        on_near = in_window(points, -3)
        outline = in_window(points, 3) & ~on_near
        out = (
            cv2.perspectiveTransform(points.reshape(1, -1, 2), H)[0] if len(points) else points
        ).astype(np.float64)
        out[on_near] = points[on_near] + shift
        inside = (out[:, 0] >= 0) & (out[:, 0] <= w - 1) & (out[:, 1] >= 0) & (out[:, 1] <= h - 1)
        cols = np.clip(np.rint(out[:, 0]).astype(int), 0, w - 1)
        rows = np.clip(np.rint(out[:, 1]).astype(int), 0, h - 1)
        hidden = ~on_near & covered2[rows, cols]
        out[outline | hidden | ~inside] = np.nan
        return out

    return Case(
        f"{name} + {parallax:g} px", gray1, gray2, project, lambda p: np.zeros(len(p), bool)
    )


def two_depths(images) -> str:
    """The two-depth cases (:func:`layered_case`) on every natural image, each with the next
    one's picture as the near layer, at every LAYER_PARALLAX; their own generator, so the
    other sets' pairs do not change. Returns the Markdown table.
    """
    print("two depths ...")
    rng = np.random.default_rng(16)
    methods = {
        "DAC (default)": (dac_method({}), False),
        "DAC, no parallax correction": (dac_method({"prior.parallax": False}), False),
        "KLT (GFTT 1000 + LK, fwd-bwd)": (klt_method, True),
        "ORB(1000) + BF cross-check": (orb_method, False),
    }
    tables = {}
    for parallax in LAYER_PARALLAX:
        print(f" {parallax:g} px")
        cases = [
            layered_case(name, gray, images[(k + 1) % len(images)][1], rng, parallax)
            for k, (name, gray) in enumerate(images)
        ]
        tables[f"{parallax:g} px"] = run_cases(cases, methods)
    return steps_markdown(
        "Two depths (a near layer, a sixth of the frame, moving beyond the far one)",
        "near layer's parallax",
        tables,
        list(methods),
    )


# --- methods: each returns (points1, points2, matches, occluded1 or None, occluded2 or None) -----


def dac_method(settings):
    """DAC as the node runs it on a pair (:func:`dac_ros.pipeline.match_images`: with the
    default prior, the coarse pass first), with ``settings`` (over :data:`DAC_DEFAULTS`).
    """
    config = pipeline_config({**DAC_DEFAULTS, **settings})

    def run(g1, g2):
        pair = match_images(g1, g2, config=config)
        run.last = pair.dac  # read by run_cases: converged, epochs
        matches = pair.matches
        if config.refine_model != "none":
            keep = geometric_inliers(
                pair.keypoints1[matches[:, 0]],
                pair.keypoints2[matches[:, 1]],
                model=config.refine_model,
                threshold=config.refine_threshold,
            )
            matches = matches[keep]
        return pair.keypoints1, pair.keypoints2, matches, pair.dac.occluded1, pair.dac.occluded2

    return run


def vector_method(settings, solver):
    config = pipeline_config({**DAC_DEFAULTS, **settings})

    def run(g1, g2):
        f1, f2 = config.susan.detect(g1), config.susan.detect(g2)
        z1, z2, _ = normalise_pair(
            compute_attributes(g1, f1, config.attributes),
            compute_attributes(g2, f2, config.attributes),
            config.attributes,
        )
        matches = solver(z1, z2)
        occluded1 = np.ones(len(z1), bool)
        occluded2 = np.ones(len(z2), bool)
        occluded1[matches[:, 0]] = False
        occluded2[matches[:, 1]] = False
        return f1.xy, f2.xy, matches, occluded1, occluded2

    return run


def orb_method(g1, g2):
    orb = cv2.ORB_create(1000)
    k1, d1 = orb.detectAndCompute(g1, None)
    k2, d2 = orb.detectAndCompute(g2, None)
    matches = (
        cv2.BFMatcher(cv2.NORM_HAMMING, crossCheck=True).match(d1, d2)
        if d1 is not None and d2 is not None
        else []
    )
    return _cv_result(k1, k2, [(m.queryIdx, m.trainIdx) for m in matches])


def sift_method(g1, g2):
    sift = cv2.SIFT_create()
    k1, d1 = sift.detectAndCompute(g1, None)
    k2, d2 = sift.detectAndCompute(g2, None)
    pairs = []
    for candidates in cv2.BFMatcher(cv2.NORM_L2).knnMatch(d1, d2, k=2):
        if len(candidates) == 2 and candidates[0].distance < 0.8 * candidates[1].distance:
            pairs.append((candidates[0].queryIdx, candidates[0].trainIdx))
    return _cv_result(k1, k2, pairs)


def klt_method(g1, g2, corners=1000):
    """KLT at DAC's budget: goodFeaturesToTrack (``corners``, quality 0.01, 7 px), pyramidal
    LK (21 x 21, 3 levels) with a forward-backward check (< 1 px).
    """
    p1 = cv2.goodFeaturesToTrack(g1, corners, 0.01, 7)
    if p1 is None:
        return np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 2), int), None, None
    p2, ok, _ = cv2.calcOpticalFlowPyrLK(g1, g2, p1, None, winSize=(21, 21), maxLevel=3)
    back, ok_back, _ = cv2.calcOpticalFlowPyrLK(g2, g1, p2, None, winSize=(21, 21), maxLevel=3)
    good = (
        (ok.ravel() == 1)
        & (ok_back.ravel() == 1)
        & (np.linalg.norm((back - p1).reshape(-1, 2), axis=1) < 1.0)
    )
    p1, p2 = p1.reshape(-1, 2), p2.reshape(-1, 2)
    idx = np.flatnonzero(good)
    return p1, p2, np.column_stack([idx, idx]), None, None


def _cv_result(k1, k2, pairs):
    p1 = np.array([k.pt for k in k1], np.float64).reshape(-1, 2)
    p2 = np.array([k.pt for k in k2], np.float64).reshape(-1, 2)
    return p1, p2, np.array(pairs, int).reshape(-1, 2), None, None


# --- scoring -------------------------------------------------------------------------------


def score(case: Case, p1, p2, matches, occluded1, occluded2, shared_track=False):
    truth = case.project(p1)
    known = np.all(np.isfinite(truth), axis=1)
    row = {"matches": len(matches)}
    if len(matches):
        err = np.linalg.norm(truth[matches[:, 0]] - p2[matches[:, 1]], axis=1)
        err[~known[matches[:, 0]]] = np.inf
    else:
        err = np.zeros(0)
    for eps in EPSILONS:
        row[f"p@{eps:g}"] = float((err <= eps).mean()) if len(err) else 0.0
    row["correct"] = int((err <= 3).sum())
    # the Middlebury rule: a feature without truth (no disparity there) is not scored
    scored = np.isfinite(err)
    row["p@3 where known"] = float((err[scored] <= 3).mean()) if scored.any() else 0.0
    # Matchable: the true position has a detected feature of image 2 within 3 px (KLT tracks
    # its own points, so every known, visible point is matchable for it).
    if shared_track:
        matchable1 = known
    elif len(p2):
        near = np.full(len(p1), np.inf)
        near[known] = cdist(truth[known], p2).min(axis=1) if known.any() else np.inf
        matchable1 = near <= 3
    else:
        matchable1 = np.zeros(len(p1), bool)
    row["recall"] = row["correct"] / max(int(matchable1.sum()), 1)
    if occluded1 is not None:
        reached = np.zeros(len(p2), bool)
        if known.any() and len(p2):
            hits = cdist(p2, truth[known]).min(axis=1) <= 3
            reached |= hits
        truly1, truly2 = ~matchable1, ~reached
        predicted = np.concatenate([occluded1, occluded2])
        actual = np.concatenate([truly1, truly2])
        tp = int((predicted & actual).sum())
        precision = tp / max(int(predicted.sum()), 1)
        recall = tp / max(int(actual.sum()), 1)
        row["occ_P"], row["occ_R"] = precision, recall
        row["occ_F1"] = 2 * precision * recall / max(precision + recall, 1e-12)
    return row


def visibility_maps(title, cases) -> str:
    """DAC's published occlusion map of image 1 (``PairResult.not_visible1``: OCCLUDED or
    OUT_OF_VIEW) and its own map (no winner inside the delta-sphere) against visibility
    (hidden by the occluding patch, or out of view), summed over ``cases``; kinds told apart:
    of the features rightly flagged, those whose state (OCCLUDED / OUT_OF_VIEW) is their kind.
    """
    from dac_ros.visibility import OUT_OF_VIEW

    counts = {"published": [0, 0, 0, 0], "DAC alone": [0, 0, 0, 0]}  # flagged, right, truth, kinds
    for case in cases:
        pair = match_images(case.gray1, case.gray2)
        p1 = pair.keypoints1.astype(np.float64)
        moved = cv2.perspectiveTransform(p1.reshape(1, -1, 2), case.motion)[0]
        h, w = case.gray2.shape
        out = (moved[:, 0] < 0) | (moved[:, 0] > w - 1) | (moved[:, 1] < 0) | (moved[:, 1] > h - 1)
        not_visible = ~np.all(np.isfinite(case.project(p1)), axis=1)
        for key, flagged in (("published", pair.not_visible1), ("DAC alone", pair.dac.occluded1)):
            right = flagged & not_visible
            said_out = pair.states1[right] == OUT_OF_VIEW
            c = counts[key]
            c[0] += int(flagged.sum())
            c[1] += int(right.sum())
            c[2] += int(not_visible.sum())
            c[3] += int((said_out == out[right]).sum())
    lines = [
        f"### {title}: occlusion map of image 1 against visibility (the occluding patch, or "
        "out of view), DAC defaults",
        "",
        "| map | flagged | precision | recall | kinds told apart |",
        "|---|---|---|---|---|",
    ]
    for key, (flagged, right, truth, kinds) in counts.items():
        told = f"{kinds / max(right, 1):.3f}" if key == "published" else "-"
        lines.append(
            f"| {key} | {flagged} | {right / max(flagged, 1):.3f} | {right / max(truth, 1):.3f} "
            f"| {told} |"
        )
    return "\n".join(lines)


def held_out_visibility_maps() -> str:
    """:func:`visibility_maps` on ``bench/wide.py``'s held-out pictures (no setting of the
    occlusion maps was chosen on them) under this benchmark's two warps, occluder and
    degradations, three pairs a picture each (their own seeded generator, so the other sets'
    pairs stay as they are).
    """
    rng = np.random.default_rng(0)
    images = list(gray_pictures(HELD_OUT_PICTURES).items())
    small = [warped_case(n, g, rng, (0, 5), (0.95, 1.05), 20) for n, g in images for _ in range(3)]
    large = [warped_case(n, g, rng, (15, 30), (0.8, 1.25), 20) for n, g in images for _ in range(3)]
    return "\n\n".join(
        [
            visibility_maps("Held-out pictures, consecutive-frame motion", small),
            visibility_maps("Held-out pictures, larger motion", large),
        ]
    )


def run_cases(cases, methods):
    """Mean scores per method over the cases, the median time per pair, per-scene means
    (``scenes``: name -> (correct, P@3)) and, for DAC, the fraction of converged runs.
    """
    table = {}
    for name, (method, shared) in methods.items():
        rows, times, converged, epochs = [], [], [], []
        for case in cases:
            method(case.gray1, case.gray2)  # warm (JIT, caches)
            start = time.perf_counter()
            out = method(case.gray1, case.gray2)
            times.append(1000 * (time.perf_counter() - start))
            rows.append(score(case, *out, shared_track=shared))
            if case.project_at_edges is not None:
                at_edges = score(replace(case, project=case.project_at_edges), *out)
                rows[-1]["p@3 at edges"] = at_edges["p@3"]
                rows[-1]["correct at edges"] = at_edges["correct"]
            if getattr(method, "last", None) is not None:
                converged.append(method.last.converged)
                epochs.append(method.last.epochs)
        merged = {k: float(np.mean([r[k] for r in rows])) for k in rows[0]}
        merged["matches"] = float(np.mean([r["matches"] for r in rows]))
        merged["ms"] = float(np.median(times))
        scenes = {}
        for case, row in zip(cases, rows):
            scenes.setdefault(case.name, []).append((row["correct"], row["p@3"]))
        merged["scenes"] = {k: tuple(np.mean(v, axis=0)) for k, v in scenes.items()}
        if converged:
            merged["converged"] = float(np.mean(converged))
            merged["epochs"] = float(np.median(epochs))
        table[name] = merged
        print(
            f"  {name}: P@3 {merged['p@3']:.3f}, correct {merged['correct']:.0f}, "
            f"{merged['ms']:.1f} ms",
            flush=True,
        )
    return table


def markdown(title, table):
    lines = [
        f"### {title}",
        "",
        "| method | matches | P@1 | P@3 | correct@3 | recall | occl. P | occl. R | occl. F1 | "
        "ms/pair | converged (epochs) |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, r in table.items():
        occ = (
            f"{r['occ_P']:.2f} | {r['occ_R']:.2f} | {r['occ_F1']:.2f}"
            if "occ_F1" in r
            else "— | — | —"
        )
        converged = f"{100 * r['converged']:.0f} % ({r['epochs']:.0f})" if "converged" in r else "—"
        lines.append(
            f"| {name} | {r['matches']:.0f} | {r['p@1']:.3f} | {r['p@3']:.3f} | "
            f"{r['correct']:.0f} | "
            f"{r['recall']:.2f} | {occ} | {r['ms']:.1f} | {converged} |"
        )
    return "\n".join(lines)


def edge_markdown(title, table):
    """Correct matches and P@3 by the benchmark's rule and read at depth edges
    (:data:`EDGE_PX`), per method.
    """
    lines = [
        f"### {title}: read at depth edges (a feature on a pixel without disparity takes "
        f"the nearest known one's within {EDGE_PX:g} px)",
        "",
        "| method | correct@3 | P@3 | P@3 where known (unknown not scored) "
        "| correct@3 at edges | P@3 at edges |",
        "|---|---|---|---|---|---|",
    ]
    for name, r in table.items():
        lines.append(
            f"| {name} | {r['correct']:.0f} | {r['p@3']:.3f} | {r['p@3 where known']:.3f} | "
            f"{r['correct at edges']:.0f} | {r['p@3 at edges']:.3f} |"
        )
    return "\n".join(lines)


def scene_markdown(title, table, methods, reference):
    """Correct matches and P@3 per scene for ``methods``, with each one's ratio to
    ``reference``'s correct count.
    """
    names = list(table[reference]["scenes"])
    lines = [
        f"### {title}: per scene (correct@3 / P@3; ratio of correct to {reference})",
        "",
        "| scene | " + " | ".join(methods) + " |",
        "|---|" + "---|" * len(methods),
    ]
    for scene in names:
        base = table[reference]["scenes"][scene][0]
        cells = []
        for method in methods:
            correct, precision = table[method]["scenes"][scene]
            cells.append(f"{correct:.0f} / {precision:.3f} ({correct / max(base, 1):.2f})")
        lines.append(f"| {scene} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def motion_sweep(images, rng) -> str:
    """The motion sweep (:data:`SWEEP`) on every natural image: DAC with its defaults, KLT and
    ORB at the same budget of 1000 features. Returns the Markdown table.
    """
    print("motion sweep ...")
    methods = {
        "DAC (default)": (dac_method({}), False),
        "DAC cold start, no rescue": (dac_method(PAPERS_START), False),
        "KLT (GFTT 1000 + LK, fwd-bwd)": (klt_method, True),
        "ORB(1000) + BF cross-check": (orb_method, False),
    }
    sweep = {}
    for translation, rotation in SWEEP:
        print(f" {translation} px / {rotation} deg")
        cases = [sweep_case(n, g, rng, translation, rotation) for n, g in images]
        sweep[f"{translation} px / {rotation} deg"] = run_cases(cases, methods)
    return steps_markdown(
        "Motion sweep (translation with rotation, one pair per natural image)",
        "motion",
        sweep,
        list(methods),
    )


def steps_markdown(title, step, tables, methods):
    """One row per step (``tables``: its label -> :func:`run_cases`'s table, in order): each
    method's mean correct matches (3 px) and P@3.
    """
    lines = [
        f"### {title}",
        "",
        f"| {step} | " + " | ".join(f"{m}: correct, P@3" for m in methods) + " |",
        "|---|" + "---|" * len(methods),
    ]
    for label, table in tables.items():
        cells = [f"{table[m]['correct']:.0f}, {table[m]['p@3']:.3f}" for m in methods]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def plots(results, out: Path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    for title, table in results.items():
        fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
        for name, r in table.items():
            ax1.plot(EPSILONS, [r[f"p@{e:g}"] for e in EPSILONS], marker="o", label=name)
            ax2.scatter(r["ms"], r["correct"], label=name)
            ax2.annotate(name, (r["ms"], r["correct"]), fontsize=7)
        ax1.set(
            xlabel="epsilon (px)",
            ylabel="precision",
            title=f"{title}: precision vs epsilon",
            ylim=(0, 1.02),
        )
        ax2.set(
            xlabel="time per pair (ms)",
            ylabel="correct matches (3 px)",
            xscale="log",
            title=f"{title}: correct matches vs time",
        )
        ax1.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(out / f"{title.split(':')[0].replace(' ', '_').lower()}.png", dpi=110)
        plt.close(fig)


def main(argv=None):
    parser = argparse.ArgumentParser()
    parser.add_argument("--out", type=Path, default=Path("out/quality"))
    parser.add_argument("--pairs", type=int, default=2, help="warps per natural image")
    parser.add_argument("--sweep-only", action="store_true", help="only the motion sweep")
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="a setting for every DAC method (repeatable)",
    )
    args = parser.parse_args(argv)
    import yaml

    DAC_DEFAULTS.update(
        {name: yaml.safe_load(value) for name, value in (item.split("=", 1) for item in args.set)}
    )
    if DAC_DEFAULTS:
        print(f"settings of every DAC method: {DAC_DEFAULTS}")
    args.out.mkdir(parents=True, exist_ok=True)
    cv2.setNumThreads(1)
    rng = np.random.default_rng(0)
    images = natural_images()
    small = [
        warped_case(n, g, rng, (0, 5), (0.95, 1.05), 20 * g.shape[1] / 640)
        for n, g in images + small_images()
        for _ in range(args.pairs)
    ]
    large = [
        warped_case(n, g, rng, (15, 30), (0.8, 1.25), 20)
        for n, g in images
        for _ in range(args.pairs)
    ]
    stereo = [stereo_case()]

    default = {}
    paper = {
        "attributes.names": list(PAPER_ATTRIBUTES),
        "attributes.coordinate_weight": 1.0,
        "dac.delta_initial": 0.0,
    }
    stereo_weights = {"attributes.coordinate_weight": 0.1}
    peers = {
        "ORB(1000) + BF cross-check": (orb_method, False),
        "SIFT + ratio 0.8": (sift_method, False),
        "KLT (GFTT 1000 + LK, fwd-bwd)": (klt_method, True),
    }

    def dac_family(extra):
        return {
            "DAC (default: x, y, patch)": (dac_method({**default, **extra}), False),
            "DAC without the coherence check (refine.coherence_px 0)": (
                dac_method({**default, "refine.coherence_px": 0.0, **extra}),
                False,
            ),
            "DAC cold start, no rescue (the paper's start)": (
                dac_method({**default, **PAPERS_START, **extra}),
                False,
            ),
            "DAC, paper's attribute list": (dac_method({**paper, **extra}), False),
            "mutual NN, same vectors": (vector_method({**default, **extra}, mutual_nearest), False),
            "optimal assignment, same vectors": (
                vector_method({**default, **extra}, optimal_assignment),
                False,
            ),
        }

    if args.sweep_only:
        text = motion_sweep(images, rng)
        (args.out / "quality_sweep.md").write_text(text + "\n")
        print(text)
        return
    results = {}
    print("consecutive-frame motion ...")
    # What DAC's verification is measured against: the track rescue's placements on the pair
    # (no DAC) and the same checked as a KLT front end would (a check's ms: the check alone).
    placements = {"alignment's placements alone (no DAC)": (alignment_method, True)} | {
        label: (method, True)
        for label, method in checked_methods(alignment_method, "placements").items()
    }
    other_detector = {
        "DAC on goodFeaturesToTrack's points (detector: good_features)": (
            dac_method({"detector": "good_features"}),
            False,
        )
    }
    refine_h = {
        "DAC + RANSAC homography (refinement, reported apart)": (
            dac_method({"refine.model": "homography"}),
            False,
        )
    }
    results["Consecutive-frame motion"] = run_cases(
        small, dac_family({}) | other_detector | refine_h | placements | peers
    )
    print("larger motion ...")
    results["Larger motion"] = run_cases(
        large,
        dac_family({})
        | {"DAC, coordinate weight 0.1": (dac_method({"attributes.coordinate_weight": 0.1}), False)}
        | other_detector
        | placements
        | peers,
    )
    print("motorcycle ...")
    results["Motorcycle stereo"] = run_cases(
        stereo,
        dac_family({})
        | {
            "DAC, coordinate weight 0.1": (dac_method(stereo_weights), False),
            "DAC, coordinate weight 0.1, delta 0.6/0.45": (
                dac_method({**stereo_weights, "dac.delta_initial": 0.6, "dac.delta_final": 0.45}),
                False,
            ),
            "DAC, no parallax correction": (dac_method({"prior.parallax": False}), False),
            **other_detector,
            "DAC + RANSAC fundamental (refinement, reported apart)": (
                dac_method({"refine.model": "fundamental"}),
                False,
            ),
        }
        | peers,
    )
    text = "\n\n".join(markdown(title, table) for title, table in results.items())
    text += "\n\n" + edge_markdown("Motorcycle stereo", results["Motorcycle stereo"])
    text += "\n\n" + scene_markdown(
        "Consecutive-frame motion",
        results["Consecutive-frame motion"],
        [
            "DAC (default: x, y, patch)",
            "mutual NN, same vectors",
            "ORB(1000) + BF cross-check",
            "KLT (GFTT 1000 + LK, fwd-bwd)",
        ],
        "KLT (GFTT 1000 + LK, fwd-bwd)",
    )
    text += "\n\n" + visibility_maps("Consecutive-frame motion", small)
    text += "\n\n" + visibility_maps("Larger motion", large)
    text += "\n\n" + held_out_visibility_maps()
    text += "\n\n" + motion_sweep(images, rng)
    text += "\n\n" + two_depths(images)
    text = TUNED_SCENES + "\n" + text
    (args.out / "quality.md").write_text(text + "\n")
    plots(results, args.out)
    print()
    print(text)
    print(f"\nwritten to {args.out}/ (quality.md and one PNG per data set)")


if __name__ == "__main__":
    main()
