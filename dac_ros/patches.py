"""Square neighbourhoods of a frame and their normalised cross-correlation: the check that
two places show the same surface (:mod:`dac_ros.parallax`, :mod:`dac_ros.visibility`).
"""

from __future__ import annotations

import cv2
import numpy as np

from .kernels.patch_halves import half_correlations_of

__all__ = [
    "PATCH_HALF",
    "aligned_under_linear",
    "correlation",
    "half_asymmetry",
    "half_correlations",
    "neighbourhoods",
    "samples",
]

#: The neighbourhoods compared: (2 PATCH_HALF + 1)^2 px.
PATCH_HALF = 6
#: Neighbourhoods sampled per cv2.remap call (its maps stay under 2^15 rows and columns).
_REMAP_CHUNK = 2000
#: :func:`aligned_under_linear`: Gauss-Newton steps at most, and the step (px) that ends them.
ALIGN_ITERATIONS = 6
ALIGN_TOLERANCE_PX = 0.02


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


def half_correlations(
    gray1: np.ndarray,
    first: np.ndarray,
    gray2: np.ndarray,
    second: np.ndarray,
    linear: np.ndarray | None = None,
    *,
    half: int = PATCH_HALF,
) -> np.ndarray:
    """(M, 4) :func:`correlation` of the neighbourhoods' left, right, top and bottom halves
    ((half + 1) x (2 half + 1) px each, the centre row or column shared), each less its own
    mean: at a depth edge the half on the feature's own surface still correlates where the
    other half shows a surface that moved otherwise (compiled:
    :func:`~dac_ros.kernels.patch_halves.half_correlations_of`).
    """
    first = np.asarray(first, np.float64).reshape(-1, 2)
    second = np.asarray(second, np.float64).reshape(-1, 2)
    side = 2 * half + 1
    if len(first) == 0:
        return np.zeros((0, 4))
    a = samples(gray1, first, half=half).reshape(-1, side, side)
    b = samples(gray2, second, linear, half=half).reshape(-1, side, side)
    return half_correlations_of(a, b)


def half_asymmetry(
    gray1: np.ndarray,
    first: np.ndarray,
    gray2: np.ndarray,
    second: np.ndarray,
    linear: np.ndarray | None = None,
    *,
    half: int = PATCH_HALF,
) -> np.ndarray:
    """(M,) how differently opposite halves correlate: ``max(|c_left - c_right|, |c_top -
    c_bottom|)`` of :func:`half_correlations`, in [0, 2]. Near 0 where both halves show one
    surface that moved as the match says, or one texture that matches as badly everywhere;
    large where one half moved with the match and the other did not: the neighbourhood
    straddles two surfaces that moved apart.
    """
    c = half_correlations(gray1, first, gray2, second, linear, half=half)
    return np.maximum(np.abs(c[:, 0] - c[:, 1]), np.abs(c[:, 2] - c[:, 3]))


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
    values = samples(gray, centres, linear, half=half)
    return values - values.mean(axis=1, keepdims=True)


def samples(
    image: np.ndarray,
    centres: np.ndarray,
    linear: np.ndarray | None = None,
    *,
    half: int = PATCH_HALF,
) -> np.ndarray:
    """(M, (2 half + 1)^2) float64: ``image`` (uint8 or float32) at ``centre + L (dx, dy)``
    as :func:`neighbourhoods` samples it, bilinear, the border replicated, mean kept.
    """
    side = 2 * half + 1
    offsets = np.arange(-half, half + 1, dtype=np.float32)
    dx = np.broadcast_to(offsets[None, :], (side, side))
    dy = np.broadcast_to(offsets[:, None], (side, side))
    source = np.ascontiguousarray(image)
    centres = np.asarray(centres, np.float64).reshape(-1, 2)
    if len(centres) == 0:
        return np.zeros((0, side * side))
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
        # one neighbourhood a row: OpenCV remaps a wide map in a third of a tall one's time
        sampled = cv2.remap(
            source,
            np.ascontiguousarray(map_x).reshape(len(part), side * side),
            np.ascontiguousarray(map_y).reshape(len(part), side * side),
            cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_REPLICATE,
        )
        chunks.append(sampled.reshape(len(part), -1).astype(np.float64))
    return np.concatenate(chunks)


def aligned_under_linear(
    gray1: np.ndarray,
    first: np.ndarray,
    gray2: np.ndarray,
    second: np.ndarray,
    linear: np.ndarray,
    *,
    half: int = PATCH_HALF,
    iterations: int = ALIGN_ITERATIONS,
) -> np.ndarray:
    """(M, 2) px: ``second`` moved to where ``gray2``'s neighbourhood, sampled through
    ``linear`` (M, 2, 2), best fits ``gray1``'s at ``first`` (each (M, 2) px): Lucas-Kanade
    on the translation alone with the local motion's linear part kept, free of gain and bias.

    Per iteration, with ``a`` the unit-norm mean-free neighbourhood of ``gray1``, ``b`` the
    mean-free one of ``gray2`` at ``x + L d`` and ``J = [b_x, b_y]`` its gradient's (mean-free),
    the Gauss-Newton step ``dx = (J^T J)^-1 J^T (|b| a - b)``. OpenCV's pyramidal LK moves
    an axis-aligned window, which under a rotation or a scale change leaves it pixels off.
    Where ``J^T J`` is singular (a flat neighbourhood) the point stays.
    """
    first = np.asarray(first, np.float64).reshape(-1, 2)
    position = np.asarray(second, np.float64).reshape(-1, 2).copy()
    if len(first) == 0:
        return position
    a = neighbourhoods(gray1, first, half=half)
    norm = np.linalg.norm(a, axis=1, keepdims=True)
    a = np.divide(a, norm, out=np.zeros_like(a), where=norm > 0)
    image = np.asarray(gray2, np.float32)
    linear = np.asarray(linear, np.float64).reshape(-1, 2, 2)
    # the image gradient from the sampled neighbourhood's: d b / d(dx, dy) = L^T grad I
    det = np.linalg.det(linear)
    invertible = np.abs(det) > 1e-6
    inverse_t = np.broadcast_to(np.eye(2), linear.shape).copy()
    inverse_t[invertible] = np.linalg.inv(linear[invertible]).transpose(0, 2, 1)
    side = 2 * half + 1
    active = np.arange(len(position))
    for _ in range(iterations):
        wide = samples(image, position[active], linear[active], half=half + 1)
        wide = wide.reshape(-1, side + 2, side + 2)
        b = wide[:, 1:-1, 1:-1].reshape(-1, side * side)
        du = ((wide[:, 1:-1, 2:] - wide[:, 1:-1, :-2]) / 2).reshape(-1, side * side)
        dv = ((wide[:, 2:, 1:-1] - wide[:, :-2, 1:-1]) / 2).reshape(-1, side * side)
        m = inverse_t[active]
        jx = m[:, 0, 0, None] * du + m[:, 0, 1, None] * dv
        jy = m[:, 1, 0, None] * du + m[:, 1, 1, None] * dv
        b = b - b.mean(axis=1, keepdims=True)
        jx -= jx.mean(axis=1, keepdims=True)
        jy -= jy.mean(axis=1, keepdims=True)
        r = np.linalg.norm(b, axis=1, keepdims=True) * a[active] - b
        hxx, hxy, hyy = (jx * jx).sum(1), (jx * jy).sum(1), (jy * jy).sum(1)
        ex, ey = (jx * r).sum(1), (jy * r).sum(1)
        det = hxx * hyy - hxy * hxy
        solvable = det > 1e-6 * np.maximum(hxx + hyy, 1e-12) ** 2
        safe = np.where(solvable, det, 1.0)
        step = np.where(
            solvable[:, None],
            np.column_stack([hyy * ex - hxy * ey, hxx * ey - hxy * ex]) / safe[:, None],
            0.0,
        )
        position[active] += step
        active = active[np.any(np.abs(step) >= ALIGN_TOLERANCE_PX, axis=1)]
        if not len(active):
            break
    return position
