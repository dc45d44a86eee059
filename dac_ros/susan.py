"""SUSAN corner and edge detector, after Smith's reference program susan2l.c (version 2l).

S. M. Smith and J. M. Brady, "SUSAN -- a new approach to low level image processing",
IJCV 23(1):45-78, 1997. The DAC paper (Cirrincione & Cirrincione 2007, sec. 2) uses SUSAN for
corners or edge points and its USAN area and centroid as matching attributes.

Conventions: images are ``(H, W)`` uint8 arrays indexed ``[row, column]``; keypoints are
``(x, y) = (column, row)`` in pixels. Brightness similarities are stored, as in the reference,
as ``c = trunc(100 * exp(-((I - I0) / t) ** 6))`` (so c in 0..100 and the USAN area n of the
37-pixel mask, nucleus included, is at most ``n_max = 3700``).

The work is split as in the reference: a *response* function computes the response map
(``corner_response``, ``edge_response``), a *selection* step does non-maximum suppression and
returns the points (``corner_peaks``, ``edge_points``); :func:`detect` composes them.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import cv2
import numpy as np
from numba import njit

from . import usan_vector
from .budget import BLOCK, blocks, check
from .usan_vector import LANES, lowest_set_bit

__all__ = [
    "MASK_OFFSETS",
    "MODES",
    "SusanConfig",
    "SusanFeatures",
    "AUTO_THRESHOLD_RANGE",
    "brightness_lut",
    "contrast_threshold",
    "corner_peaks",
    "corner_response",
    "detect",
    "detect_near",
    "edge_points",
    "edge_response",
    "image_contrast",
    "usan_area",
]

#: The 37-pixel circular mask: offsets (dx, dy) with dx**2 + dy**2 <= 11, raster order,
#: nucleus (0, 0) included.
MASK_OFFSETS = np.array(
    [(dx, dy) for dy in range(-3, 4) for dx in range(-3, 4) if dx * dx + dy * dy <= 11],
    dtype=np.int64,
)
_RING = MASK_OFFSETS[np.any(MASK_OFFSETS != 0, axis=1)]  # the 36 non-nucleus offsets
N_MAX = 100 * len(MASK_OFFSETS)  # 3700
CORNER_G = N_MAX // 2  # 1850, reference `max_no_corners`
EDGE_G = 2650  # reference `max_no_edges` (~0.716 n_max)
#: Feature kinds of :func:`detect`: corners with the reference's false-positive tests, corners
#: without them, edgels.
MODES = ("full", "quick", "edges")


@dataclass(frozen=True)
class SusanConfig:
    """Settings of :func:`detect` (same names and meaning), as the pipeline uses them.

    The defaults are the pipeline's, chosen on ``bench/quality.py``: the strongest 1000
    corners of the image smoothed with sigma 2 px (they repeat better between frames), with
    the threshold set from each frame's contrast (t = 2.75 x image_contrast; ``fill_steps``
    lowers it on frames short of corners, off by default), 5 x 5 non-maximum suppression and
    sub-pixel positions. :meth:`reference` gives the reference program's behaviour (t = 20,
    7 x 7 suppression, no smoothing, integer positions, every feature).
    """

    t: float = 20.0
    g: float | None = None
    mode: str = "full"
    nms: int = 5
    max_features: int | None = 1000
    min_distance: float = 0.0
    presmooth: float = 2.0
    auto_threshold: float = 2.75
    subpixel: bool = True
    cell_size: float = 0.0
    fill_steps: int = 0
    fill_factor: float = 0.85

    def __post_init__(self):
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {self.mode!r}")
        if self.nms not in (5, 7):
            raise ValueError(f"nms must be 5 or 7, got {self.nms!r}")
        if self.fill_steps < 0 or not 0 < self.fill_factor < 1:
            raise ValueError(f"fill_steps must be >= 0 and fill_factor in (0, 1), got "
                             f"{self.fill_steps!r} and {self.fill_factor!r}")

    @classmethod
    def reference(cls) -> "SusanConfig":
        """susan2l.c's corner finder: t = 20, default g, no smoothing, no feature limit."""
        return cls(nms=7, max_features=None, presmooth=0.0, auto_threshold=0.0, subpixel=False)

    def detect(self, gray: np.ndarray, t: float | None = None, *,
               presmoothed: bool = False, deadline: float | None = None) -> "SusanFeatures":
        """:func:`detect` with these settings; ``t`` overrides the threshold (fixed or auto;
        with ``auto_threshold``, ``fill_steps`` may lower it). ``presmoothed``: ``gray`` is
        already :meth:`presmoothed`'s output."""
        settings = dict(asdict(self), deadline=deadline)
        if self.auto_threshold <= 0:
            settings.update(fill_steps=0)  # a fixed t is used as it is
        if t is not None:
            settings.update(t=t, auto_threshold=0.0)
        if presmoothed:
            settings.update(presmooth=0.0)
        return detect(gray, **settings)

    def presmoothed(self, gray: np.ndarray) -> np.ndarray:
        """``gray`` smoothed with ``presmooth``, as :meth:`detect` sees it."""
        return _smoothed(_check_gray(gray), self.presmooth)

    def threshold_for(self, gray: np.ndarray, *, presmoothed: bool = False) -> float:
        """The brightness threshold :meth:`detect` starts from on ``gray``: the fixed ``t``,
        or with ``auto_threshold`` k > 0, ``k * image_contrast`` of the pre-smoothed image
        (``fill_steps`` may lower it: ``SusanFeatures.threshold`` is the t used)."""
        if self.auto_threshold <= 0:
            return float(self.t)
        image = _check_gray(gray) if presmoothed else self.presmoothed(gray)
        return contrast_threshold(image, self.auto_threshold)


@dataclass(frozen=True)
class SusanFeatures:
    """Detected SUSAN features; every array has one row per feature, strongest first.

    Attributes
    ----------
    xy : (N, 2) float32
        Positions in pixels, x = column, y = row.
    response : (N,) float32
        ``g - n`` in reference units (100 per mask pixel).
    usan_area : (N,) float32
        USAN area n / 100, in pixels of the 37-pixel mask (1..37).
    centroid_offset : (N, 2) float32
        USAN centre of gravity relative to the nucleus, (dx, dy) in pixels:
        ``sum(c * offset) / n``.
    """

    xy: np.ndarray
    response: np.ndarray
    usan_area: np.ndarray
    centroid_offset: np.ndarray
    threshold: float = 20.0

    def __len__(self) -> int:
        return len(self.xy)

    def take(self, index) -> "SusanFeatures":
        """The features at ``index`` (a slice, indices or a mask), same threshold."""
        return SusanFeatures(self.xy[index], self.response[index], self.usan_area[index],
                             self.centroid_offset[index], self.threshold)

    @classmethod
    def empty(cls, threshold: float = 20.0) -> "SusanFeatures":
        return cls(np.zeros((0, 2), np.float32), np.zeros(0, np.float32),
                   np.zeros(0, np.float32), np.zeros((0, 2), np.float32), float(threshold))


#: Range of the automatic brightness threshold, grey levels.
AUTO_THRESHOLD_RANGE = (2.0, 60.0)


def image_contrast(gray: np.ndarray) -> float:
    """Mean absolute difference between horizontally and vertically adjacent pixels, grey
    levels: ``(mean |I(x+1, y) - I(x, y)| + mean |I(x, y+1) - I(x, y)|) / 2``.

    It scales with the image's gain (a contrast twice as high doubles it) and ignores its
    offset, so a threshold proportional to it gives the same USANs in a dark and a bright
    exposure of one scene. 0 for images smaller than 2 x 2.
    """
    gray = _check_gray(gray)
    if min(gray.shape) < 2:
        return 0.0
    horizontal = cv2.absdiff(gray[:, 1:], gray[:, :-1])
    vertical = cv2.absdiff(gray[1:, :], gray[:-1, :])
    return 0.5 * (float(cv2.mean(horizontal)[0]) + float(cv2.mean(vertical)[0]))


def contrast_threshold(gray: np.ndarray, factor: float) -> float:
    """``t = factor * image_contrast(gray)``, clipped to :data:`AUTO_THRESHOLD_RANGE`."""
    low, high = AUTO_THRESHOLD_RANGE
    return float(np.clip(factor * image_contrast(gray), low, high))


def _smoothed(gray: np.ndarray, sigma: float) -> np.ndarray:
    if sigma > 0 and min(gray.shape) > 0:
        return cv2.GaussianBlur(gray, (0, 0), sigma, borderType=cv2.BORDER_REFLECT_101)
    return gray


def brightness_lut(t: float) -> np.ndarray:
    """``c(k) = trunc(100 * exp(-(k / t)**6))`` for ``k = |I - I0|`` in 0..255, uint8.

    The reference indexes a table over signed differences -256..256; it is symmetric, so the
    absolute difference gives the same values.
    """
    if not t > 0:
        raise ValueError(f"brightness threshold t must be > 0, got {t!r}")
    k = np.arange(256, dtype=np.float32) / np.float32(t)
    return (np.float32(100.0) * np.exp(-(k ** 6))).astype(np.uint8)


def _check_gray(gray) -> np.ndarray:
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
    gray = _check_gray(gray)
    lut = brightness_lut(t)
    h, w = gray.shape
    padded = cv2.copyMakeBorder(gray, 3, 3, 3, 3, cv2.BORDER_REPLICATE)
    area = np.full((h, w), 100, np.uint16)
    for dx, dy in _RING:
        shifted = padded[3 + dy: 3 + dy + h, 3 + dx: 3 + dx + w]
        similarity = cv2.LUT(cv2.absdiff(gray, shifted), lut)
        cv2.add(area, similarity, dst=area, dtype=cv2.CV_16U)
    return area


def _mask_similarities(gray: np.ndarray, rows: np.ndarray, cols: np.ndarray, lut: np.ndarray,
                       offsets: np.ndarray = _RING) -> np.ndarray:
    """(K, len(offsets)) int32 similarities c between each nucleus and its mask pixels."""
    nucleus = gray[rows, cols].astype(np.int16)
    ring = gray[rows[:, None] + offsets[:, 1], cols[:, None] + offsets[:, 0]].astype(np.int16)
    return lut[np.abs(ring - nucleus[:, None])].astype(np.int32)


@njit(cache=True, nogil=True)
def _usan_moments_kernel(gray, lut, rows, cols):  # pragma: no cover
    """(K, 3) int32: each point's USAN area n (nucleus included) and centroid moments
    ``sum c dx``, ``sum c dy`` over the ring. Points lie 3 px inside the image (checked by
    :func:`_usan_moments`)."""
    out = np.empty((rows.shape[0], 3), np.int32)
    for q in range(rows.shape[0]):
        r, c0 = rows[q], cols[q]
        nucleus = np.int32(gray[r, c0])
        n = 100
        x = 0
        y = 0
        for k in range(_RING.shape[0]):
            dx, dy = _RING[k, 0], _RING[k, 1]
            c = np.int32(lut[abs(np.int32(gray[r + dy, c0 + dx]) - nucleus)])
            n += c
            x += c * dx
            y += c * dy
        out[q, 0] = n
        out[q, 1] = x
        out[q, 2] = y
    return out


def _usan_moments(gray: np.ndarray, rows: np.ndarray, cols: np.ndarray,
                  lut: np.ndarray) -> np.ndarray:
    """:func:`_usan_moments_kernel` after checking that the mask stays inside the image."""
    h, w = gray.shape
    if len(rows) and (rows.min() < 3 or rows.max() >= h - 3 or cols.min() < 3
                      or cols.max() >= w - 3):
        raise ValueError("USAN moments need points at least 3 px inside the image")
    return _usan_moments_kernel(gray, lut, np.ascontiguousarray(rows, np.int64),
                                np.ascontiguousarray(cols, np.int64))


def _offsets_for(width: int, offsets: np.ndarray) -> np.ndarray:
    """Linear offsets ``dy * width + dx`` of mask offsets in a row-major image of that width."""
    return (offsets[:, 1] * width + offsets[:, 0]).astype(np.int64)


def _candidates(gray: np.ndarray, lut: np.ndarray, g: float, border: int) -> np.ndarray:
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


@njit(cache=True, nogil=True)
def _corner_kernel(flat, lut, g, candidates, offsets, width, full):  # pragma: no cover
    """Reference susan_corners / susan_corners_quick on the candidate pixels; returns R per pixel.

    n sums c over the 36 ring pixels (``offsets``, :data:`_RING` order, plus 100 for the
    nucleus), stopping once n >= g as the reference does. Full mode: centroid x = sum c dx,
    y = sum c dy must satisfy x^2 + y^2 > n^2 / 2 (integer division), and the three pixels
    stepped from the nucleus towards the centroid (dominant axis, the other coordinate rounded
    half away from zero from k * minor / |major|) must have sum c > 290.

    Indices: ``candidates`` lie at least ``border`` (5 full, 7 quick) px from every edge
    (:func:`corner_response`, :func:`detect_near`); the ring, the centroid rows and the three
    stepped pixels (|minor| <= |major| <= 3) reach at most 3 px from the nucleus.
    """
    out = np.zeros(candidates.shape[0], np.int32)
    for q in range(candidates.shape[0]):
        p = candidates[q]
        nucleus = np.int32(flat[p])
        n = 100
        # c >= 0, so testing n >= g after each block of 9 decides as the reference's test
        # after each pixel does, with a quarter of the branches.
        for start in range(0, 36, 9):
            for k in range(start, start + 9):
                n += np.int32(lut[abs(np.int32(flat[p + offsets[k]]) - nucleus)])
            if n >= g:
                break
        if n >= g:
            continue
        if full:
            # The centroid row by row over the 37-pixel mask (half widths 1, 2, 3, 3, 3, 2, 1;
            # the nucleus adds nothing): y from the row sums, x from the columns.
            x = 0
            y = 0
            for row in range(-3, 4):
                half = 3 - max(abs(row) - 1, 0)
                base = p + row * width
                row_sum = 0
                for col in range(-half, half + 1):
                    c = np.int32(lut[abs(np.int32(flat[base + col]) - nucleus)])
                    row_sum += c
                    x += c * col
                y += row * row_sum
            if x * x + y * y <= (n * n) // 2:
                continue
            if _towards_centroid(flat, lut, p, x, y, width) <= 290:
                continue
        out[q] = g - n
    return out


@njit(cache=True, nogil=True, inline="always")
def _towards_centroid(flat, lut, p, x, y, width):  # pragma: no cover
    """Sum of c over the three pixels stepped from nucleus ``p`` towards the centroid
    moments (x, y): k = 1, 2, 3 px along the dominant axis (x's when ``y^2 < x^2``), the other
    coordinate ``k * minor / |major|`` (float32) rounded half away from zero, so at most 3 px
    from p. Written without branches on the data (they mispredict)."""
    along_x = y * y < x * x
    major = x if along_x else y
    minor_moment = y if along_x else x
    major_stride = 1 if along_x else width
    minor_stride = width if along_x else 1
    slope = np.float32(minor_moment) / np.float32(abs(major))
    step = major_stride if major > 0 else -major_stride
    nucleus = np.int32(flat[p])
    total = 0
    for k in range(1, 4):
        v = np.float32(k) * slope
        minor = int(v + (-0.5 if v < 0 else 0.5))  # in float64, as the reference
        total += np.int32(lut[abs(np.int32(flat[p + minor * minor_stride + k * step]) - nucleus)])
    return total


@njit(cache=True, nogil=True)
def _corner_points_kernel(gray, lut, response, moment_x, moment_y, masks, y0, y1, x0, x1,
                          full, points):  # pragma: no cover
    """The vector kernel's corners in the band, from its masks: in full mode the test towards
    the centroid (failures get response 0), then the flat indices of the corners left,
    appended to ``points`` in raster order; returns their count. The band lies 5 px inside
    the image in full mode (the steps reach 3 px). The last vector of a row overlaps the one
    before: its lanes already seen are skipped."""
    width = gray.shape[1]
    flat = gray.ravel()
    values = response.ravel()
    xs = moment_x.ravel()
    ys = moment_y.ravel()
    chunks = (x1 - x0 + LANES - 1) // LANES
    count = 0
    for row in range(y0, y1):
        for chunk in range(chunks):
            first = x0 + chunk * LANES
            start = min(first, x1 - LANES)
            bits = masks[row, chunk] >> np.uint64(first - start)  # lanes seen before: gone
            while bits:
                p = row * width + first + lowest_set_bit(bits)
                bits &= bits - np.uint64(1)
                if full and _towards_centroid(flat, lut, p, np.int32(xs[p]), np.int32(ys[p]),
                                              width) <= 290:
                    values[p] = 0
                    continue
                points[count] = p
                count += 1
    return count


def corner_response(gray: np.ndarray, t: float = 20, g: float = CORNER_G, *,
                    mode: str = "full", deadline: float | None = None,
                    kernel: str = "auto") -> np.ndarray:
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
        loop, one candidate pixel at a time (:func:`_candidates` skips the pixels that cannot
        reach n < g). "vector": :mod:`dac_ros.usan_vector`, 64 pixels at a time (images at
        least 64 + 2 x border px wide). "auto": the vector kernel where it applies and the
        brightness table has at most :data:`~dac_ros.usan_vector.MAX_STEPS` steps (t up to
        20), else the scalar one.

    Returns
    -------
    (H, W) int32 response map, 0 where there is no corner candidate.
    """
    return _corner_map(gray, t, g, mode, deadline, kernel)[0]


def _corner_map(gray, t, g, mode, deadline, kernel) -> tuple[np.ndarray, np.ndarray]:
    """:func:`corner_response`'s map, and the flat indices of its nonzero pixels in raster
    order (int64), which both kernels know without reading the map again."""
    gray = _check_gray(gray)
    if mode not in ("full", "quick"):
        raise ValueError(f"corner mode must be 'full' or 'quick', got {mode!r}")
    if kernel not in ("auto", "vector", "scalar"):
        raise ValueError(f"kernel must be 'auto', 'vector' or 'scalar', got {kernel!r}")
    h, w = gray.shape
    border = 5 if mode == "full" else 7
    response = np.zeros((h, w), np.int32)
    if h <= 2 * border or w <= 2 * border:
        return response, np.zeros(0, np.int64)
    lut = brightness_lut(t)
    steps, drops = usan_vector.similarity_steps(lut)
    vector_applies = w - 2 * border >= LANES and 0 < g <= N_MAX
    if kernel == "vector" and not vector_applies:
        raise ValueError(f"the vector kernel needs {LANES + 2 * border} columns "
                         f"and 0 < g <= {N_MAX}; got {w} columns, g = {g}")
    if kernel == "vector" or (kernel == "auto" and vector_applies
                              and len(steps) <= usan_vector.MAX_STEPS):
        points = _vector_corner_map(gray, lut, steps, drops, int(g), mode == "full", border,
                                    response, deadline)
        return response, points
    candidates = _candidates(gray, lut, g, border)
    offsets = _offsets_for(w, _RING)
    for block in blocks(len(candidates), deadline, "corner detection"):
        response.ravel()[candidates[block]] = _corner_kernel(
            gray.ravel(), lut, int(g), candidates[block], offsets, w, mode == "full")
    return response, candidates[response.ravel()[candidates] > 0]


def _vector_corner_map(gray, lut, steps, drops, g, full, border, response, deadline):
    """Fill ``response`` with :mod:`dac_ros.usan_vector` (equal to the scalar kernel's map) in
    bands of rows of about :data:`~dac_ros.budget.BLOCK` pixels; returns its nonzero pixels'
    flat indices in raster order."""
    h, w = gray.shape
    moment_x = np.empty((h, w), np.int16)
    moment_y = np.empty((h, w), np.int16)
    x0, x1 = border, w - border
    masks = np.empty((h, usan_vector.chunk_count(x0, x1)), np.uint64)
    points = np.empty((h - 2 * border) * (x1 - x0), np.int64)
    count = 0
    for band in blocks(h - 2 * border, deadline, "corner detection", size=max(BLOCK // w, 1)):
        y0, y1 = border + band.start, border + band.stop
        usan_vector.corner_rows(gray, steps, drops, g, full, response, moment_x, moment_y,
                                masks, (y0, y1), (x0, x1))
        count += _corner_points_kernel(gray, lut, response, moment_x, moment_y, masks, y0, y1,
                                       x0, x1, full, points[count:])
    return points[:count].copy()


@njit(cache=True, nogil=True)
def _area_below_kernel(flat, lut, g, candidates, offsets):  # pragma: no cover
    """USAN area n at each candidate, stopping once it exceeds g (then any value > g).
    Candidates lie at least 3 px from every edge, the ring's reach."""
    out = np.empty(candidates.shape[0], np.int32)
    for q in range(candidates.shape[0]):
        p = candidates[q]
        nucleus = np.int32(flat[p])
        n = 100
        for k in range(offsets.shape[0]):
            n += np.int32(lut[abs(np.int32(flat[p + offsets[k]]) - nucleus)])
            if n > g:
                break
        out[q] = n
    return out


def _nms_offsets(size: int):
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


@njit(cache=True, nogil=True)
def _nms_kernel(response, candidates, dx, dy, strict):  # pragma: no cover
    """(N, 2) int64 positions (x, y) of the ``candidates`` (flat indices, raster order) that
    beat each neighbour (``>`` where strict, else ``>=``); neighbours outside the map count
    as 0."""
    h, w = response.shape
    flat = response.ravel()
    peaks = np.empty((candidates.shape[0], 2), np.int64)
    count = 0
    for p in candidates:
        r, c = p // w, p % w
        centre = flat[p]
        keep = True
        for k in range(dx.shape[0]):
            rr, cc = r + dy[k], c + dx[k]
            if rr < 0 or rr >= h or cc < 0 or cc >= w:
                continue
            other = flat[rr * w + cc]
            if (strict[k] and not centre > other) or (not strict[k] and not centre >= other):
                keep = False
                break
        if keep:
            peaks[count, 0] = c
            peaks[count, 1] = r
            count += 1
    return peaks[:count].copy()


def corner_peaks(response: np.ndarray, nms: int = 7, *,
                 candidates: np.ndarray | None = None) -> np.ndarray:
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
    return _nms_kernel(response, np.asarray(candidates, np.int64), offsets[:, 0].copy(),
                       offsets[:, 1].copy(), strict)


def edge_response(gray: np.ndarray, t: float = 20, g: float = EDGE_G, *,
                  deadline: float | None = None) -> np.ndarray:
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
    gray = _check_gray(gray)
    h, w = gray.shape
    response = np.zeros((h, w), np.int32)
    if h <= 6 or w <= 6:
        return response
    lut = brightness_lut(t)
    candidates = _candidates(gray, lut, g + 1, 3)
    offsets = _offsets_for(w, _RING)
    for block in blocks(len(candidates), deadline, "edge detection"):
        area = _area_below_kernel(gray.ravel(), lut, int(g), candidates[block], offsets)
        response.ravel()[candidates[block]] = np.maximum(int(g) - area, 0)
    return response


def edge_points(gray: np.ndarray, response: np.ndarray, t: float = 20,
                g: float = EDGE_G, *, thin: bool = True,
                deadline: float | None = None) -> np.ndarray:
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
    gray = _check_gray(gray)
    h, w = gray.shape
    inner = np.zeros((h, w), bool)
    inner[4:h - 4, 4:w - 4] = True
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
    _thin_kernel(response, mid)
    rows, cols = np.nonzero(mid < 8)
    return np.stack([cols, rows], axis=1)


def _edge_maxima(gray: np.ndarray, response: np.ndarray, rows: np.ndarray, cols: np.ndarray,
                 t: float, g: float) -> tuple[np.ndarray, np.ndarray]:
    """For edge candidates at ``(rows, cols)``: whether each is a maximum across the edge,
    and whether its edge is inter-pixel (see :func:`edge_points`)."""
    m = response[rows, cols]
    n = int(g) - m
    c = _mask_similarities(gray, rows, cols, brightness_lut(t))
    dx, dy = _RING[:, 0], _RING[:, 1]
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
    keep = ((m > response[rows + a, cols + b]) & (m >= response[rows - a, cols - b])
            & (m > response[rows + 2 * a, cols + 2 * b])
            & (m >= response[rows - 2 * a, cols - 2 * b]))
    return keep, inter


# susan_thin's weights for extending a line end: with the existing neighbour at 3x3 position p
# (raster order), row p multiplies the candidate responses: 0 on that neighbour's side,
# 2 next to it, 3 further round, 4 straight opposite.
_AWAY_FROM = np.array([
    [0, 0, 2, 0, 1, 3, 2, 3, 4],
    [0, 0, 0, 2, 1, 2, 3, 4, 3],
    [2, 0, 0, 3, 1, 0, 4, 3, 2],
    [0, 2, 3, 0, 1, 4, 0, 2, 3],
    [1, 1, 1, 1, 1, 1, 1, 1, 1],  # (the centre: never the neighbour)
    [3, 2, 0, 4, 1, 0, 3, 2, 0],
    [2, 3, 4, 0, 1, 3, 0, 0, 2],
    [3, 4, 3, 2, 1, 2, 0, 0, 0],
    [4, 3, 2, 3, 1, 0, 2, 0, 0],
], np.float64)


@njit(cache=True, nogil=True)
def _thin_kernel(r, mid):  # pragma: no cover
    """Smith's susan_thin: one raster pass over the edge map ``mid`` (< 8 = edgel), in place.

    Isolated points are removed; line ends (one neighbour) may be extended by up to a few
    pixels towards the strongest response opposite the neighbour (mid codes 3..7 count the
    extensions); points with two neighbours are moved back into line or removed at odd
    right angles; points with more neighbours are removed when that does not break the
    line. After a change the scan jumps back so the neighbourhood is revisited.

    Indices: the scan covers rows and columns 4 .. size - 5 (jumps back clamp at 4) and reads
    and writes at most 2 px from the scanned pixel.
    """
    h, w = mid.shape
    i = 4
    while i < h - 4:
        j = 4
        while j < w - 4:
            if mid[i, j] < 8:
                centre = r[i, j]
                n = 0
                for di in range(-1, 2):
                    for dj in range(-1, 2):
                        if (di != 0 or dj != 0) and mid[i + di, j + dj] < 8:
                            n += 1
                if n == 0:
                    mid[i, j] = 100
                if n == 1 and mid[i, j] < 6:
                    # Strongest neighbour, weighted away from the one already present.
                    weight = np.zeros(9)
                    k = 0
                    for di in range(-1, 2):
                        for dj in range(-1, 2):
                            weight[k] = 0.0 if k == 4 else r[i + di, j + dj]
                            k += 1
                    present = 0
                    for k in range(9):
                        if k != 4 and mid[i + k // 3 - 1, j + k % 3 - 1] < 8:
                            present = k
                            break
                    for k in range(9):
                        weight[k] *= _AWAY_FROM[present, k]
                    best, a, b = 0.0, 0, 0
                    for y in range(3):
                        for x in range(3):
                            if weight[3 * y + x] > best:
                                best, a, b = weight[3 * y + x], y, x
                    if best > 0:
                        if mid[i, j] < 4:
                            mid[i + a - 1, j + b - 1] = 4
                        else:
                            mid[i + a - 1, j + b - 1] = mid[i, j] + 1
                        if 2 * a + b < 3:  # the new point lies behind the scan: go back
                            i = max(i + a - 1, 4)
                            j = max(j + b - 2, 4)
                elif n == 2:
                    b00 = int(mid[i - 1, j - 1] < 8)
                    b02 = int(mid[i - 1, j + 1] < 8)
                    b20 = int(mid[i + 1, j - 1] < 8)
                    b22 = int(mid[i + 1, j + 1] < 8)
                    if (b00 + b02 + b20 + b22) == 2 and ((b00 or b22) and (b02 or b20)):
                        # Two diagonal neighbours on one side: move the point back into line.
                        if b00:
                            x, y = (0, -1) if b02 else (-1, 0)
                        else:
                            x, y = (1, 0) if b02 else (0, 1)
                        if centre > 0 and r[i + y, j + x] / centre > 0.7:
                            if ((x == 0 and mid[i + 2 * y, j] > 7 and mid[i + 2 * y, j - 1] > 7
                                 and mid[i + 2 * y, j + 1] > 7)
                                    or (y == 0 and mid[i, j + 2 * x] > 7
                                        and mid[i + 1, j + 2 * x] > 7
                                        and mid[i - 1, j + 2 * x] > 7)):
                                mid[i, j] = 100
                                mid[i + y, j + x] = 3
                    else:
                        b01 = int(mid[i - 1, j] < 8)
                        b12 = int(mid[i, j + 1] < 8)
                        b21 = int(mid[i + 1, j] < 8)
                        b10 = int(mid[i, j - 1] < 8)
                        if ((b01 + b12 + b21 + b10) == 2 and ((b10 or b12) and (b01 or b21))
                                and ((b01 and (mid[i - 2, j - 1] < 8 or mid[i - 2, j + 1] < 8))
                                     or (b10 and (mid[i - 1, j - 2] < 8 or mid[i + 1, j - 2] < 8))
                                     or (b12 and (mid[i - 1, j + 2] < 8 or mid[i + 1, j + 2] < 8))
                                     or (b21 and (mid[i + 2, j - 1] < 8
                                                  or mid[i + 2, j + 1] < 8)))):
                            # An odd right angle: drop its corner point.
                            mid[i, j] = 100
                            i = max(i - 1, 4)
                            j = max(j - 2, 4)
                elif n > 2:
                    b01 = int(mid[i - 1, j] < 8)
                    b12 = int(mid[i, j + 1] < 8)
                    b21 = int(mid[i + 1, j] < 8)
                    b10 = int(mid[i, j - 1] < 8)
                    if (b01 + b12 + b21 + b10) > 1:
                        p1 = int(mid[i - 1, j - 1] < 8) | b01
                        p2 = int(mid[i - 1, j + 1] < 8) | b12
                        p3 = int(mid[i + 1, j + 1] < 8) | b21
                        p4 = int(mid[i + 1, j - 1] < 8) | b10
                        crossings = (p1 + p2 + p3 + p4) - ((b01 and p2) + (b12 and p3)
                                                           + (b21 and p4) + (b10 and p1))
                        if crossings < 2:  # removing it keeps the line connected
                            mid[i, j] = 100
                            i = max(i - 1, 4)
                            j = max(j - 2, 4)
            j += 1
        i += 1


def _select(points: np.ndarray, strength: np.ndarray, max_features: int | None,
            min_distance: float, cell_size: float = 0.0,
            image_shape: tuple[int, int] | None = None) -> np.ndarray:
    """Indices of points, strongest first (ties in raster order), optionally spaced and capped.

    Spacing is greedy, strongest first: a point closer than ``min_distance`` (Euclidean, px)
    to a point already kept is dropped. Kept points are binned in a grid of ``min_distance``
    cells, so each test reads the 3 x 3 cells around the point: O(N) overall.

    With ``cell_size`` > 0 and ``max_features`` set, the image is cut into square cells of that
    side and each cell first contributes at most ``ceil(max_features / cells)`` of its strongest
    points; the places its quota leaves are then filled with the strongest points left over,
    so the count stays ``max_features`` (or all points) and weak cells still get their share.
    """
    order = np.lexsort((points[:, 0], points[:, 1], -strength))
    if min_distance > 0 and order.size:
        order = _spaced(points.astype(np.int64), order.astype(np.int64), float(min_distance),
                        -1 if max_features is None or cell_size > 0 else int(max_features))
    if cell_size > 0 and max_features is not None and order.size > max_features:
        order = _cell_quota(points[order], order, max_features, cell_size, image_shape)
    if max_features is not None:
        order = order[:max_features]
    return order


def _cell_quota(points: np.ndarray, order: np.ndarray, max_features: int, cell_size: float,
                image_shape: tuple[int, int] | None) -> np.ndarray:
    """``order`` (strongest first) re-ranked: each cell's first ``quota`` points, then the rest,
    each group keeping its strength order."""
    height, width = image_shape or (int(points[:, 1].max()) + 1, int(points[:, 0].max()) + 1)
    columns = max(int(np.ceil(width / cell_size)), 1)
    cells = columns * max(int(np.ceil(height / cell_size)), 1)
    cell = (points[:, 1] // cell_size).astype(np.int64) * columns + (
        points[:, 0] // cell_size).astype(np.int64)
    quota = -(-max_features // cells)
    # Rank of each point within its cell, in strength order (a stable sort keeps that order).
    by_cell = np.argsort(cell, kind="stable")
    starts = np.searchsorted(cell[by_cell], cell[by_cell], side="left")
    rank = np.empty(len(order), np.int64)
    rank[by_cell] = np.arange(len(order)) - starts
    first = rank < quota
    return np.concatenate([order[first], order[~first]])


def _subpixel_offsets(response: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(N, 2) float64 peak offsets (dx, dy) from a parabola through the response at each point
    and its two neighbours along each axis: ``d = (R(-1) - R(+1)) / (2 (R(-1) - 2 R(0) +
    R(+1)))``, clipped to [-0.5, 0.5]; 0 where the parabola has no maximum."""
    h, w = response.shape
    x, y = points[:, 0], points[:, 1]
    centre = response[y, x].astype(np.float64)
    offsets = np.zeros((len(points), 2))
    for axis, (left, right) in enumerate((
            (response[y, np.maximum(x - 1, 0)], response[y, np.minimum(x + 1, w - 1)]),
            (response[np.maximum(y - 1, 0), x], response[np.minimum(y + 1, h - 1), x]))):
        left, right = left.astype(np.float64), right.astype(np.float64)
        curvature = left - 2 * centre + right
        peaked = curvature < 0
        offsets[peaked, axis] = 0.5 * (left - right)[peaked] / curvature[peaked]
    return np.clip(offsets, -0.5, 0.5)


@njit(cache=True, nogil=True)
def _spaced(points, order, min_distance, limit):  # pragma: no cover
    """The greedy spacing of _select: ``order`` filtered, stopping at ``limit`` kept (-1: all).
    ``points`` are pixel positions (>= 0): the grid spans 0 .. their maximum, so every
    point's cell exists (cell indices are clamped all the same)."""
    size = max(min_distance, 1.0)
    nx = max(int(points[:, 0].max() / size) + 1, 1)
    ny = max(int(points[:, 1].max() / size) + 1, 1)
    head = np.full(nx * ny, -1, np.int64)
    following = np.full(points.shape[0], -1, np.int64)
    kept = np.empty(order.shape[0], np.int64)
    count = 0
    limit2 = min_distance * min_distance
    for index in order:
        x, y = points[index, 0], points[index, 1]
        cx = min(max(int(x / size), 0), nx - 1)
        cy = min(max(int(y / size), 0), ny - 1)
        free = True
        for gy in range(max(cy - 1, 0), min(cy + 1, ny - 1) + 1):
            for gx in range(max(cx - 1, 0), min(cx + 1, nx - 1) + 1):
                other = head[gy * nx + gx]
                while other >= 0 and free:
                    dx, dy = x - points[other, 0], y - points[other, 1]
                    free = dx * dx + dy * dy >= limit2
                    other = following[other]
        if not free:
            continue
        kept[count] = index
        count += 1
        if count == limit:
            break
        cell = cy * nx + cx
        following[index] = head[cell]
        head[cell] = index
    return kept[:count]


def detect(gray: np.ndarray, *, t: float = 20, g: float | None = None, mode: str = "full",
           nms: int = 7, max_features: int | None = None,
           min_distance: float = 0.0, presmooth: float = 0.0, auto_threshold: float = 0.0,
           subpixel: bool = False, cell_size: float = 0.0, fill_steps: int = 0,
           fill_factor: float = 0.85, deadline: float | None = None) -> SusanFeatures:
    """Detect SUSAN corners (``mode="full"`` or ``"quick"``) or edgels (``mode="edges"``).

    Parameters
    ----------
    gray : (H, W) uint8
        Anything else raises ``ValueError``. Images too small for the mask give no features.
    t : float
        Brightness threshold (reference default 20; lower finds more, weaker features).
    g : float, optional
        Geometric threshold in reference units; default 1850 for corners, 2650 for edges.
    nms : {7, 5}
        Corner non-maximum suppression window.
    max_features : int, optional
        Keep the strongest ones (highest response; ties in raster order).
    min_distance : float
        If > 0, greedily drop features closer than this (pixels) to a stronger kept one.
    presmooth : float
        Not in the reference: Gaussian sigma (px) applied before detection (0 = off, the
        reference behaviour). Light smoothing makes corners repeat better under resampling
        (see ``bench/detector.py``); the USAN attributes are then those of the smoothed image.
    auto_threshold : float
        Not in the reference: if k > 0, ``t`` is ignored and set per image to
        ``k * image_contrast`` of the pre-smoothed image (clipped to
        :data:`AUTO_THRESHOLD_RANGE`), so low-contrast and dark scenes yield features and a
        change of exposure gain does not change the USANs. The value used (also after
        ``fill_steps``) is ``SusanFeatures.threshold``.
    subpixel : bool
        Not in the reference: shift each corner by the peak of a parabola fitted to the
        response along x and along y (at most half a pixel each way). Corners only; edgels
        stay on the pixel grid.
    cell_size : float
        If > 0 (with ``max_features``), spread the kept features over square cells of this
        side (px): each cell first keeps its strongest share, then the strongest others fill
        up to ``max_features`` (see :func:`_select`).
    fill_steps, fill_factor : int, float
        Not in the reference: while fewer than ``max_features`` corners are found, detect
        again with t lowered by ``fill_factor``, at most ``fill_steps`` times and not below
        :data:`AUTO_THRESHOLD_RANGE`'s low end (a contrast rule leaves sparse scenes, a faint
        fine texture or a small frame, short of corners). Scenes with enough corners cost
        nothing more. :class:`SusanConfig` applies it to the automatic threshold only.
    deadline : float, optional
        ``time.perf_counter()`` value by which detection must be done: checked between its
        steps and blocks of candidates; :class:`~dac_ros.budget.OverBudget` once passed.

    Returns
    -------
    SusanFeatures
        Positions, responses, USAN areas and centroid offsets, strongest first.

    Examples
    --------
    A bright square has its four corners found, on the pixels just inside it:

    >>> import numpy as np
    >>> square = np.full((40, 40), 30, np.uint8)
    >>> square[10:30, 10:30] = 220
    >>> sorted(detect(square).xy.astype(int).tolist())
    [[10, 10], [10, 29], [29, 10], [29, 29]]
    """
    gray = _check_gray(gray)
    if max_features is not None and int(max_features) < 0:
        raise ValueError(f"max_features must be >= 0, got {max_features!r}")
    if min_distance < 0:
        raise ValueError(f"min_distance must be >= 0, got {min_distance!r}")
    if presmooth < 0:
        raise ValueError(f"presmooth must be >= 0, got {presmooth!r}")
    if auto_threshold < 0:
        raise ValueError(f"auto_threshold must be >= 0, got {auto_threshold!r}")
    if cell_size < 0:
        raise ValueError(f"cell_size must be >= 0, got {cell_size!r}")
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    gray = _smoothed(gray, presmooth)
    check(deadline, "pre-smoothing")
    if auto_threshold > 0:
        t = contrast_threshold(gray, auto_threshold)
    if mode == "edges":
        g = EDGE_G if g is None else g
        response = edge_response(gray, t, g, deadline=deadline)
        points = edge_points(gray, response, t, g, deadline=deadline)
    else:
        g = CORNER_G if g is None else g
        response, positive = _corner_map(gray, t, g, mode, deadline, "auto")
        points = corner_peaks(response, nms, candidates=positive)
        for _ in range(fill_steps if max_features is not None else 0):
            if len(points) >= max_features or t * fill_factor < AUTO_THRESHOLD_RANGE[0]:
                break
            t *= fill_factor  # too few corners: a lower t, and its map is the one used
            response, positive = _corner_map(gray, t, g, mode, deadline, "auto")
            points = corner_peaks(response, nms, candidates=positive)
        check(deadline, "corner detection")
    if len(points) == 0:
        return SusanFeatures.empty(t)
    check(deadline, "feature selection")
    strength = response[points[:, 1], points[:, 0]]
    order = _select(points, strength, max_features, min_distance, cell_size, gray.shape)
    check(deadline, "feature selection")
    return _features_at(gray, response, points[order], t, subpixel and mode != "edges")


def _features_at(gray: np.ndarray, response: np.ndarray, points: np.ndarray, t: float,
                 subpixel: bool) -> SusanFeatures:
    """SusanFeatures of the (N, 2) pixel ``points`` (in that order): their response, USAN
    area and centroid at threshold t, and with ``subpixel`` the parabola-fitted positions."""
    rows, cols = points[:, 1], points[:, 0]
    moments = _usan_moments(gray, rows, cols, brightness_lut(t))
    n = moments[:, 0]
    centroid = moments[:, 1:] / n[:, None]
    xy = points.astype(np.float64)
    if subpixel:
        xy += _subpixel_offsets(response, points)
    return SusanFeatures(
        xy=xy.astype(np.float32),
        response=response[rows, cols].astype(np.float32),
        usan_area=(n / 100.0).astype(np.float32),
        centroid_offset=centroid.astype(np.float32),
        threshold=float(t),
    )


def detect_near(gray: np.ndarray, centres: np.ndarray, *, radius: int = 4, t: float = 20,
                g: float | None = None, mode: str = "full", presmooth: float = 0.0,
                subpixel: bool = False, avoid: np.ndarray | None = None,
                avoid_distance: float = 2.0, deadline: float | None = None) -> SusanFeatures:
    """The strongest SUSAN corner in the (2 radius + 1)^2 window around each centre.

    For keeping tracks alive: with a lower ``t`` than :func:`detect`'s, this finds the weaker
    corners where tracked features are expected, at the cost of the windows only. The
    response is the reference's (same ``g``, ``mode``, borders); a window's pick is its
    largest positive response (ties: the first in raster order), picks closer than
    ``avoid_distance`` px to a point of ``avoid`` (the frame's features) or to a stronger
    pick are dropped. Returns the picks strongest first, with their USAN attributes and
    ``threshold`` = t; ``presmooth``, ``subpixel`` and ``deadline`` as in :func:`detect`.
    """
    gray = _smoothed(_check_gray(gray), presmooth)
    if mode not in ("full", "quick"):
        raise ValueError(f"detect_near finds corners: mode must be 'full' or 'quick', got "
                         f"{mode!r}")
    centres = np.asarray(centres, np.float64).reshape(-1, 2)
    if not np.all(np.isfinite(centres)):
        bad = int(np.argwhere(~np.isfinite(centres))[0, 0])
        raise ValueError(f"centres must be finite, got {centres[bad].tolist()} at row {bad}")
    if int(radius) < 0:
        raise ValueError(f"radius must be >= 0, got {radius!r}")
    h, w = gray.shape
    border = 5 if mode == "full" else 7
    if len(centres) == 0 or h <= 2 * border or w <= 2 * border:
        return SusanFeatures.empty(t)
    g = CORNER_G if g is None else g
    span = np.arange(-radius, radius + 1)
    cols = np.rint(centres[:, 0]).astype(np.int64)[:, None, None] + span[None, None, :]
    rows = np.rint(centres[:, 1]).astype(np.int64)[:, None, None] + span[None, :, None]
    cols, rows = np.broadcast_arrays(cols, rows)
    inside = (cols >= border) & (cols < w - border) & (rows >= border) & (rows < h - border)
    flat_index = np.where(inside, rows * w + cols, -1).reshape(len(centres), -1)
    wanted = np.zeros(h * w, bool)  # the windows' pixels, each once, in raster order
    wanted[flat_index[flat_index >= 0]] = True
    candidates = np.flatnonzero(wanted)
    lut = brightness_lut(t)
    response = np.zeros((h, w), np.int32)
    offsets = _offsets_for(w, _RING)
    for block in blocks(candidates.size, deadline, "track rescue"):
        response.ravel()[candidates[block]] = _corner_kernel(
            gray.ravel(), lut, int(g), candidates[block], offsets, w, mode == "full")
    values = np.where(flat_index >= 0, response.ravel()[np.maximum(flat_index, 0)], 0)
    best = values.argmax(axis=1)
    picked = flat_index[np.arange(len(centres)), best][values.max(axis=1) > 0]
    if picked.size == 0:
        return SusanFeatures.empty(t)
    picked = np.unique(picked)
    points = np.stack([picked % w, picked // w], axis=1)
    strength = response.ravel()[picked]
    order = _select(points, strength, None, avoid_distance)
    points = points[order]
    if avoid is not None and len(avoid):
        check(deadline, "track rescue")
        blocked = _pixels_near(np.asarray(avoid, np.float64).reshape(-1, 2), avoid_distance,
                               (h, w))
        points = points[~blocked[points[:, 1], points[:, 0]]]
    if len(points) == 0:
        return SusanFeatures.empty(t)
    return _features_at(gray, response, points, t, subpixel)


def _pixels_near(points: np.ndarray, distance: float, shape: tuple[int, int]) -> np.ndarray:
    """(H, W) bool: the pixels (x, y) less than ``distance`` px from one of ``points``
    ((N, 2) float, x, y), found in each point's box of side 2 distance (O(N d^2), not the
    O(N M) of all pairs)."""
    h, w = shape
    blocked = np.zeros((h, w), bool)
    reach = int(np.ceil(distance))
    span = np.arange(-reach, reach + 1)
    base = np.floor(points).astype(np.int64)
    for dy in span:
        for dx in span:
            x, y = base[:, 0] + dx, base[:, 1] + dy
            close = ((x - points[:, 0]) ** 2 + (y - points[:, 1]) ** 2 < distance * distance)
            close &= (x >= 0) & (x < w) & (y >= 0) & (y < h)
            blocked[y[close], x[close]] = True
    return blocked


def concatenate(first: SusanFeatures, second: SusanFeatures) -> SusanFeatures:
    """``first``'s features followed by ``second``'s (``first``'s threshold)."""
    return SusanFeatures(np.concatenate([first.xy, second.xy]),
                         np.concatenate([first.response, second.response]),
                         np.concatenate([first.usan_area, second.usan_area]),
                         np.concatenate([first.centroid_offset, second.centroid_offset]),
                         first.threshold)
