"""Point-set matching baselines for the Table 1 benchmark: Nasrabadi & Choo's Hopfield network,
mutual nearest neighbour, the optimal assignment, and an affine oracle.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from scipy.optimize import linear_sum_assignment
from scipy.spatial.distance import cdist


def mutual_nearest(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(M, 2) pairs (i, j) where j is i's nearest neighbour in b and i is j's nearest in a."""
    if len(a) == 0 or len(b) == 0:
        return np.zeros((0, 2), np.int64)
    d = cdist(a, b)
    j = d.argmin(axis=1)
    i = d.argmin(axis=0)
    keep = np.flatnonzero(i[j] == np.arange(len(a)))
    return np.stack([keep, j[keep]], axis=1)


def optimal_assignment(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The one-to-one assignment minimising the summed Euclidean distances (Hungarian)."""
    rows, cols = linear_sum_assignment(cdist(a, b))
    return np.stack([rows, cols], axis=1)


def affine_oracle(a: np.ndarray, b: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Optimal assignment after the least-squares affine map a -> b fitted on the TRUE matches.

    Not a method: an upper reference for what a global 2-D motion model plus uniqueness can
    reach, so the residual parallax shows.
    """
    design = np.column_stack([a, np.ones(len(a))])
    affine, *_ = np.linalg.lstsq(design, b[truth], rcond=None)
    return optimal_assignment(design @ affine, b)


@njit(cache=True)
def _hopfield(p1, p2, lam, theta, order, max_sweeps):  # pragma: no cover
    n1, n2 = p1.shape[0], p2.shape[0]
    d1 = np.empty((n1, n1))
    d2 = np.empty((n2, n2))
    for i in range(n1):
        for j in range(n1):
            d1[i, j] = np.sqrt((p1[i, 0] - p1[j, 0]) ** 2 + (p1[i, 1] - p1[j, 1]) ** 2)
    for k in range(n2):
        for m in range(n2):
            d2[k, m] = np.sqrt((p2[k, 0] - p2[m, 0]) ** 2 + (p2[k, 1] - p2[m, 1]) ** 2)
    v = np.zeros((n1, n2), np.bool_)
    row = np.zeros(n1, np.int64)
    col = np.zeros(n2, np.int64)
    active_i = np.empty(n1 * n2, np.int64)
    active_k = np.empty(n1 * n2, np.int64)
    n_active = 0
    for sweep in range(max_sweeps):
        changed = 0
        for q in range(order.shape[0]):
            i = order[q] // n2
            k = order[q] % n2
            support = 0.0
            for a in range(n_active):
                j = active_i[a]
                m = active_k[a]
                if j == i or m == k:
                    continue
                # Compatibility of (i,k) with (j,m): rigidity of the intra-image distances plus
                # continuity of the vertical disparity, through 2 / (1 + e^(lam (X - theta))) - 1.
                x = abs(d1[i, j] - d2[k, m]) + abs((p2[k, 1] - p1[i, 1]) - (p2[m, 1] - p1[j, 1]))
                support += 2.0 / (1.0 + np.exp(min(lam * (x - theta), 50.0))) - 1.0
            own = 1 if v[i, k] else 0
            # Energy change of switching V_ik on, the others fixed:
            # dE = -support + (row others) + (column others) - 1; on when dE < 0.
            new = support - (row[i] - own) - (col[k] - own) + 1 > 0
            if new != v[i, k]:
                changed += 1
                v[i, k] = new
                if new:
                    row[i] += 1
                    col[k] += 1
                    active_i[n_active] = i
                    active_k[n_active] = k
                    n_active += 1
                else:
                    row[i] -= 1
                    col[k] -= 1
                    for a in range(n_active):
                        if active_i[a] == i and active_k[a] == k:
                            active_i[a] = active_i[n_active - 1]
                            active_k[a] = active_k[n_active - 1]
                            n_active -= 1
                            break
        if changed == 0:
            return v, sweep + 1
    return v, max_sweeps


def nasrabadi_choo(
    p1: np.ndarray,
    p2: np.ndarray,
    *,
    lam: float = 1.0,
    theta: float = 10.0,
    seed: int = 0,
    max_sweeps: int = 100,
):
    """Nasrabadi & Choo (IEEE TNN 3(1), 1992) Hopfield matching as the DAC paper configures it.

    Binary neurons V_ik (feature i of image 1 matches k of image 2) minimise
    ``E = -1/2 sum C_ikjl V_ik V_jl + 1/2 sum_i (1 - sum_k V_ik)^2 + 1/2 sum_k (1 - sum_i V_ik)^2``
    with asynchronous updates in a seeded random order until no neuron changes.
    ``C = 2 / (1 + exp(lam (X - theta))) - 1`` with ``X = |d_ij - d_kl|`` (2-D rigidity) plus
    the difference of the two pairs' vertical disparities (the DAC paper's addition), in
    pixels; lam = 1, theta = 10 as in the DAC paper. Returns (pairs, sweeps): rows and columns
    with exactly one active neuron give the matches.
    """
    order = np.random.default_rng(seed).permutation(len(p1) * len(p2))
    v, sweeps = _hopfield(
        np.asarray(p1, np.float64), np.asarray(p2, np.float64), lam, theta, order, max_sweeps
    )
    rows, cols = np.nonzero(v)
    single = (v.sum(axis=1)[rows] == 1) & (v.sum(axis=0)[cols] == 1)
    return np.stack([rows[single], cols[single]], axis=1), sweeps
