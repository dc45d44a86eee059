"""The detector's pre-smoothing, sigma 2 px on uint8 frames: OpenCV's Gaussian, bit for bit, in
half its time.

``cv2.GaussianBlur`` on uint8 images computes in fixed point: its separable kernel of
``2 * HALF_WIDTH + 1`` taps has integer weights ``w_i`` that sum to 256, and the result is

    out(x, y) = (sum_i sum_j w_i w_j I(x + i, y + j) + 2^15) >> 16          (exact integers)

with the image mirrored at its edges (``BORDER_REFLECT_101``: ``I(-k) = I(k)``). The weights
are read off OpenCV itself (:func:`fixed_point_weights`: a row impulse through
``cv2.GaussianBlur``), then the formula is checked against it on a random image; where either
step disagrees (another sigma's width, another OpenCV), :func:`gaussian_blur` uses
``cv2.GaussianBlur`` itself. Computed here as a vertical pass into uint16 (``sum_j w_j I`` <=
255 * 256) and a horizontal one in uint32 (<= 255 * 2^16), both loops over contiguous rows that
LLVM vectorises; the 13 taps are written out, since a loop over them does not vectorise.
"""

from __future__ import annotations

from functools import lru_cache

import cv2
import numpy as np
from numba import config, njit

__all__ = ["HALF_WIDTH", "fixed_point_weights", "gaussian_blur"]

#: Taps each side of the centre of the kernels computed here (13 taps: OpenCV's width for
#: sigma 2 on uint8, ``round(6 sigma + 1) | 1``).
HALF_WIDTH = 6


def _opencv_blur(gray: np.ndarray, sigma: float) -> np.ndarray:
    return cv2.GaussianBlur(gray, (0, 0), sigma, borderType=cv2.BORDER_REFLECT_101)


@lru_cache(maxsize=8)
def fixed_point_weights(sigma: float) -> np.ndarray | None:
    """OpenCV's integer weights (2 HALF_WIDTH + 1,) uint16 for ``sigma`` (px), or None where
    its kernel has another width or the fixed-point formula above does not reproduce
    ``cv2.GaussianBlur`` (checked on a random 37 x 53 image and a flat one).

    A one-row image holding 255 at one pixel gives ``w_i`` itself, for ``w_i <= 128``: the
    vertical pass of a one-row image sums the weights (256), so each output pixel is
    ``(w_i * 255 * 256 + 2^15) >> 16``, which rounds to ``w_i``.
    """
    width = 4 * HALF_WIDTH + 1
    impulse = np.zeros((1, width), np.uint8)
    impulse[0, width // 2] = 255
    response = _opencv_blur(impulse, sigma)[0].astype(np.int64)
    weights = response[width // 2 - HALF_WIDTH : width // 2 + HALF_WIDTH + 1]
    if (
        response.sum() != weights.sum()  # a wider kernel
        or weights.sum() != 256
        or weights.max() > 128
        or np.any(weights != weights[::-1])
    ):
        return None
    weights = weights.astype(np.uint16)
    rng = np.random.default_rng(0)
    for probe in (rng.integers(0, 256, (37, 53), dtype=np.uint8), np.full((19, 23), 255, np.uint8)):
        if not np.array_equal(_blur_13(probe, weights), _opencv_blur(probe, sigma)):
            return None
    return weights


def gaussian_blur(gray: np.ndarray, sigma: float) -> np.ndarray:
    """``cv2.GaussianBlur(gray, (0, 0), sigma, borderType=cv2.BORDER_REFLECT_101)`` of an
    (H, W) uint8 C-contiguous image, the same uint8 values; computed here where
    :func:`fixed_point_weights` has weights for ``sigma`` and the image is at least 2
    HALF_WIDTH + 1 px each way, by OpenCV otherwise.
    """
    weights = fixed_point_weights(float(sigma))
    if weights is None or min(gray.shape) <= 2 * HALF_WIDTH or config.DISABLE_JIT:
        return _opencv_blur(gray, sigma)  # (without the JIT, the passes would take seconds)
    return _blur_13(gray, weights)


def _blur_13(gray: np.ndarray, weights: np.ndarray) -> np.ndarray:
    h, w = gray.shape
    columns = np.empty((h, w), np.uint16)
    _vertical_pass(gray, weights, columns)
    out = np.empty((h, w), np.uint8)
    _horizontal_pass(columns, weights, out, np.empty(w + 2 * HALF_WIDTH, np.uint16))
    return out


@njit(cache=True, nogil=True)
def _vertical_pass(gray, weights, columns):  # pragma: no cover
    """``columns(x, y) = sum_j w_j I(x, y + j)``, rows mirrored at the top and bottom (the
    image has more than HALF_WIDTH rows).
    """
    h, w = gray.shape
    r = HALF_WIDTH
    for y in range(h):
        centre = np.uint16(weights[r])
        row = gray[y]
        out = columns[y]
        for x in range(w):
            out[x] = np.uint16(centre * np.uint16(row[x]))
        for k in range(1, r + 1):
            above = y - k if y >= k else k - y
            below = y + k if y + k < h else 2 * (h - 1) - y - k
            weight = np.uint16(weights[r + k])
            first, second = gray[above], gray[below]
            for x in range(w):
                out[x] = np.uint16(
                    out[x] + weight * np.uint16(np.uint16(first[x]) + np.uint16(second[x]))
                )


@njit(cache=True, nogil=True)
def _horizontal_pass(columns, weights, out, padded):  # pragma: no cover
    """``out(x, y) = (sum_i w_i columns(x + i, y) + 2^15) >> 16``, each row mirrored into
    ``padded`` (W + 2 HALF_WIDTH,) first (the image has more than HALF_WIDTH columns).
    """
    h, w = columns.shape
    r = HALF_WIDTH
    w0, w1, w2, w3 = (
        np.uint32(weights[r]),
        np.uint32(weights[r + 1]),
        np.uint32(weights[r + 2]),
        np.uint32(weights[r + 3]),
    )
    w4, w5, w6 = np.uint32(weights[r + 4]), np.uint32(weights[r + 5]), np.uint32(weights[r + 6])
    half = np.uint32(1 << 15)
    for y in range(h):
        row = columns[y]
        for x in range(w):
            padded[r + x] = row[x]
        for k in range(1, r + 1):
            padded[r - k] = row[k]
            padded[r + w - 1 + k] = row[w - 1 - k]
        p = padded
        target = out[y]
        for x in range(w):
            total = (
                w0 * np.uint32(p[x + 6])
                + w1 * (np.uint32(p[x + 5]) + np.uint32(p[x + 7]))
                + w2 * (np.uint32(p[x + 4]) + np.uint32(p[x + 8]))
                + w3 * (np.uint32(p[x + 3]) + np.uint32(p[x + 9]))
                + w4 * (np.uint32(p[x + 2]) + np.uint32(p[x + 10]))
                + w5 * (np.uint32(p[x + 1]) + np.uint32(p[x + 11]))
                + w6 * (np.uint32(p[x]) + np.uint32(p[x + 12]))
            )
            target[x] = np.uint8((total + half) >> np.uint32(16))
