"""Square neighbourhoods of a frame and their normalised cross-correlation: the check that
two places show the same surface (:mod:`dac_ros.parallax`, :mod:`dac_ros.visibility`).
"""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["PATCH_HALF", "correlation", "neighbourhoods"]

#: The neighbourhoods compared: (2 PATCH_HALF + 1)^2 px.
PATCH_HALF = 6
#: Neighbourhoods sampled per cv2.remap call (its maps stay under 2^15 rows).
_REMAP_CHUNK = 2000


def correlation(
    gray1: np.ndarray,
    first: np.ndarray,
    gray2: np.ndarray,
    second: np.ndarray,
    linear: np.ndarray | None = None,
    *,
    half: int = PATCH_HALF,
) -> np.ndarray:
    """(M,) normalised cross-correlation, in [-1, 1], of ``gray1``'s neighbourhoods at
    ``first`` and ``gray2``'s at ``second`` ((M, 2) px each, (2 half + 1)^2 px, bilinear,
    the border replicated; the second sampled through ``linear`` (M, 2, 2) where given, the
    local motion's linear part): ``sum(a b) / sqrt(sum(a^2) sum(b^2))`` of the mean-free
    neighbourhoods ``a``, ``b``; 0 where either is flat.
    """
    first = np.asarray(first, np.float64).reshape(-1, 2)
    second = np.asarray(second, np.float64).reshape(-1, 2)
    if len(first) == 0:
        return np.zeros(0)
    a = neighbourhoods(gray1, first, half=half)
    b = neighbourhoods(gray2, second, linear, half=half)
    norms = np.sqrt((a * a).sum(axis=1) * (b * b).sum(axis=1))
    product = (a * b).sum(axis=1)
    return np.divide(product, norms, out=np.zeros(len(a)), where=norms > 0)


def neighbourhoods(
    gray: np.ndarray,
    centres: np.ndarray,
    linear: np.ndarray | None = None,
    *,
    half: int = PATCH_HALF,
) -> np.ndarray:
    """(M, (2 half + 1)^2) float64: ``gray`` around each of ``centres`` ((M, 2) px),
    bilinear, less each neighbourhood's mean; at ``centre + L (dx, dy)`` for the offsets
    ``(dx, dy)`` (each in -half .. half) with ``linear`` (M, 2, 2) L given (else L = I).
    """
    side = 2 * half + 1
    offsets = np.arange(-half, half + 1, dtype=np.float32)
    dx = np.broadcast_to(offsets[None, :], (side, side))
    dy = np.broadcast_to(offsets[:, None], (side, side))
    source = np.ascontiguousarray(gray)
    chunks = []
    for start in range(0, len(centres), _REMAP_CHUNK):
        part = centres[start : start + _REMAP_CHUNK].astype(np.float32)
        if linear is None:
            map_x = np.broadcast_to(part[:, 0, None, None] + dx, (len(part), side, side))
            map_y = np.broadcast_to(part[:, 1, None, None] + dy, (len(part), side, side))
        else:
            lin = np.asarray(linear[start : start + _REMAP_CHUNK], np.float32)
            map_x = part[:, 0, None, None] + lin[:, 0, 0, None, None] * dx
            map_x = map_x + lin[:, 0, 1, None, None] * dy
            map_y = part[:, 1, None, None] + lin[:, 1, 0, None, None] * dx
            map_y = map_y + lin[:, 1, 1, None, None] * dy
        sampled = cv2.remap(
            source,
            np.ascontiguousarray(map_x).reshape(-1, side),
            np.ascontiguousarray(map_y).reshape(-1, side),
            cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_REPLICATE,
        )
        chunks.append(sampled.reshape(len(part), -1).astype(np.float64))
    values = np.concatenate(chunks)
    return values - values.mean(axis=1, keepdims=True)
