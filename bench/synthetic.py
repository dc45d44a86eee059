"""The DAC paper's synthetic two-view protocol (sec. 3), shared by the Table 1 benchmark and tests.

Points P = (x, y, z) with x, y uniform in [-5, 5] and z in [3, 10] are translated by
k * [2, 3, 1] and rotated by k * 0.1 rad about [0, 0, 1]; both point sets are projected with a
pinhole camera of focal length ``focal`` px (image origin on the optical axis), and white
Gaussian noise of ``noise`` px is added to every image point. Correspondences are known:
point i of view 1 is point i of view 2; the second view is shuffled so indices carry nothing.
"""

from __future__ import annotations

import numpy as np


def synthetic_pair(n: int, seed: int, *, noise: float = 0.0, focal: float = 100.0,
                   motion: float = 1.0):
    """Return ``(pos1, pos2, truth)``: (n, 2) px image points of both views and ``truth[i]``,
    the index in view 2 of view 1's point i."""
    rng = np.random.default_rng(seed)
    points = np.column_stack([rng.uniform(-5, 5, n), rng.uniform(-5, 5, n), rng.uniform(3, 10, n)])
    angle = 0.1 * motion
    rotation = np.array([[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0],
                         [0, 0, 1]])
    moved = (points + motion * np.array([2.0, 3.0, 1.0])) @ rotation.T
    view1 = focal * points[:, :2] / points[:, 2:3]
    view2 = focal * moved[:, :2] / moved[:, 2:3]
    view1 = view1 + rng.normal(0, noise, view1.shape) if noise > 0 else view1
    view2 = view2 + rng.normal(0, noise, view2.shape) if noise > 0 else view2
    shuffle = rng.permutation(n)
    truth = np.empty(n, np.int64)
    truth[shuffle] = np.arange(n)
    return view1, view2[shuffle], truth


def correct_rate(matches: np.ndarray, truth: np.ndarray) -> float:
    """Fraction of all n points whose true correspondence is among the matches."""
    if len(matches) == 0:
        return 0.0
    return float(np.sum(truth[matches[:, 0]] == matches[:, 1]) / len(truth))
