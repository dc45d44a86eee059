"""SUSAN speed and repeatability against OpenCV's detectors, same process, same images.

    .venv/bin/python bench/detector.py

Speed: four real 640x480 gray pictures, one OpenCV thread; medians of interleaved runs of the
pipeline's default SUSAN, the reference settings, goodFeaturesToTrack(1000 and 500, 0.01, 7)
and FAST, ratios to goodFeaturesToTrack(1000) on the same frame; the corner map of both
kernels (vector and scalar: equal maps) in ns per pixel; the attribute vectors. Repeatability:
scikit-image's bundled images, each warped by known small homographies; a detection repeats if
one lies within 1.5 px of its warped position (only points whose warped position is inside the
image count). Every detector keeps its 500 strongest, so the rates compare at equal density.
The process keeps the memory it frees, as dac_node does (:func:`dac_ros.heap.keep_freed_memory`;
measured in one run, it took SUSAN's default from 4.83 to 3.13 ms and
goodFeaturesToTrack(1000) from 3.66 to 2.83 ms on camera).
"""

from __future__ import annotations

import cv2
import numpy as np

from dac_ros import susan
from dac_ros.attributes import PAPER_ATTRIBUTES, AttributeConfig, compute_attributes
from dac_ros.heap import keep_freed_memory

from common import gray_pictures, homography_about_centre, interleaved_ms, timed


def median_ms(fn, repeat=31):
    return timed(fn, repeat)[0]


TEST_PICTURES = ("camera", "astronaut", "coffee", "chelsea", "rocket", "brick", "grass", "gravel")


def detectors():
    """Detectors of the repeatability table, 500 features each; SUSAN variants first."""
    fast = cv2.FastFeatureDetector_create(threshold=20, nonmaxSuppression=True)

    def strongest(keypoints, n=500):
        keypoints = sorted(keypoints, key=lambda k: -k.response)[:n]
        return np.array([k.pt for k in keypoints], np.float32).reshape(-1, 2)

    def susan_variant(**changes):
        config = susan.SusanConfig(**{"max_features": 500, **changes})
        return lambda g: config.detect(g).xy

    fixed = {"auto_threshold": 0.0, "subpixel": False, "nms": 7}  # the previous pipeline's
    return {
        "SUSAN reference (t 20, NMS 7x7, no presmooth)": susan_variant(presmooth=0.0, **fixed),
        "SUSAN t 20, presmooth 1 px (previous default)": susan_variant(presmooth=1.0, **fixed),
        "SUSAN quick, t 20, presmooth 1 px": susan_variant(mode="quick", presmooth=1.0, **fixed),
        "SUSAN t 20, presmooth 2 px": susan_variant(**fixed),
        "SUSAN t 10, presmooth 1 px": susan_variant(t=10.0, presmooth=1.0, **fixed),
        "SUSAN t 10, presmooth 2 px": susan_variant(t=10.0, **fixed),
        "SUSAN t 10, presmooth 3 px": susan_variant(t=10.0, presmooth=3.0, **fixed),
        "SUSAN t 10, presmooth 2 px, NMS 5x5": susan_variant(t=10.0, **{**fixed, "nms": 5}),
        "SUSAN t 10, presmooth 2 px, sub-pixel": susan_variant(
            t=10.0, **{**fixed, "subpixel": True}
        ),
        "SUSAN auto t (2.75 x contrast), presmooth 2 px": susan_variant(nms=7, subpixel=False),
        "SUSAN auto t, presmooth 2 px, NMS 5x5": susan_variant(subpixel=False),
        "SUSAN auto t, presmooth 2 px, NMS 5x5, sub-pixel (default)": susan_variant(),
        "SUSAN default, min distance 7 px": susan_variant(min_distance=7.0),
        "goodFeaturesToTrack": lambda g: cv2.goodFeaturesToTrack(g, 500, 0.01, 7).reshape(-1, 2),
        "FAST (500 strongest)": lambda g: strongest(fast.detect(g)),
    }


def random_homography(rng, size):
    """A small camera motion: +-5 deg, scale +-5 %, +-15 px, slight perspective."""
    angle, scale = rng.uniform(-5, 5), rng.uniform(0.95, 1.05)
    tx, ty = rng.uniform(-15, 15, 2)
    return homography_about_centre(
        size, angle, scale, tx, ty, rng.uniform(-2e-5, 2e-5), rng.uniform(-2e-5, 2e-5)
    )


def repeatability(detect, images, warps=3, seed=0):
    rng = np.random.default_rng(seed)
    rates = []
    for gray in images.values():
        h, w = gray.shape
        base = detect(gray)
        for _ in range(warps):
            homography = random_homography(rng, (w, h))
            warped = cv2.warpPerspective(gray, homography, (w, h), flags=cv2.INTER_LINEAR)
            found = detect(warped)
            moved = cv2.perspectiveTransform(base.reshape(1, -1, 2).astype(np.float64), homography)[
                0
            ]
            inside = (
                (moved[:, 0] >= 8)
                & (moved[:, 0] < w - 8)
                & (moved[:, 1] >= 8)
                & (moved[:, 1] < h - 8)
            )
            if not inside.any() or len(found) == 0:
                rates.append(0.0)
                continue
            d = np.linalg.norm(moved[inside][:, None] - found[None], axis=2).min(axis=1)
            rates.append(float((d <= 1.5).mean()))
    return 100 * np.mean(rates)


def speed_table(images, pictures=("camera", "astronaut", "brick", "grass")):
    """Detector times per 640x480 frame, interleaved per picture, with ratios to
    goodFeaturesToTrack(1000) (DAC's budget) on the same frame.
    """
    fast = cv2.FastFeatureDetector_create(threshold=20)
    default = susan.SusanConfig()
    reference = susan.SusanConfig.reference()
    rows: dict[str, list[float]] = {}
    maps: dict[str, list[float]] = {}
    for name in pictures:
        gray = images[name]
        smoothed = default.presmoothed(gray)
        t = default.threshold_for(smoothed, presmoothed=True)
        ms = interleaved_ms(
            {
                "cv2.goodFeaturesToTrack(1000, 0.01, 7)": lambda: cv2.goodFeaturesToTrack(
                    gray, 1000, 0.01, 7
                ),
                "cv2.goodFeaturesToTrack(500, 0.01, 7)": lambda: cv2.goodFeaturesToTrack(
                    gray, 500, 0.01, 7
                ),
                "cv2.FAST(threshold 20)": lambda: fast.detect(gray),
                "SUSAN default (presmooth 2 px, auto t, NMS 5x5, sub-pixel, 1000)": lambda: (
                    default.detect(gray)
                ),
                "SUSAN reference (t 20, NMS 7x7, every corner)": lambda: reference.detect(gray),
                "SUSAN quick, t 20, 500 features": lambda: susan.susan_features(
                    gray, mode="quick", max_features=500
                ),
                "map, vector kernel": lambda: susan.corner_response(smoothed, t, kernel="vector"),
                "map, scalar kernel": lambda: susan.corner_response(smoothed, t, kernel="scalar"),
            }
        )
        for key, value in ms.items():
            (maps if key.startswith("map") else rows).setdefault(key, []).append(value)
        maps.setdefault("threshold t", []).append(t)
    gftt = np.array(rows["cv2.goodFeaturesToTrack(1000, 0.01, 7)"])
    header = " | ".join(pictures)
    print(f"| detector | ms: {header} | / goodFeaturesToTrack(1000): {header} |")
    print("|---|" + "---|" * (2 * len(pictures)))
    for key, values in rows.items():
        ratios = np.array(values) / gftt
        print(
            f"| {key} | "
            + " | ".join(f"{v:.2f}" for v in values)
            + " | "
            + " | ".join(f"{r:.2f}" for r in ratios)
            + " |"
        )
    h, w = images[pictures[0]].shape
    pixels = (h - 10) * (w - 10)  # the full test's border is 5 px
    print(
        "\nThe corner map of the default (pre-smoothed frame, its automatic t), both kernels "
        "(equal maps): ns per pixel, and mask reads per ns (37 per pixel: the mask's "
        "pixels, each read once, is the floor of work per pixel).\n"
    )
    print(f"| kernel | {header} |\n|---|" + "---|" * len(pictures))
    print("| threshold t | " + " | ".join(f"{t:.1f}" for t in maps["threshold t"]) + " |")
    for key in ("map, vector kernel", "map, scalar kernel"):
        ns = np.array(maps[key]) * 1e6 / pixels
        print(f"| {key}: ns per pixel | " + " | ".join(f"{v:.2f}" for v in ns) + " |")
        print(f"| {key}: mask reads per ns | " + " | ".join(f"{37 / v:.1f}" for v in ns) + " |")


def main():
    cv2.setNumThreads(1)
    kept = keep_freed_memory()
    images = gray_pictures(TEST_PICTURES)
    print("## SUSAN speed, 640x480, one thread, interleaved runs (31 each), median ms\n")
    print(f"malloc keeps freed memory, as in dac_node (dac_ros.heap): {kept}\n")
    speed_table(images)
    gray = images["camera"]
    features = susan.susan_features(gray, max_features=500)
    rows = {
        "SUSAN USAN area map only (OpenCV LUT)": median_ms(lambda: susan.usan_area(gray)),
        "SUSAN edges, 500 edgels": median_ms(
            lambda: susan.susan_features(gray, mode="edges", max_features=500)
        ),
        "attributes, paper's 14, 500 features": median_ms(
            lambda: compute_attributes(gray, features, AttributeConfig(names=PAPER_ATTRIBUTES))
        ),
        "attributes, patch + x, y, 500 features": median_ms(
            lambda: compute_attributes(
                gray, features, AttributeConfig(names=("patch", "x", "y"), patch_step=3)
            )
        ),
    }
    print("\n## Other steps, camera\n\n| step | median ms |\n|---|---|")
    for name, ms in rows.items():
        print(f"| {name} | {ms:.2f} |")
    print(
        f"\n## Repeatability under small homographies (rotation <= 5 deg, scale 0.95-1.05, "
        f"translation <= 15 px), {len(images)} images x 3 warps, 1.5 px\n"
    )
    print("| detector | repeatability % |\n|---|---|")
    for name, detect in detectors().items():
        print(f"| {name} | {repeatability(detect, images):.1f} |", flush=True)


if __name__ == "__main__":
    main()
