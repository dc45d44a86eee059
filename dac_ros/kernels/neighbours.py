"""The median of a vector field over each point's nearest sites (compiled).

For each query point q and the sites s_j (with vectors v_j), the k sites nearest to q within
``radius`` px, ties by index, give

    median_k(q) = (median_j v_j,x, median_j v_j,y)                       (per component)

as :func:`numpy.median` computes it (the mean of the middle two of an even count). Sites at
q itself (distance <= ``COINCIDENT_PX``) are left out when ``skip_coincident`` is set, so a
site's own vector does not vote on its neighbourhood. The sites are binned into square cells of
side ``radius`` first, so each point reads only the nine cells around it. The sites each
median took can be returned too (``with_sites``: the k nearest within ``radius``).
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["COINCIDENT_PX", "local_median"]

#: Sites this close to a query point (px) are the point itself.
COINCIDENT_PX = 1e-6


def local_median(
    points: np.ndarray,
    sites: np.ndarray,
    vectors: np.ndarray,
    neighbours: int,
    radius: float,
    skip_coincident: bool,
    with_sites: bool = False,
):
    """The component-wise median of ``vectors`` over each point's nearest sites.

    Parameters
    ----------
    points : (P, 2) float
        Query positions, px (a point with a nan has no neighbours).
    sites : (M, 2) float
        Where the vectors are known, px (finite).
    vectors : (M, 2) float
        The vector at each site.
    neighbours : int
        k, the most sites a median takes (>= 1).
    radius : float
        Sites further than this from the point (px) are not its neighbours.
    skip_coincident : bool
        Leave out sites within :data:`COINCIDENT_PX` of the point.
    with_sites : bool
        Also return the sites each median took.

    Returns
    -------
    median : (P, 2) float64
        Zero where a point has no neighbour.
    count : (P,) int64
        The neighbours each median took (0..k).
    nearest : (P, k) int64, with ``with_sites``
        Their indices into ``sites``, nearest first (ties by index), -1 after the first
        ``count``.
    """
    points = np.ascontiguousarray(points, np.float64).reshape(-1, 2)
    sites = np.ascontiguousarray(sites, np.float64).reshape(-1, 2)
    vectors = np.ascontiguousarray(vectors, np.float64).reshape(-1, 2)
    if len(sites) != len(vectors):
        raise ValueError(f"{len(sites)} sites but {len(vectors)} vectors")
    if not np.all(np.isfinite(sites)):
        raise ValueError("sites must be finite")
    if int(neighbours) < 1 or not radius >= 0:
        raise ValueError(f"need neighbours >= 1 and radius >= 0, got {neighbours}, {radius}")
    median = np.zeros((len(points), 2))
    count = np.zeros(len(points), np.int64)
    nearest = np.full((len(points), int(neighbours)), -1, np.int64)
    _local_median(
        points,
        sites,
        vectors,
        int(neighbours),
        float(radius),
        bool(skip_coincident),
        median,
        count,
        nearest,
    )
    return (median, count, nearest) if with_sites else (median, count)


@njit(cache=True, nogil=True)
def _local_median(points, sites, vectors, k, radius, skip_coincident, median, count, taken):
    if sites.shape[0] == 0:
        return
    # The sites sorted into square cells of side ``radius`` (counting sort): a point's
    # neighbours lie in its own cell and the eight around it.
    cell = max(radius, 1e-3)
    x0, y0 = sites[:, 0].min(), sites[:, 1].min()
    columns = int((sites[:, 0].max() - x0) / cell) + 1
    rows = int((sites[:, 1].max() - y0) / cell) + 1
    if columns * rows > 4 * sites.shape[0] + 64:  # sparse, far-flung sites: one cell
        cell, columns, rows = np.inf, 1, 1
    site_cell = np.empty(sites.shape[0], np.int64)
    starts = np.zeros(columns * rows + 1, np.int64)
    for s in range(sites.shape[0]):
        c = (
            0
            if columns == 1 and rows == 1
            else (int((sites[s, 1] - y0) / cell) * columns + int((sites[s, 0] - x0) / cell))
        )
        site_cell[s] = c
        starts[c + 1] += 1
    for c in range(columns * rows):
        starts[c + 1] += starts[c]
    order = np.empty(sites.shape[0], np.int64)
    filled = starts[:-1].copy()
    for s in range(sites.shape[0]):  # ascending s within a cell: ties go to the lower index
        order[filled[site_cell[s]]] = s
        filled[site_cell[s]] += 1

    nearest = np.empty(k, np.int64)
    nearest_d2 = np.empty(k)
    values = np.empty(k)
    limit = radius * radius
    coincident = COINCIDENT_PX * COINCIDENT_PX
    for p in range(points.shape[0]):
        x, y = points[p, 0], points[p, 1]
        if columns == 1 and rows == 1:
            c0, c1, r0, r1 = 0, 0, 0, 0
        else:
            gx, gy = np.floor((x - x0) / cell), np.floor((y - y0) / cell)
            if not (gx > -2 and gx < columns + 1 and gy > -2 and gy < rows + 1):
                continue  # (nan, or further than radius from every cell)
            c0, c1 = max(int(gx) - 1, 0), min(int(gx) + 1, columns - 1)
            r0, r1 = max(int(gy) - 1, 0), min(int(gy) + 1, rows - 1)
        found = 0
        for r in range(r0, r1 + 1):
            for c in range(c0, c1 + 1):
                for o in range(starts[r * columns + c], starts[r * columns + c + 1]):
                    s = order[o]
                    dx, dy = sites[s, 0] - x, sites[s, 1] - y
                    d2 = dx * dx + dy * dy
                    if not d2 <= limit or (skip_coincident and d2 <= coincident):  # (nan)
                        continue
                    if found == k and (
                        d2 > nearest_d2[k - 1] or (d2 == nearest_d2[k - 1] and s > nearest[k - 1])
                    ):
                        continue
                    slot = found if found < k else k - 1  # insertion into the k nearest
                    while slot > 0 and (
                        nearest_d2[slot - 1] > d2
                        or (nearest_d2[slot - 1] == d2 and nearest[slot - 1] > s)
                    ):
                        nearest_d2[slot] = nearest_d2[slot - 1]
                        nearest[slot] = nearest[slot - 1]
                        slot -= 1
                    nearest_d2[slot] = d2
                    nearest[slot] = s
                    if found < k:
                        found += 1
        count[p] = found
        for i in range(found):
            taken[p, i] = nearest[i]
        if found == 0:
            continue
        for axis in range(2):
            for i in range(found):  # insertion sort: k is a handful
                value = vectors[nearest[i], axis]
                j = i
                while j > 0 and values[j - 1] > value:
                    values[j] = values[j - 1]
                    j -= 1
                values[j] = value
            middle = found // 2
            if found % 2:
                median[p, axis] = values[middle]
            else:
                median[p, axis] = 0.5 * (values[middle - 1] + values[middle])
