"""The normalised cross-correlation of two neighbourhoods' opposite halves (compiled), for
:func:`dac_ros.patches.half_correlations`.

For each pair of square neighbourhoods a, b ((2 h + 1)^2 samples) and each half H of n
samples (left: columns 0..h, right: h..2h, top: rows 0..h, bottom: h..2h; the centre row or
column in both), one pass gathers the sums and

    c_H = (n S_ab - S_a S_b) / sqrt((n S_aa - S_a^2) (n S_bb - S_b^2)),

the correlation of the mean-free halves; 0 where either half is flat. The samples the
pipeline passes are cv2.remap's of uint8 frames, integers, so every sum is exact in float64
and a flat half's variance exactly 0; of other samples a variance within
:data:`FLAT_RELATIVE` of ``n S_aa`` is rounding, and counts as flat.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["FLAT_RELATIVE", "half_correlations_of"]

#: A half whose ``n S_aa - S_a^2`` is at most this share of ``n S_aa`` is flat.
FLAT_RELATIVE = 1e-12


def half_correlations_of(first: np.ndarray, second: np.ndarray) -> np.ndarray:
    """(M, 4) float64 c_H of the module docstring (left, right, top, bottom) of ``first``
    and ``second`` (M, side, side) each, side = 2 h + 1 odd.

    Raises
    ------
    ValueError
        Arrays that are not (M, side, side) alike with side odd.
    """
    first = np.ascontiguousarray(first, np.float64)
    second = np.ascontiguousarray(second, np.float64)
    if (
        first.ndim != 3
        or first.shape != second.shape
        or first.shape[1] != first.shape[2]
        or first.shape[1] % 2 != 1
    ):
        raise ValueError(
            f"neighbourhoods must be (M, side, side) alike with side odd, got {first.shape} "
            f"and {second.shape}"
        )
    out = np.zeros((first.shape[0], 4))
    _half_correlations(first, second, out)
    return out


@njit(cache=True, nogil=True)
def _half_correlations(first, second, out):
    side = first.shape[1]
    half = side // 2
    n = float((half + 1) * side)
    # sums[k, q]: half k (left, right, top, bottom), quantity q (a, b, aa, bb, ab)
    sums = np.empty((4, 5))
    for m in range(first.shape[0]):
        sums[:, :] = 0.0
        for row in range(side):
            for column in range(side):
                a = first[m, row, column]
                b = second[m, row, column]
                values = (a, b, a * a, b * b, a * b)
                for q in range(5):
                    value = values[q]
                    if column <= half:
                        sums[0, q] += value
                    if column >= half:
                        sums[1, q] += value
                    if row <= half:
                        sums[2, q] += value
                    if row >= half:
                        sums[3, q] += value
        for k in range(4):
            covariance = n * sums[k, 4] - sums[k, 0] * sums[k, 1]
            var_a = n * sums[k, 2] - sums[k, 0] * sums[k, 0]
            var_b = n * sums[k, 3] - sums[k, 1] * sums[k, 1]
            flat_a = var_a <= FLAT_RELATIVE * n * sums[k, 2]
            flat_b = var_b <= FLAT_RELATIVE * n * sums[k, 3]
            if not flat_a and not flat_b:
                out[m, k] = min(1.0, max(-1.0, covariance / np.sqrt(var_a * var_b)))
            else:
                out[m, k] = 0.0
