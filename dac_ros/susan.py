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
returns the points (``corner_peaks``, ``edge_points``); those live in
:mod:`dac_ros.susan_response` (re-exported here), the compiled loops in
:mod:`dac_ros.kernels.susan_kernels`. This module is the detector: its settings
(:class:`SusanConfig`, the pipeline's :class:`~dac_ros.detector.Detector`), its output
(:class:`SusanFeatures`), :func:`detect` (as the pipeline detects) and :func:`susan_features`
(the settings one by one, Smith's defaults).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from typing import Literal, get_args

import cv2
import numpy as np

from .budget import check
from .kernels.gaussian import gaussian_blur
from .kernels.susan_kernels import RING, corner_features, corner_responses, spaced
from .susan_response import (
    CORNER_G,
    EDGE_G,
    MASK_OFFSETS,
    N_MAX,
    brightness_lut,
    check_gray,
    corner_map,
    corner_peaks,
    corner_response,
    edge_points,
    edge_response,
    offsets_for,
    usan_area,
    usan_moments_at,
)

__all__ = [
    "AUTO_THRESHOLD_RANGE",
    "CORNER_G",
    "EDGE_G",
    "MASK_OFFSETS",
    "MODES",
    "N_MAX",
    "SusanConfig",
    "SusanFeatures",
    "brightness_lut",
    "contrast_threshold",
    "corner_peaks",
    "corner_response",
    "detect",
    "edge_points",
    "edge_response",
    "features_at",
    "image_contrast",
    "inside_mask_border",
    "mask_border",
    "susan_features",
    "usan_area",
]

#: Feature kinds of :func:`susan_features`: corners with the reference's false-positive tests,
#: corners without them, edgels.
Mode = Literal["full", "quick", "edges"]
MODES: tuple[Mode, ...] = get_args(Mode)


@dataclass(frozen=True)
class SusanConfig:
    """Settings of :func:`susan_features` (same names and meaning), as the pipeline uses them:
    the pipeline's detector (:class:`~dac_ros.detector.Detector`).

    The defaults are the pipeline's, chosen on ``bench/quality.py``: the strongest 1000
    corners of the image smoothed with sigma 2 px (they repeat better between frames), with
    the threshold set from each frame's contrast (t = 2.75 x image_contrast; ``fill_steps``
    lowers it on frames short of corners, up to 4 times), 5 x 5 non-maximum suppression and
    sub-pixel positions. :meth:`reference` gives the reference program's behaviour (t = 20,
    7 x 7 suppression, no smoothing, integer positions, every feature).
    """

    t: float = 20.0
    g: float | None = None
    mode: Mode = "full"
    nms: int = 5
    max_features: int | None = 1000
    min_distance: float = 0.0
    presmooth: float = 2.0
    auto_threshold: float = 2.75
    subpixel: bool = True
    fill_steps: int = 4
    fill_factor: float = 0.85

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {self.mode!r}")
        if self.nms not in (5, 7):
            raise ValueError(f"nms must be 5 or 7, got {self.nms!r}")
        if self.fill_steps < 0 or not 0 < self.fill_factor < 1:
            raise ValueError(
                f"fill_steps must be >= 0 and fill_factor in (0, 1), got "
                f"{self.fill_steps!r} and {self.fill_factor!r}"
            )

    @classmethod
    def reference(cls) -> SusanConfig:
        """susan2l.c's corner finder: t = 20, default g, no smoothing, no feature limit."""
        return cls(
            nms=7,
            max_features=None,
            presmooth=0.0,
            auto_threshold=0.0,
            subpixel=False,
            fill_steps=0,
        )

    def detect(
        self,
        gray: np.ndarray,
        t: float | None = None,
        *,
        presmoothed: bool = False,
        deadline: float | None = None,
    ) -> SusanFeatures:
        """:func:`susan_features` with these settings; ``t`` overrides the threshold (fixed or auto;
        with ``auto_threshold``, ``fill_steps`` may lower it). ``presmoothed``: ``gray`` is
        already :meth:`presmoothed`'s output.
        """
        settings = dict(asdict(self), deadline=deadline)
        if self.auto_threshold <= 0:
            settings.update(fill_steps=0)  # a fixed t is used as it is
        if t is not None:
            settings.update(t=t, auto_threshold=0.0)
        if presmoothed:
            settings.update(presmooth=0.0)
        return susan_features(gray, **settings)

    def presmoothed(self, gray: np.ndarray) -> np.ndarray:
        """``gray`` smoothed with ``presmooth``, as :meth:`detect` sees it."""
        return _smoothed(check_gray(gray), self.presmooth)

    @property
    def adapts_threshold(self) -> bool:
        """Whether :meth:`threshold_for` follows each image (``auto_threshold`` > 0)."""
        return self.auto_threshold > 0

    @property
    def places_features(self) -> bool:
        """Whether :meth:`features_at` describes given positions: corners, not edgels."""
        return self.mode != "edges"

    def features_at(self, gray: np.ndarray, xy: np.ndarray, t: float) -> SusanFeatures:
        """:func:`features_at` with these settings' ``g`` and ``mode``."""
        return features_at(gray, xy, t=t, g=self.g, mode=self.mode)

    def inside(self, xy: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
        """(N,) bool: the positions :meth:`features_at` can describe
        (:func:`inside_mask_border`).
        """
        return inside_mask_border(xy, shape, self.mode)

    def coarse(self, factor: float, max_features: int) -> SusanConfig:
        """These settings for frames downscaled by ``factor`` (the coarse pass): the smoothing
        scaled with them, at most ``max_features``, no spacing, no fill.
        """
        return replace(
            self,
            max_features=max_features,
            presmooth=self.presmooth / factor,
            min_distance=0.0,
            fill_steps=0,
        )

    def threshold_for(self, gray: np.ndarray, *, presmoothed: bool = False) -> float:
        """The brightness threshold :meth:`detect` starts from on ``gray``: the fixed ``t``,
        or with ``auto_threshold`` k > 0, ``k * image_contrast`` of the pre-smoothed image
        (``fill_steps`` may lower it: ``SusanFeatures.threshold`` is the t used).
        """
        if self.auto_threshold <= 0:
            return float(self.t)
        image = check_gray(gray) if presmoothed else self.presmoothed(gray)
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

    def take(self, index: slice | np.ndarray) -> SusanFeatures:
        """The features at ``index`` (a slice, indices or a mask), same threshold."""
        return SusanFeatures(
            self.xy[index],
            self.response[index],
            self.usan_area[index],
            self.centroid_offset[index],
            self.threshold,
        )

    @classmethod
    def empty(cls, threshold: float = 20.0) -> SusanFeatures:
        """No features (a frame too small for the mask, or a blank one)."""
        return cls(
            np.zeros((0, 2), np.float32),
            np.zeros(0, np.float32),
            np.zeros(0, np.float32),
            np.zeros((0, 2), np.float32),
            float(threshold),
        )


#: Range of the automatic brightness threshold, grey levels.
AUTO_THRESHOLD_RANGE = (2.0, 60.0)


def image_contrast(gray: np.ndarray) -> float:
    """Mean absolute difference between horizontally and vertically adjacent pixels, grey
    levels: ``(mean |I(x+1, y) - I(x, y)| + mean |I(x, y+1) - I(x, y)|) / 2``.

    It scales with the image's gain (a contrast twice as high doubles it) and ignores its
    offset, so a threshold proportional to it gives the same USANs in a dark and a bright
    exposure of one scene. 0 for images smaller than 2 x 2.
    """
    gray = check_gray(gray)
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
    """``cv2.GaussianBlur(gray, (0, 0), sigma, borderType=cv2.BORDER_REFLECT_101)``, the same
    values (:func:`dac_ros.kernels.gaussian.gaussian_blur`); ``gray`` itself for sigma 0.
    """
    if sigma > 0 and min(gray.shape) > 0:
        return gaussian_blur(gray, sigma)
    return gray


def _select(
    points: np.ndarray,
    strength: np.ndarray,
    max_features: int | None,
    min_distance: float,
) -> np.ndarray:
    """Indices of points, strongest first (ties in raster order), optionally spaced and capped.

    Spacing is greedy, strongest first: a point closer than ``min_distance`` (Euclidean, px)
    to a point already kept is dropped. Kept points are binned in a grid of ``min_distance``
    cells, so each test reads the 3 x 3 cells around the point: O(N) overall.
    """
    order = np.lexsort((points[:, 0], points[:, 1], -strength))
    if min_distance > 0 and order.size:
        order = spaced(
            points.astype(np.int64),
            order.astype(np.int64),
            float(min_distance),
            -1 if max_features is None else int(max_features),
        )
    if max_features is not None:
        order = order[:max_features]
    return order


def _subpixel_offsets(response: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(N, 2) float64 peak offsets (dx, dy) from a parabola through the response at each point
    and its two neighbours along each axis: ``d = (R(-1) - R(+1)) / (2 (R(-1) - 2 R(0) +
    R(+1)))``, clipped to [-0.5, 0.5]; 0 where the parabola has no maximum.
    """
    h, w = response.shape
    x, y = points[:, 0], points[:, 1]
    centre = response[y, x].astype(np.float64)
    offsets = np.zeros((len(points), 2))
    for axis, (left, right) in enumerate(
        (
            (response[y, np.maximum(x - 1, 0)], response[y, np.minimum(x + 1, w - 1)]),
            (response[np.maximum(y - 1, 0), x], response[np.minimum(y + 1, h - 1), x]),
        )
    ):
        left, right = left.astype(np.float64), right.astype(np.float64)
        curvature = left - 2 * centre + right
        peaked = curvature < 0
        offsets[peaked, axis] = 0.5 * (left - right)[peaked] / curvature[peaked]
    return np.clip(offsets, -0.5, 0.5)


def detect(
    gray: np.ndarray,
    config: SusanConfig | None = None,
    *,
    t: float | None = None,
    presmoothed: bool = False,
    deadline: float | None = None,
) -> SusanFeatures:
    """SUSAN's features of ``gray`` (H, W) uint8 as the pipeline detects them: with ``config``
    (default ``SusanConfig()``, the pipeline's defaults; ``SusanConfig.reference()`` for
    Smith's program), ``t`` overriding its threshold (:meth:`SusanConfig.detect`).
    :func:`susan_features` takes the settings one by one.

    >>> import numpy as np
    >>> square = np.full((40, 40), 30, np.uint8)
    >>> square[10:30, 10:30] = 220
    >>> sorted(detect(square, SusanConfig.reference()).xy.astype(int).tolist())
    [[10, 10], [10, 29], [29, 10], [29, 29]]
    """
    config = SusanConfig() if config is None else config
    return config.detect(gray, t, presmoothed=presmoothed, deadline=deadline)


def susan_features(
    gray: np.ndarray,
    *,
    t: float = 20,
    g: float | None = None,
    mode: Mode = "full",
    nms: int = 7,
    max_features: int | None = None,
    min_distance: float = 0.0,
    presmooth: float = 0.0,
    auto_threshold: float = 0.0,
    subpixel: bool = False,
    fill_steps: int = 0,
    fill_factor: float = 0.85,
    deadline: float | None = None,
) -> SusanFeatures:
    """SUSAN corners (``mode="full"`` or ``"quick"``) or edgels (``mode="edges"``) of ``gray``
    with these settings; the keyword defaults are Smith's program's (susan2l.c, as
    :meth:`SusanConfig.reference`), the extensions off. :func:`detect` is the detector as
    the pipeline runs it.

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
    >>> sorted(susan_features(square).xy.astype(int).tolist())
    [[10, 10], [10, 29], [29, 10], [29, 29]]
    """
    gray = check_gray(gray)
    if max_features is not None and int(max_features) < 0:
        raise ValueError(f"max_features must be >= 0, got {max_features!r}")
    if min_distance < 0:
        raise ValueError(f"min_distance must be >= 0, got {min_distance!r}")
    if presmooth < 0:
        raise ValueError(f"presmooth must be >= 0, got {presmooth!r}")
    if auto_threshold < 0:
        raise ValueError(f"auto_threshold must be >= 0, got {auto_threshold!r}")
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
        moments = None
    else:
        g = CORNER_G if g is None else g
        response, positive, moments = corner_map(gray, t, g, mode, deadline, "auto")
        points = corner_peaks(response, nms, candidates=positive)
        for _ in range(fill_steps if max_features is not None else 0):
            if (
                max_features is None
                or len(points) >= max_features
                or t * fill_factor < AUTO_THRESHOLD_RANGE[0]
            ):
                break
            t *= fill_factor  # too few corners: a lower t, and its map is the one used
            response, positive, moments = corner_map(gray, t, g, mode, deadline, "auto")
            points = corner_peaks(response, nms, candidates=positive)
        check(deadline, "corner detection")
    if len(points) == 0:
        return SusanFeatures.empty(t)
    check(deadline, "feature selection")
    strength = response[points[:, 1], points[:, 0]]
    order = _select(points, strength, max_features, min_distance)
    check(deadline, "feature selection")
    return _peak_features(
        gray,
        response,
        points[order],
        t,
        subpixel and mode != "edges",
        None if moments is None else (g, moments),
    )


def _peak_features(
    gray: np.ndarray,
    response: np.ndarray,
    points: np.ndarray,
    t: float,
    subpixel: bool,
    corner_moments: tuple[float, tuple[np.ndarray, np.ndarray]] | None = None,
) -> SusanFeatures:
    """SusanFeatures of the (N, 2) pixel ``points`` (in that order): their response, USAN
    area and centroid at threshold t, and with ``subpixel`` the parabola-fitted positions.
    ``corner_moments``: ``(g, (moment_x, moment_y))`` of a corner map whose response is
    ``g - n`` at the points, to read the USANs from (:func:`corner_map`'s vector kernel)
    instead of summing them again; the same integers either way.
    """
    rows, cols = points[:, 1], points[:, 0]
    if corner_moments is not None:
        g, (moment_x, moment_y) = corner_moments
        xy, values, areas, centroids = corner_features(
            response,
            moment_x,
            moment_y,
            int(g),
            np.ascontiguousarray(cols, np.int64),
            np.ascontiguousarray(rows, np.int64),
            subpixel,
        )
        return SusanFeatures(xy, values, areas, centroids, float(t))
    moments = usan_moments_at(gray, rows, cols, brightness_lut(t))
    n, sums = moments[:, 0], moments[:, 1:]
    centroid = sums / n[:, None]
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


def features_at(
    gray: np.ndarray,
    xy: np.ndarray,
    *,
    t: float = 20,
    g: float | None = None,
    mode: str = "full",
) -> SusanFeatures:
    """SusanFeatures at the given (N, 2) sub-pixel positions ``xy`` (x, y), in that order:
    positions as given, the response, USAN area and centroid of the nearest pixel at threshold
    t. The response may be <= 0: the point need not be a corner (the track rescue places
    features by image alignment). ``gray`` is read as it is (no presmoothing).

    Raises ValueError for a position whose nearest pixel is within :func:`mask_border` px of
    an edge (the mask would leave the image) or that is not finite.
    """
    gray = check_gray(gray)
    if mode not in ("full", "quick"):
        raise ValueError(f"features_at reads corners: mode must be 'full' or 'quick', got {mode!r}")
    xy = np.asarray(xy, np.float64).reshape(-1, 2)
    outside = ~inside_mask_border(xy, gray.shape, mode)
    if outside.any():
        bad = int(np.flatnonzero(outside)[0])
        raise ValueError(
            f"xy[{bad}] = {xy[bad].tolist()} is not at least {mask_border(mode)} px inside "
            f"the {gray.shape[1]}x{gray.shape[0]} image"
        )
    if len(xy) == 0:
        return SusanFeatures.empty(t)
    w = gray.shape[1]
    cols, rows = np.rint(xy[:, 0]).astype(np.int64), np.rint(xy[:, 1]).astype(np.int64)
    g = CORNER_G if g is None else g
    lut = brightness_lut(t)
    response = corner_responses(
        gray.ravel(), lut, int(g), rows * w + cols, offsets_for(w, RING), w, mode == "full"
    )
    moments = usan_moments_at(gray, rows, cols, lut)
    n = moments[:, 0]
    return SusanFeatures(
        xy=xy.astype(np.float32),
        response=np.asarray(response, np.float32),
        usan_area=(n / 100.0).astype(np.float32),
        centroid_offset=(moments[:, 1:] / n[:, None]).astype(np.float32),
        threshold=float(t),
    )


def mask_border(mode: str) -> int:
    """Least distance (px) from a feature's pixel to the image edge in ``mode``: the mask's
    reach, and the quick mode's wider margin, as the reference's loops keep.
    """
    return 7 if mode == "quick" else 5


def inside_mask_border(xy: np.ndarray, shape: tuple[int, int], mode: str) -> np.ndarray:
    """(N,) bool: which (N, 2) positions (x, y) have their nearest pixel at least
    :func:`mask_border` px from every edge of an image of ``shape`` (H, W).
    """
    xy = np.asarray(xy, np.float64).reshape(-1, 2)
    border, (h, w) = mask_border(mode), shape
    with np.errstate(invalid="ignore"):
        cols, rows = np.rint(xy[:, 0]), np.rint(xy[:, 1])
        return (cols >= border) & (cols < w - border) & (rows >= border) & (rows < h - border)


def concatenate(first: SusanFeatures, second: SusanFeatures) -> SusanFeatures:
    """``first``'s features followed by ``second``'s (``first``'s threshold)."""
    return SusanFeatures(
        np.concatenate([first.xy, second.xy]),
        np.concatenate([first.response, second.response]),
        np.concatenate([first.usan_area, second.usan_area]),
        np.concatenate([first.centroid_offset, second.centroid_offset]),
        first.threshold,
    )
