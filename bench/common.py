"""Helpers shared by the benchmarks: timing, scikit-image test pictures, homographies."""

from __future__ import annotations

import time

import cv2
import numpy as np


def timed(fn, repeat: int = 11):
    """``(median ms, last result)`` of ``repeat`` calls of ``fn`` after one warm-up call."""
    fn()
    times, result = [], None
    for _ in range(repeat):
        start = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - start)
    return 1000 * float(np.median(times)), result


def interleaved_ms(functions: dict, repeat: int = 31) -> dict[str, float]:
    """Median ms of each of ``functions`` (name -> callable), run in turn ``repeat`` times
    after one warm-up call each, so that a busy moment of the machine hits all of them.
    """
    times = {name: [] for name in functions}
    for fn in functions.values():
        fn()
    for _ in range(repeat):
        for name, fn in functions.items():
            start = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - start)
    return {name: 1000 * float(np.median(values)) for name, values in times.items()}


def gray_pictures(names, size=(640, 480)) -> dict[str, np.ndarray]:
    """scikit-image's bundled pictures ``names``, gray uint8, resized to ``size`` (w, h)."""
    from skimage import data

    pictures = {}
    for name in names:
        image = getattr(data, name)()
        if image.ndim == 3:
            image = cv2.cvtColor(image[..., :3], cv2.COLOR_RGB2GRAY)
        pictures[name] = cv2.resize(image, size, interpolation=cv2.INTER_AREA)
    return pictures


def homography_about_centre(
    size, angle_deg: float, scale: float, tx: float, ty: float, px: float, py: float
) -> np.ndarray:
    """3x3 homography of a ``size`` = (w, h) image: rotation by ``angle_deg`` and scaling about
    the image centre, translation (tx, ty) px, perspective terms (px, py).
    """
    w, h = size
    a = np.deg2rad(angle_deg)
    centre = np.array([[1, 0, w / 2], [0, 1, h / 2], [0, 0, 1]])
    core = np.array(
        [
            [scale * np.cos(a), -scale * np.sin(a), tx],
            [scale * np.sin(a), scale * np.cos(a), ty],
            [px, py, 1],
        ]
    )
    return centre @ core @ np.linalg.inv(centre)


#: Pictures no setting was chosen on (bundled with scikit-image).
HELD_OUT_PICTURES = ("gravel", "coins", "clock", "hubble_deep_field", "retina", "moon")

#: What the report says of its scenes.
TUNED_SCENES = (
    "Scenes: tuned (the defaults and the tuned numbers were chosen on them: docs/design.md, "
    "Tuned numbers; bench/wide.py's held-out pictures and bench/forward.py's drive were not)."
)
