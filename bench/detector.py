"""SUSAN speed and repeatability against OpenCV's detectors, same process, same images.

    .venv/bin/python bench/detector.py

Speed: a real 640x480 gray image, one OpenCV thread; medians over repeated runs of SUSAN
(full and quick, NMS, up to 500 features, and the pipeline's default), goodFeaturesToTrack(img,
500, 0.01, 7) and FAST, plus the attribute vectors for 500 features. Repeatability:
scikit-image's bundled images, each warped by known small homographies; a detection repeats if
one lies within 1.5 px of its warped position (only points whose warped position is inside the
image count). Every detector keeps its 500 strongest, so the rates compare at equal density.
"""

from __future__ import annotations

import cv2
import numpy as np

from dac_ros import susan
from dac_ros.attributes import PAPER_ATTRIBUTES, AttributeConfig, compute_attributes

from common import gray_pictures, homography_about_centre, timed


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
            t=10.0, **{**fixed, "subpixel": True}),
        "SUSAN auto t (2.75 x contrast), presmooth 2 px": susan_variant(nms=7, subpixel=False),
        "SUSAN auto t, presmooth 2 px, NMS 5x5": susan_variant(subpixel=False),
        "SUSAN auto t, presmooth 2 px, NMS 5x5, sub-pixel (default)": susan_variant(),
        "SUSAN default, cells of 80 px": susan_variant(cell_size=80.0),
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


def main():
    cv2.setNumThreads(1)
    images = gray_pictures(TEST_PICTURES)
    gray = images["camera"]
    print("## SUSAN speed, 640x480 (camera), one thread\n")
    gftt = median_ms(lambda: cv2.goodFeaturesToTrack(gray, 500, 0.01, 7))
    fast = cv2.FastFeatureDetector_create(threshold=20)
    rows = {
        "cv2.goodFeaturesToTrack(500, 0.01, 7)": gftt,
        "cv2.FAST(threshold 20)": median_ms(lambda: fast.detect(gray)),
        "SUSAN full, NMS 7x7, 500 features": median_ms(
            lambda: susan.detect(gray, max_features=500)
        ),
        "SUSAN quick, 500 features": median_ms(
            lambda: susan.detect(gray, mode="quick", max_features=500)
        ),
        "SUSAN full, presmooth 1 px, 500 features": median_ms(
            lambda: susan.detect(gray, max_features=500, presmooth=1.0)
        ),
        "SUSAN pipeline default (auto t, presmooth 2 px, sub-pixel, 1000 features)": median_ms(
            lambda: susan.SusanConfig().detect(gray)
        ),
        "SUSAN USAN area map only (OpenCV LUT)": median_ms(lambda: susan.usan_area(gray)),
        "SUSAN edges, 500 edgels": median_ms(
            lambda: susan.detect(gray, mode="edges", max_features=500)
        ),
    }
    features = susan.detect(gray, max_features=500)
    rows["attributes, paper's 14, 500 features"] = median_ms(
        lambda: compute_attributes(gray, features, AttributeConfig(names=PAPER_ATTRIBUTES))
    )
    rows["attributes, patch + x, y, 500 features"] = median_ms(
        lambda: compute_attributes(
            gray, features, AttributeConfig(names=("patch", "x", "y"), patch_step=3)
        )
    )
    print("| step | median ms | ratio to goodFeaturesToTrack |\n|---|---|---|")
    for name, ms in rows.items():
        print(f"| {name} | {ms:.2f} | {ms / gftt:.2f} |")
    print(
        f"\n## Repeatability under small homographies (rotation <= 5 deg, scale 0.95-1.05, "
        f"translation <= 15 px), {len(images)} images x 3 warps, 1.5 px\n"
    )
    print("| detector | repeatability % |\n|---|---|")
    for name, detect in detectors().items():
        print(f"| {name} | {repeatability(detect, images):.1f} |", flush=True)


if __name__ == "__main__":
    main()
