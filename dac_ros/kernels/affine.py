"""Each point's affine fit of the motion of the matches around it (compiled), for
:func:`dac_ros.visibility.carried_positions`.

For a point p with k sites s_j that move by m_j (px), the weighted least-squares fit of

    m_j = B (s_j - p) + t,        B = A - I,

over the selected sites (weight w_j = 1), with a ridge R = diag(r_B, r_B, r_t) on the
unknowns X = [B^T; t^T] (3, 2):

    (D^T W D + R) X = D^T W M,     D_j = (s_j - p, 1),  M_j = m_j,

solved by Gaussian elimination with partial pivoting (as LAPACK's ``gesv``); then solved
again without the sites whose residual ``|D_j X - m_j|`` exceeds ``residual_px``, and those
are dropped once more after the second fit. The ridge on B keeps A the identity across a
direction that the sites do not span (a row of features); the one on t only keeps a point
without sites solvable (t = 0).
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["affine_fits"]


def affine_fits(
    offsets: np.ndarray,
    motions: np.ndarray,
    selected: np.ndarray,
    residual_px: float,
    ridge_linear: float,
    ridge_shift: float,
) -> tuple[np.ndarray, np.ndarray]:
    """The fits of the module docstring, one per point.

    Parameters
    ----------
    offsets : (P, k, 2) float
        ``s_j - p``, px, for each point's k sites (any value where not selected).
    motions : (P, k, 2) float
        ``m_j``, px.
    selected : (P, k) bool
        The sites the first fit takes.
    residual_px : float
        Sites further than this from a fit (px) leave the next.
    ridge_linear, ridge_shift : float
        r_B and r_t (> 0).

    Returns
    -------
    fit : (P, 3, 2) float64
        X = [(A - I)^T; t] per point (zero for a point without sites).
    count : (P,) int64
        The sites the second fit kept.
    """
    offsets = np.ascontiguousarray(offsets, np.float64)
    motions = np.ascontiguousarray(motions, np.float64)
    selected = np.ascontiguousarray(selected, np.bool_)
    if offsets.ndim != 3 or offsets.shape[2] != 2 or motions.shape != offsets.shape:
        raise ValueError(
            f"offsets and motions must be (P, k, 2) alike, got {offsets.shape}, {motions.shape}"
        )
    if selected.shape != offsets.shape[:2]:
        raise ValueError(f"selected must be {offsets.shape[:2]}, got {selected.shape}")
    if not (ridge_linear > 0 and ridge_shift > 0 and residual_px >= 0):
        raise ValueError("the ridges must be > 0 and residual_px >= 0")
    fit = np.zeros((offsets.shape[0], 3, 2))
    count = np.zeros(offsets.shape[0], np.int64)
    _affine_fits(
        offsets,
        motions,
        selected,
        float(residual_px) ** 2,
        float(ridge_linear),
        float(ridge_shift),
        fit,
        count,
    )
    return fit, count


@njit(cache=True, nogil=True)
def _affine_fits(offsets, motions, selected, limit2, ridge_linear, ridge_shift, fit, count):
    k = offsets.shape[1]
    weight = np.empty(k)
    normal = np.empty((3, 3))
    rhs = np.empty((3, 2))
    design = np.empty(3)
    for p in range(offsets.shape[0]):
        for j in range(k):
            weight[j] = 1.0 if selected[p, j] else 0.0
        for _ in range(2):
            normal[:, :] = 0.0
            rhs[:, :] = 0.0
            for j in range(k):
                if weight[j] == 0.0:
                    continue
                design[0], design[1], design[2] = offsets[p, j, 0], offsets[p, j, 1], 1.0
                for a in range(3):
                    for b in range(3):
                        normal[a, b] += design[a] * design[b]
                    rhs[a, 0] += design[a] * motions[p, j, 0]
                    rhs[a, 1] += design[a] * motions[p, j, 1]
            normal[0, 0] += ridge_linear
            normal[1, 1] += ridge_linear
            normal[2, 2] += ridge_shift
            _solve3(normal, rhs)  # rhs becomes X
            for j in range(k):
                if weight[j] == 0.0:
                    continue
                rx = offsets[p, j, 0] * rhs[0, 0] + offsets[p, j, 1] * rhs[1, 0] + rhs[2, 0]
                ry = offsets[p, j, 0] * rhs[0, 1] + offsets[p, j, 1] * rhs[1, 1] + rhs[2, 1]
                rx -= motions[p, j, 0]
                ry -= motions[p, j, 1]
                if not rx * rx + ry * ry <= limit2:
                    weight[j] = 0.0
        fit[p, :, :] = rhs
        kept = 0
        for j in range(k):
            if weight[j] != 0.0:
                kept += 1
        count[p] = kept


@njit(cache=True, nogil=True)
def _solve3(a, b):
    """Solve ``a x = b`` in place ((3, 3), (3, 2); x into b) by elimination with partial
    pivoting; ``a`` is overwritten.
    """
    for col in range(3):
        pivot = col
        for row in range(col + 1, 3):
            if abs(a[row, col]) > abs(a[pivot, col]):
                pivot = row
        if pivot != col:
            for c in range(3):
                a[col, c], a[pivot, c] = a[pivot, c], a[col, c]
            for c in range(2):
                b[col, c], b[pivot, c] = b[pivot, c], b[col, c]
        for row in range(col + 1, 3):
            factor = a[row, col] / a[col, col]
            for c in range(col, 3):
                a[row, c] -= factor * a[col, c]
            for c in range(2):
                b[row, c] -= factor * b[col, c]
    for col in range(2, -1, -1):
        for c in range(2):
            value = b[col, c]
            for j in range(col + 1, 3):
                value -= a[col, j] * b[j, c]
            b[col, c] = value / a[col, col]
