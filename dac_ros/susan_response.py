"""SUSAN's response maps and their maxima, as the reference program computes them.

S. M. Smith and J. M. Brady, "SUSAN -- a new approach to low level image processing",
IJCV 23(1):45-78, 1997; the reference program susan2l.c. A *response* function computes the
map (:func:`corner_response`, :func:`edge_response`), a *selection* step does non-maximum
suppression and returns the points (:func:`corner_peaks`, :func:`edge_points`).
:mod:`dac_ros.susan` composes them into the detector.

Brightness similarities are stored, as in the reference, as
``c = trunc(100 * exp(-((I - I0) / t) ** 6))`` (so c in 0..100 and the USAN area n of the
37-pixel mask, nucleus included, is at most ``n_max = 3700``).
"""

from __future__ import annotations

import cv2
import numpy as np

from .budget import BLOCK, blocks, check
from .kernels import usan_vector
from .kernels.susan_kernels import (
    MASK_OFFSETS,
    RING,
    areas_below,
    corner_points,
    corner_responses,
    local_maxima,
    thin_edges,
    usan_moments,
)
from .kernels.usan_vector import LANES

__all__ = [
    "CORNER_G",
    "EDGE_G",
    "MASK_OFFSETS",
    "N_MAX",
    "brightness_lut",
    "check_gray",
    "corner_candidates",
    "corner_map",
    "corner_peaks",
    "corner_response",
    "edge_points",
    "edge_response",
    "mask_similarities",
    "offsets_for",
    "usan_area",
    "usan_moments_at",
]

N_MAX = 100 * len(MASK_OFFSETS)  # 3700


CORNER_G = N_MAX // 2  # 1850, reference `max_no_corners`


EDGE_G = 2650  # reference `max_no_edges` (~0.716 n_max)


def brightness_lut(t: float) -> np.ndarray:
    """``c(k) = trunc(100 * exp(-(k / t)**6))`` for ``k = |I - I0|`` in 0..255, uint8.

    The reference indexes a table over signed differences -256..256; it is symmetric, so the
    absolute difference gives the same values.
    """
    if not t > 0:
        raise ValueError(f"brightness threshold t must be > 0, got {t!r}")
    k = np.arange(256, dtype=np.float32) / np.float32(t)
    return (np.float32(100.0) * np.exp(-(k**6))).astype(np.uint8)


def check_gray(gray: object) -> np.ndarray:
    """``gray`` as a C-contiguous array, if it is an (H, W) uint8 numpy array; else ValueError."""
    if not isinstance(gray, np.ndarray):
        raise ValueError(f"gray must be a numpy array, got {type(gray).__name__}")
    if gray.ndim != 2:
        raise ValueError(f"gray must be a 2-D (H, W) array, got shape {gray.shape}")
    if gray.dtype != np.uint8:
        raise ValueError(f"gray must have dtype uint8, got {gray.dtype}")
    return np.ascontiguousarray(gray)


def usan_area(gray: np.ndarray, t: float = 20) -> np.ndarray:
    """USAN area ``n(r0) = sum over the 37-pixel mask of c(I(r) - I(r0))`` (Smith & Brady eq.
    2 with the smooth similarity c of eq. 4, as the reference's look-up table).

    Parameters
    ----------
    gray : (H, W) uint8
    t : float
        Brightness difference threshold, grey levels.

    Returns
    -------
    (H, W) uint16
        USAN area in reference units (100 = one pixel, nucleus included). Values within 3 px
        of the border use replicated border pixels and are not used by the detectors, which
        keep the reference's borders.
    """
    gray = check_gray(gray)
    lut = brightness_lut(t)
    h, w = gray.shape
    padded = cv2.copyMakeBorder(gray, 3, 3, 3, 3, cv2.BORDER_REPLICATE)
    area = np.full((h, w), 100, np.uint16)
    for dx, dy in RING:
        shifted = padded[3 + dy : 3 + dy + h, 3 + dx : 3 + dx + w]
        similarity = cv2.LUT(cv2.absdiff(gray, shifted), lut)
        cv2.add(area, similarity, dst=area, dtype=cv2.CV_16U)
    return area


def mask_similarities(
    gray: np.ndarray,
    rows: np.ndarray,
    cols: np.ndarray,
    lut: np.ndarray,
    offsets: np.ndarray = RING,
) -> np.ndarray:
    """(K, len(offsets)) int32 similarities c between each nucleus and its mask pixels."""
    nucleus = gray[rows, cols].astype(np.int16)
    ring = gray[rows[:, None] + offsets[:, 1], cols[:, None] + offsets[:, 0]].astype(np.int16)
    return lut[np.abs(ring - nucleus[:, None])].astype(np.int32)


def usan_moments_at(
    gray: np.ndarray, rows: np.ndarray, cols: np.ndarray, lut: np.ndarray
) -> np.ndarray:
    """:func:`usan_moments` after checking that the mask stays inside the image."""
    h, w = gray.shape
    if len(rows) and (
        rows.min() < 3 or rows.max() >= h - 3 or cols.min() < 3 or cols.max() >= w - 3
    ):
        raise ValueError("USAN moments need points at least 3 px inside the image")
    return usan_moments(
        gray, lut, np.ascontiguousarray(rows, np.int64), np.ascontiguousarray(cols, np.int64)
    )


def offsets_for(width: int, offsets: np.ndarray) -> np.ndarray:
    """Linear offsets ``dy * width + dx`` of mask offsets in a row-major image of that width."""
    return (offsets[:, 1] * width + offsets[:, 0]).astype(np.int64)


def corner_candidates(gray: np.ndarray, lut: np.ndarray, g: float, border: int) -> np.ndarray:
    """Flat indices of pixels that can have ``n < g``; the others are skipped exactly.

    If every mask pixel is within k of the nucleus, ``n >= 100 + 36 c(k)``. With ``k0`` the
    largest k for which that bound reaches g, a pixel whose mask holds no difference above k0
    (checked with a 7x7 circular max/min filter) cannot be a candidate.
    """
    h, w = gray.shape
    bound = 100 + 36 * lut.astype(np.int64)
    flat_enough = np.nonzero(bound >= g)[0]
    mask = np.zeros((h, w), bool)
    inner = (slice(border, h - border), slice(border, w - border))
    if flat_enough.size == 0:
        mask[inner] = True
    else:
        k0 = int(flat_enough.max())
        low = cv2.erode(gray, _MASK_KERNEL)
        high = cv2.dilate(gray, _MASK_KERNEL)
        spread = cv2.max(cv2.subtract(high, gray), cv2.subtract(gray, low))
        mask[inner] = spread[inner] > k0
    return np.flatnonzero(mask)


_MASK_KERNEL = np.zeros((7, 7), np.uint8)
_MASK_KERNEL[MASK_OFFSETS[:, 1] + 3, MASK_OFFSETS[:, 0] + 3] = 1


def corner_response(
    gray: np.ndarray,
    t: float = 20,
    g: float = CORNER_G,
    *,
    mode: str = "full",
    deadline: float | None = None,
    kernel: str = "auto",
) -> np.ndarray:
    """SUSAN corner response ``R = g - n`` where ``n < g`` (Smith & Brady eq. 3), else 0.

    Parameters
    ----------
    gray : (H, W) uint8
    t : float
        Brightness difference threshold (reference default 20).
    g : float
        Geometric threshold in reference units (default n_max / 2 = 1850).
    mode : {"full", "quick"}
        "full" applies the reference's false-positive tests: the USAN centroid must lie more
        than 1/sqrt(2) px from the nucleus (``x^2 + y^2 > n^2 / 2`` with ``x = sum c dx``) and
        the three pixels stepped from the nucleus towards the centroid must belong to the
        USAN (sum of their c > 290). Border 5 px. "quick" skips both tests (Smith's
        recommendation for tracking), border 7 px.

    deadline : float, optional
        ``time.perf_counter()`` value; checked between blocks of candidates or rows
        (:func:`dac_ros.budget.blocks`), raising :class:`~dac_ros.budget.OverBudget`.
    kernel : {"auto", "vector", "scalar"}
        How the map is computed; every choice gives the same map. "scalar": the reference's
        loop, one candidate pixel at a time (:func:`corner_candidates` skips the pixels that cannot
        reach n < g). "vector": :mod:`dac_ros.kernels.usan_vector`, 64 pixels at a time (images at
        least 64 + 2 x border px wide). "auto": the vector kernel where it applies and it
        can look the similarity up (an x86 CPU, t up to about 24) or the brightness table has
        at most :data:`~dac_ros.kernels.usan_vector.MAX_STEPS` steps (t up to 20), else the
        scalar one.

    Returns
    -------
    (H, W) int32 response map, 0 where there is no corner candidate.
    """
    return corner_map(gray, t, g, mode, deadline, kernel)[0]


def corner_map(
    gray: np.ndarray,
    t: float,
    g: float,
    mode: str,
    deadline: float | None,
    kernel: str,
) -> tuple[np.ndarray, np.ndarray, tuple[np.ndarray, np.ndarray] | None]:
    """:func:`corner_response`'s map, the flat indices of its nonzero pixels in raster order
    (int64), which both kernels know without reading the map again, and from the vector
    kernel its centroid moment maps ``(sum c dx, sum c dy)``, (H, W) int16 each, valid where
    the map is nonzero (the scalar kernel keeps none: None).
    """
    gray = check_gray(gray)
    if mode not in ("full", "quick"):
        raise ValueError(f"corner mode must be 'full' or 'quick', got {mode!r}")
    if kernel not in ("auto", "vector", "scalar"):
        raise ValueError(f"kernel must be 'auto', 'vector' or 'scalar', got {kernel!r}")
    h, w = gray.shape
    border = 5 if mode == "full" else 7
    response = np.zeros((h, w), np.int32)
    if h <= 2 * border or w <= 2 * border:
        return response, np.zeros(0, np.int64), None
    lut = brightness_lut(t)
    steps, drops = usan_vector.similarity_steps(lut)
    vector_applies = w - 2 * border >= LANES and 0 < g <= N_MAX
    if kernel == "vector" and not vector_applies:
        raise ValueError(
            f"the vector kernel needs {LANES + 2 * border} columns "
            f"and 0 < g <= {N_MAX}; got {w} columns, g = {g}"
        )
    table = (  # the look-up's table, where the CPU can look up and the table fits
        usan_vector.similarity_table(steps, drops) if usan_vector.BYTE_SHUFFLE else None
    )
    if kernel == "vector" or (
        kernel == "auto"
        and vector_applies
        and (table is not None or len(steps) <= usan_vector.MAX_STEPS)
    ):
        points, moments = _vector_corner_map(
            gray,
            lut,
            steps,
            drops,
            "steps" if table is None else table,
            int(g),
            mode == "full",
            border,
            response,
            deadline,
        )
        return response, points, moments
    candidates = corner_candidates(gray, lut, g, border)
    offsets = offsets_for(w, RING)
    for block in blocks(len(candidates), deadline, "corner detection"):
        response.ravel()[candidates[block]] = corner_responses(
            gray.ravel(), lut, int(g), candidates[block], offsets, w, mode == "full"
        )
    return response, candidates[response.ravel()[candidates] > 0], None


def _vector_corner_map(
    gray: np.ndarray,
    lut: np.ndarray,
    steps: np.ndarray,
    drops: np.ndarray,
    similarity: str | np.ndarray,
    g: int,
    full: bool,
    border: int,
    response: np.ndarray,
    deadline: float | None,
) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray]]:
    """Fill ``response`` with :mod:`dac_ros.kernels.usan_vector` (equal to the scalar kernel's
    map) in bands of rows of about :data:`~dac_ros.budget.BLOCK` pixels; returns its nonzero
    pixels' flat indices in raster order and the moment maps. ``similarity``: as
    :func:`~dac_ros.kernels.usan_vector.corner_rows`'s.
    """
    h, w = gray.shape
    moment_x = np.empty((h, w), np.int16)
    moment_y = np.empty((h, w), np.int16)
    x0, x1 = border, w - border
    masks = np.empty((h, usan_vector.chunk_count(x0, x1)), np.uint64)
    points = np.empty((h - 2 * border) * (x1 - x0), np.int64)
    count = 0
    for band in blocks(h - 2 * border, deadline, "corner detection", size=max(BLOCK // w, 1)):
        y0, y1 = border + band.start, border + band.stop
        usan_vector.corner_rows(
            gray,
            steps,
            drops,
            g,
            full,
            response,
            moment_x,
            moment_y,
            masks,
            (y0, y1),
            (x0, x1),
            similarity,
        )
        count += corner_points(
            gray, lut, response, moment_x, moment_y, masks, y0, y1, x0, x1, full, points[count:]
        )
    return points[:count].copy(), (moment_x, moment_y)


def _nms_offsets(size: int) -> tuple[np.ndarray, np.ndarray]:
    """Neighbour offsets of the reference NMS and whether the comparison is strict.

    7x7 (SEVEN_SUPP): strict ``>`` against the 24 neighbours before the centre in raster
    order, ``>=`` against the 24 after. 5x5 (FIVE_SUPP) uses the reference's own listing.
    """
    if size == 7:
        offsets = [(dx, dy) for dy in range(-3, 4) for dx in range(-3, 4) if (dx, dy) != (0, 0)]
        strict = [(dy, dx) < (0, 0) for dx, dy in offsets]
        return np.array(offsets), np.array(strict)
    if size == 5:
        strict_set = {(2, -1), (1, 0), (2, 0), (-1, 1), (0, 1), (1, 1), (2, 1)}
        strict_set |= {(dx, 2) for dx in range(-2, 3)}
        offsets = [(dx, dy) for dy in range(-2, 3) for dx in range(-2, 3) if (dx, dy) != (0, 0)]
        return np.array(offsets), np.array([o in strict_set for o in offsets])
    raise ValueError(f"non-maximum suppression size must be 5 or 7, got {size!r}")


def corner_peaks(
    response: np.ndarray, nms: int = 7, *, candidates: np.ndarray | None = None
) -> np.ndarray:
    """Local maxima of a corner response map with the reference's tie rule.

    Parameters
    ----------
    response : (H, W) int32
        :func:`corner_response`.
    nms : {7, 5}
        Side of the suppression window, px.
    candidates : (K,) int64, optional
        The flat indices of the map's positive pixels in raster order, if known (saves
        finding them).

    Returns
    -------
    (N, 2) int64
        Positions ``(x, y)`` (x = column, y = row) in raster order (row by row).
    """
    offsets, strict = _nms_offsets(nms)
    response = np.ascontiguousarray(response, np.int32)
    if candidates is None:
        candidates = np.flatnonzero(response > 0)
    return local_maxima(
        response,
        np.asarray(candidates, np.int64),
        offsets[:, 0].copy(),
        offsets[:, 1].copy(),
        strict,
    )


def edge_response(
    gray: np.ndarray, t: float = 20, g: float = EDGE_G, *, deadline: float | None = None
) -> np.ndarray:
    """SUSAN edge response ``R = g - n`` where ``n <= g`` (Smith & Brady eq. 3).

    Parameters
    ----------
    gray : (H, W) uint8
    t : float
        Brightness difference threshold, grey levels.
    g : float
        Geometric threshold in reference units (default 2650, about 0.716 n_max).

    deadline : float, optional
        As for :func:`corner_response`.

    Returns
    -------
    (H, W) int32
        Response, 0 off edges and within the reference's 3 px border.
    """
    gray = check_gray(gray)
    h, w = gray.shape
    response = np.zeros((h, w), np.int32)
    if h <= 6 or w <= 6:
        return response
    lut = brightness_lut(t)
    candidates = corner_candidates(gray, lut, g + 1, 3)
    offsets = offsets_for(w, RING)
    for block in blocks(len(candidates), deadline, "edge detection"):
        area = areas_below(gray.ravel(), lut, int(g), candidates[block], offsets)
        response.ravel()[candidates[block]] = np.maximum(int(g) - area, 0)
    return response


def edge_points(
    gray: np.ndarray,
    response: np.ndarray,
    t: float = 20,
    g: float = EDGE_G,
    *,
    thin: bool = True,
    deadline: float | None = None,
) -> np.ndarray:
    """Edgels: maxima of the edge response across the edge direction (reference susan_edges).

    The direction comes from the USAN: where the USAN is large (n > 600) and its centroid far
    from the nucleus (|centroid| > 0.9 n, an inter-pixel edge) the centroid vector is the edge
    normal; otherwise (intra-pixel edge) the second moments sum c dx^2, sum c dy^2,
    sum c dx dy give the USAN's orientation, which lies along the edge. The response must be
    a maximum over the two neighbours on each side along the normal (strict on the + side).

    Parameters
    ----------
    gray : (H, W) uint8
    response : (H, W) int32
        :func:`edge_response` of ``gray`` with the same ``t`` and ``g``.
    t, g : float
        As for :func:`edge_response`.
    thin : bool
        Apply the reference's thinning post-process (susan_thin): fill gaps, drop odd right
        angles and spurs, so edges are one pixel wide. False gives non-maximum suppression
        only.
    deadline : float, optional
        As for :func:`corner_response`.

    Returns
    -------
    (N, 2) int64
        Positions ``(x, y)`` in raster order.
    """
    gray = check_gray(gray)
    h, w = gray.shape
    inner = np.zeros((h, w), bool)
    inner[4 : h - 4, 4 : w - 4] = True
    rows, cols = np.nonzero(inner & (response > 0))
    if rows.size == 0:
        return np.zeros((0, 2), np.int64)
    keep = np.zeros(rows.size, bool)
    inter = np.zeros(rows.size, bool)
    for block in blocks(rows.size, deadline, "edge detection"):
        keep[block], inter[block] = _edge_maxima(gray, response, rows[block], cols[block], t, g)
    if not thin:
        return np.stack([cols[keep], rows[keep]], axis=1)
    mid = np.full((h, w), 100, np.uint8)  # the reference's edge map: < 8 marks an edgel
    mid[rows[keep], cols[keep]] = np.where(inter[keep], 1, 2)
    check(deadline, "edge detection")
    thin_edges(response, mid)
    rows, cols = np.nonzero(mid < 8)
    return np.stack([cols, rows], axis=1)


def _edge_maxima(
    gray: np.ndarray, response: np.ndarray, rows: np.ndarray, cols: np.ndarray, t: float, g: float
) -> tuple[np.ndarray, np.ndarray]:
    """For edge candidates at ``(rows, cols)``: whether each is a maximum across the edge,
    and whether its edge is inter-pixel (see :func:`edge_points`).
    """
    m = response[rows, cols]
    n = int(g) - m
    c = mask_similarities(gray, rows, cols, brightness_lut(t))
    dx, dy = RING[:, 0], RING[:, 1]
    cx, cy = c @ dx, c @ dy
    inter = (n > 600) & (np.sqrt((cx * cx + cy * cy).astype(np.float32)) > 0.9 * n)
    # Inter-pixel case: normal from the centroid direction, z = y / x.
    with np.errstate(divide="ignore", invalid="ignore"):
        z_inter = np.where(cx == 0, 1e6, np.abs(cy / np.where(cx == 0, 1, cx)))
    same_sign = (cx * cy) >= 0
    a_inter = np.where(z_inter < 0.5, 0, np.where(z_inter > 2.0, 1, np.where(same_sign, 1, -1)))
    b_inter = np.where(z_inter < 0.5, 1, np.where(z_inter > 2.0, 0, 1))
    # Intra-pixel case: moments along x, along y and the cross term.
    mxx, myy, mxy = c @ (dx * dx), c @ (dy * dy), c @ (dx * dy)
    with np.errstate(divide="ignore", invalid="ignore"):
        z_intra = np.where(myy == 0, 1e6, mxx / np.where(myy == 0, 1, myy))
    a_intra = np.where(z_intra < 0.5, 0, np.where(z_intra > 2.0, 1, np.where(mxy > 0, -1, 1)))
    b_intra = np.where(z_intra < 0.5, 1, np.where(z_intra > 2.0, 0, 1))
    a = np.where(inter, a_inter, a_intra)
    b = np.where(inter, b_inter, b_intra)
    keep = (
        (m > response[rows + a, cols + b])
        & (m >= response[rows - a, cols - b])
        & (m > response[rows + 2 * a, cols + 2 * b])
        & (m >= response[rows - 2 * a, cols - 2 * b])
    )
    return keep, inter
