"""Per-feature attribute vectors for DAC (Cirrincione & Cirrincione 2007, sec. 2).

The paper attaches to every SUSAN feature: intensity, edgeness, positive and negative
cornerness (Weng, Huang & Ahuja 1993), USAN area and USAN centre of gravity (Smith & Brady
1997), Moravec's interest measure (Moravec 1979), the Laplacian with 3x3 and 5x5 masks and the
second derivatives along and across the gradient (Beaudet 1978), and the feature coordinates
"weighted far less than the other attributes".

Derivatives are those of the image smoothed by a Gaussian of ``sigma`` px. Only the patches
around the features are read: each derivative mask is pre-convolved with the Gaussian and
applied to the ``(N, k, k)`` stack of raw patches in one matrix product, so the cost grows with
the number of features, not the image size (and equals smoothing the frame first, up to the
Gaussian's 3-sigma truncation). Units: grey levels, pixels (``I_x`` in grey levels / px,
second derivatives in grey levels / px^2).

Columns are then normalised per frame pair (:func:`normalise_pair`): robust standardisation
shared by the two frames, so distances between frames stay comparable, times a weight per
attribute.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

import cv2
import numpy as np
from numba import njit

from .budget import BLOCK, blocks, check
from .prior import homography_jacobians, transformed
from .susan import SusanFeatures

__all__ = [
    "ATTRIBUTE_NAMES",
    "DEFAULT_ATTRIBUTES",
    "PAPER_ATTRIBUTES",
    "AttributeConfig",
    "attributes_seen_from",
    "compute_attributes",
    "normalise_pair",
    "orientations",
    "oriented_patches",
]

#: The paper's attribute list (sec. 2), one column each, in column order.
PAPER_ATTRIBUTES = (
    "intensity",  # I at the feature, grey levels (raw image)
    "edgeness",  # |grad I| (Weng et al.), grey levels / px
    "cornerness_pos",  # max(I_tt, 0): |grad I| times the turn rate of the gradient direction
    "cornerness_neg",  # max(-I_tt, 0)
    "usan_area",  # n / 100, mask pixels (SUSAN)
    "usan_cx",  # USAN centroid offset, px (SUSAN)
    "usan_cy",
    "moravec",  # min over shifts of the windowed squared difference, grey levels^2
    "laplacian3",  # I_xx + I_yy with 3x3 masks (Beaudet)
    "laplacian5",  # I_xx + I_yy with 5x5 masks
    "i_nn",  # second derivative along the gradient
    "i_tt",  # second derivative across the gradient (along the edge)
    "x",  # column, px
    "y",  # row, px
)
#: Every attribute this module can compute: the paper's, plus "patch", a family of columns
#: (the feature's normalised neighbourhood, see :func:`_patch_descriptor`) -- the paper allows
#: "as many attributes as desired".
ATTRIBUTE_NAMES = (*PAPER_ATTRIBUTES, "patch")
#: The set the benchmarks found best on consecutive real frames (docs/design.md, "Attributes"):
#: coordinates first (they end DAC's distance sums early), then the 13x13 patch.
DEFAULT_ATTRIBUTES = ("x", "y", "patch")
_FIXED_SCALE = {"x", "y", "patch"}  # not standardised by normalise_pair (see there)

_MORAVEC_SHIFTS = ((1, 0), (0, 1), (1, 1), (-1, 1))  # (dx, dy)


@dataclass(frozen=True)
class AttributeConfig:
    """Which attributes, how they are computed and how much each weighs.

    ``names`` selects columns of :data:`ATTRIBUTE_NAMES` (order kept as given).
    ``weights`` maps a name to its weight after standardisation (default 1.0, and
    ``coordinate_weight`` for ``x`` and ``y``; a family's weight applies to each of its
    columns). ``coordinate_scale`` (px) is the unit of the coordinates: x and y enter as
    ``coordinate_weight * x / coordinate_scale``. ``sigma`` is the Gaussian smoothing (px)
    before derivatives; ``moravec_window`` the side of Moravec's window (3 or 5);
    ``patch_radius``/``patch_step`` the patch family's half size and sampling step (px).

    The defaults are the pipeline's (:data:`DEFAULT_ATTRIBUTES`, coordinates at full weight);
    :meth:`paper` gives the paper's list with lightly weighted coordinates.
    """

    names: tuple[str, ...] = DEFAULT_ATTRIBUTES
    weights: dict[str, float] = field(default_factory=dict)
    coordinate_weight: float = 1.25
    coordinate_scale: float = 50.0
    sigma: float = 1.0
    moravec_window: int = 3
    patch_radius: int = 6
    patch_step: int = 3

    @classmethod
    def paper(cls, **changes: Any) -> AttributeConfig:
        """The paper's attribute vector (sec. 2): :data:`PAPER_ATTRIBUTES`, coordinates
        weighted 0.1 ("lightly weighted").
        """
        return cls(**{"names": PAPER_ATTRIBUTES, "coordinate_weight": 0.1, **changes})

    def __post_init__(self) -> None:
        unknown = [n for n in self.names if n not in ATTRIBUTE_NAMES]
        if unknown:
            raise ValueError(f"unknown attribute names {unknown}; known: {list(ATTRIBUTE_NAMES)}")
        if not self.names:
            raise ValueError("at least one attribute name is needed")
        bad = [n for n in self.weights if n not in self.names]
        if bad:
            raise ValueError(f"weights given for attributes not selected: {bad}")
        if self.sigma < 0:
            raise ValueError(f"sigma must be >= 0, got {self.sigma!r}")
        if self.moravec_window not in (3, 5):
            raise ValueError(f"moravec_window must be 3 or 5, got {self.moravec_window!r}")
        if not self.coordinate_scale > 0:
            raise ValueError(f"coordinate_scale must be > 0, got {self.coordinate_scale!r}")
        if self.patch_radius < 1 or self.patch_step < 1 or self.patch_step > self.patch_radius:
            raise ValueError(
                f"patch_radius >= patch_step >= 1 needed, got "
                f"{self.patch_radius!r}, {self.patch_step!r}"
            )

    @property
    def patch_columns(self) -> int:
        """Columns of the patch descriptor: one per sample of its square grid."""
        return (2 * (self.patch_radius // self.patch_step) + 1) ** 2

    def column_names(self) -> list[str]:
        """One label per output column (families expand: ``patch[0]``, ``patch[1]``, ...)."""
        columns = []
        for name in self.names:
            if name == "patch":
                columns += [f"patch[{k}]" for k in range(self.patch_columns)]
            else:
                columns.append(name)
        return columns

    def weight_vector(self) -> np.ndarray:
        """Per-column weight (coordinates also divided by ``coordinate_scale``)."""
        weights = []
        for name in self.names:
            if name in ("x", "y"):
                weight = self.weights.get(name, self.coordinate_weight)
                weights.append(weight / self.coordinate_scale)
            elif name == "patch":
                weights += [self.weights.get(name, 1.0)] * self.patch_columns
            else:
                weights.append(self.weights.get(name, 1.0))
        return np.array(weights, np.float64)

    def fixed_scale_columns(self) -> np.ndarray:
        """Columns that keep their own units in :func:`normalise_pair` (coordinates, patch)."""
        return np.array(
            [
                n in _FIXED_SCALE
                for n in self.names
                for _ in range(self.patch_columns if n == "patch" else 1)
            ],
            bool,
        )


def _deriv_mask(order_x: int, order_y: int, size: int) -> np.ndarray:
    """(size, size) correlation mask giving d^(ox+oy) I / dx^ox dy^oy (cv2.getDerivKernels).

    The first-derivative kernel is [-1, 0, 1] / 2 (positive towards +x / +y).
    """
    kx, ky = cv2.getDerivKernels(order_x, order_y, size, normalize=True)
    return np.outer(ky.ravel(), kx.ravel())


_DERIVATIVES = (
    ("ix", 1, 0, 3),
    ("iy", 0, 1, 3),
    ("ixx", 2, 0, 3),
    ("iyy", 0, 2, 3),
    ("ixy", 1, 1, 3),
    ("ixx5", 2, 0, 5),
    ("iyy5", 0, 2, 5),
)


@lru_cache(maxsize=8)
def _smoothed_masks(sigma: float) -> np.ndarray:
    """(7, 2R+1, 2R+1) masks: each derivative mask convolved with a Gaussian of ``sigma`` px.

    Applying them to raw patches equals taking the derivatives of the smoothed image (the
    Gaussian is truncated at 3 sigma), without smoothing the whole frame.
    """
    g_radius = int(np.ceil(3 * sigma)) if sigma > 0 else 0
    gauss = cv2.getGaussianKernel(2 * g_radius + 1, sigma).ravel() if sigma > 0 else np.ones(1)
    gauss2d = np.outer(gauss, gauss)
    radius = g_radius + 2
    masks = []
    for _, ox, oy, size in _DERIVATIVES:
        deriv = np.zeros((2 * radius + 1,) * 2)
        off = radius - size // 2
        deriv[off : off + size, off : off + size] = _deriv_mask(ox, oy, size)
        # correlation of the smoothed image = correlation with (deriv correlated by gauss)
        masks.append(cv2.filter2D(deriv, -1, gauss2d[::-1, ::-1], borderType=cv2.BORDER_CONSTANT))
    return np.stack(masks)


class _PaddedImage:
    """The frame, border-reflected once, from which every attribute reads its patches."""

    def __init__(self, image: np.ndarray, pad: int):
        self.pad = pad
        self.padded = cv2.copyMakeBorder(image, pad, pad, pad, pad, cv2.BORDER_REFLECT_101)

    def patches(self, rows: np.ndarray, cols: np.ndarray, radius: int) -> np.ndarray:
        """(N, 2r+1, 2r+1) float32 patches centred on (rows, cols)."""
        grid = np.arange(-radius, radius + 1) + self.pad
        return self.padded[
            rows[:, None, None] + grid[None, :, None], cols[:, None, None] + grid[None, None, :]
        ].astype(np.float32)


def compute_attributes(
    gray: np.ndarray,
    features: SusanFeatures,
    config: AttributeConfig = AttributeConfig(),
    *,
    deadline: float | None = None,
    patch_source: np.ndarray | None = None,
) -> np.ndarray:
    """Raw (unnormalised) attribute matrix of the features of one frame.

    Parameters
    ----------
    gray : (H, W) uint8
        The frame the features were detected in.
    features : SusanFeatures
        Positions (x = column, y = row, px) and the SUSAN attributes.
    config : AttributeConfig
    deadline : float, optional
        ``time.perf_counter()`` value; checked between columns and blocks of features,
        raising :class:`~dac_ros.budget.OverBudget` once passed.
    patch_source : ndarray, optional
        :func:`patch_source` of ``gray`` and ``config``, if already made.

    Returns
    -------
    (N, len(config.column_names())) float64, columns in ``config.names`` order. With
    g = |grad I| and the Hessian entries on the smoothed image:
    ``I_nn = (Ix^2 Ixx + 2 Ix Iy Ixy + Iy^2 Iyy) / g^2``,
    ``I_tt = (Iy^2 Ixx - 2 Ix Iy Ixy + Ix^2 Iyy) / g^2`` (both 0 where g^2 < 1e-6),
    cornerness = I_tt (Kitchen-Rosenfeld: g times the rate of change of the gradient
    direction along the edge) split by sign, and Moravec
    ``V = min_s sum_window (I(p + s) - I(p))^2`` over s in {(1,0), (0,1), (1,1), (-1,1)}.
    The scalar attributes are read at the pixel nearest to each (sub-pixel) position, the
    patch family at the position itself (bilinear).
    """
    if not isinstance(gray, np.ndarray) or gray.ndim != 2 or gray.dtype != np.uint8:
        raise ValueError("gray must be an (H, W) uint8 array")
    n_features = len(features)
    if n_features == 0:
        return np.zeros((0, len(config.column_names())), np.float64)
    if not np.all(np.isfinite(features.xy)):
        bad = int(np.argwhere(~np.isfinite(features.xy))[0, 0])
        raise ValueError(
            f"feature positions must be finite, got {features.xy[bad].tolist()} at feature {bad}"
        )
    cols = np.clip(np.rint(features.xy[:, 0]).astype(np.int64), 0, gray.shape[1] - 1)
    rows = np.clip(np.rint(features.xy[:, 1]).astype(np.int64), 0, gray.shape[0] - 1)
    masks = _smoothed_masks(float(config.sigma))
    mask_radius = masks.shape[1] // 2
    image = _PaddedImage(gray, max(mask_radius, config.moravec_window // 2 + 1))
    derived: dict[str, np.ndarray] = {}

    def derivative(name: str) -> np.ndarray:
        """The derivative-based quantities, computed once and only if a column needs them."""
        if not derived:
            derived.update(_derivatives(image.patches(rows, cols, mask_radius), masks))
        return derived[name]

    columns: dict[str, Callable[[], np.ndarray]] = {
        "intensity": lambda: gray[rows, cols].astype(np.float64),
        "edgeness": lambda: np.sqrt(derivative("grad2")),
        "cornerness_pos": lambda: np.maximum(derivative("i_tt"), 0.0),
        "cornerness_neg": lambda: np.maximum(-derivative("i_tt"), 0.0),
        "usan_area": lambda: features.usan_area.astype(np.float64),
        "usan_cx": lambda: features.centroid_offset[:, 0].astype(np.float64),
        "usan_cy": lambda: features.centroid_offset[:, 1].astype(np.float64),
        "moravec": lambda: _moravec(image, rows, cols, config.moravec_window),
        "laplacian3": lambda: derivative("laplacian3"),
        "laplacian5": lambda: derivative("laplacian5"),
        "i_nn": lambda: derivative("i_nn"),
        "i_tt": lambda: derivative("i_tt"),
        "x": lambda: features.xy[:, 0].astype(np.float64),
        "y": lambda: features.xy[:, 1].astype(np.float64),
    }
    out = np.empty((n_features, len(config.column_names())))
    at = 0
    for name in config.names:
        check(deadline, "attributes")
        if name == "patch":  # written in place: at its largest it is hundreds of MB
            width = config.patch_columns
            _patch_descriptor(
                gray,
                features.xy,
                config,
                deadline,
                out=out[:, at : at + width],
                source=patch_source,
            )
        else:
            width = 1
            out[:, at] = columns[name]()
        at += width
    return out


def _derivatives(patches: np.ndarray, masks: np.ndarray) -> dict[str, np.ndarray]:
    """(N,) each: the squared gradient ``grad2``, ``laplacian3`` / ``laplacian5`` and the
    second directional derivatives ``i_nn``, ``i_tt`` (:func:`compute_attributes`) from the
    features' (N, k, k) ``patches`` and the (7, k, k) derivative ``masks``
    (:func:`_smoothed_masks`: Ix, Iy, Ixx, Iyy, Ixy and the 5-point Ixx, Iyy).
    """
    derivs = masks.reshape(len(masks), -1) @ patches.reshape(len(patches), -1).T
    ix, iy, ixx, iyy, ixy, ixx5, iyy5 = derivs.astype(np.float64)
    grad2 = ix * ix + iy * iy
    flat = grad2 < 1e-6
    safe = np.where(flat, 1.0, grad2)
    return {
        "grad2": grad2,
        "laplacian3": ixx + iyy,
        "laplacian5": ixx5 + iyy5,
        "i_nn": np.where(flat, 0.0, (ix * ix * ixx + 2 * ix * iy * ixy + iy * iy * iyy) / safe),
        "i_tt": np.where(flat, 0.0, (iy * iy * ixx - 2 * ix * iy * ixy + ix * ix * iyy) / safe),
    }


def attributes_seen_from(
    gray: np.ndarray,
    features: SusanFeatures,
    attributes: np.ndarray,
    homography: np.ndarray,
    config: AttributeConfig = AttributeConfig(),
    *,
    deadline: float | None = None,
    patch_source: np.ndarray | None = None,
) -> np.ndarray:
    """The features of one frame described as seen from another frame's geometry.

    ``homography`` H maps the other (reference) frame's pixels to this frame's:
    ``p ~ H q``. Each feature at p is given the attributes it would have at
    ``q = H^-1 p`` in a frame aligned with the reference one:

    - ``x``, ``y``: q, px;
    - ``patch``: this frame sampled at ``p + J (u, v)`` for the patch offsets (u, v), where
      ``J = dp/dq`` is H's Jacobian at q, so a rotation or a scale change between the frames
      does not change the patch of a point;
    - ``usan_cx``, ``usan_cy``: the centroid offset c mapped back, ``J^-1 c``;
    - every other column is invariant to rotation and is kept.

    Parameters
    ----------
    gray : (H, W) uint8
        This frame.
    features : SusanFeatures
        Its features, (N,) of them.
    attributes : (N, d) float
        Their raw attributes (:func:`compute_attributes` with ``config``); not modified.
    homography : (3, 3) float
        Reference frame px -> this frame px.
    config : AttributeConfig
    deadline, patch_source : optional
        As in :func:`compute_attributes`.

    Returns
    -------
    (N, d) float64, a new matrix.
    """
    H = np.asarray(homography, np.float64)
    if H.shape != (3, 3) or not np.all(np.isfinite(H)):
        raise ValueError(f"homography must be a finite (3, 3) array, got {H!r}")
    out = np.array(attributes, np.float64, copy=True)
    if len(features) == 0:
        return out
    p = features.xy.astype(np.float64)
    try:
        q = transformed(np.linalg.inv(H), p)
    except np.linalg.LinAlgError:
        raise ValueError(f"homography must be invertible, got {H.tolist()}") from None
    jacobian = homography_jacobians(H, q)
    columns = config.column_names()
    for name, column in (("x", 0), ("y", 1)):
        if name in columns:
            out[:, columns.index(name)] = q[:, column]
    if "usan_cx" in columns and "usan_cy" in columns:
        c = np.stack([out[:, columns.index("usan_cx")], out[:, columns.index("usan_cy")]], 1)
        c = np.linalg.solve(jacobian, c[:, :, None])[:, :, 0]
        out[:, columns.index("usan_cx")], out[:, columns.index("usan_cy")] = c[:, 0], c[:, 1]
    if "patch" in config.names:
        at = columns.index("patch[0]")
        width = config.patch_columns
        _patch_descriptor(
            gray,
            features.xy,
            config,
            deadline,
            out=out[:, at : at + width],
            jacobian=jacobian,
            source=patch_source,
        )
    return out


def orientations(
    gray: np.ndarray,
    features: SusanFeatures,
    config: AttributeConfig = AttributeConfig(),
    *,
    source: np.ndarray | None = None,
) -> np.ndarray:
    """(N,) rad: each feature's direction, that of its intensity centroid (Rosin 1999, as
    ORB orients BRIEF): ``theta = atan2(m01, m10)`` with ``m10 = sum u I(p + (u, v))``,
    ``m01 = sum v I(p + (u, v))`` over the integer offsets of the disc ``u^2 + v^2 <=
    patch_radius^2``, on the image the patch family samples (``source``: :func:`patch_source`,
    made here if not given). A turn
    of the frame by phi turns every direction by phi (up to the disc's sampling).
    """
    source = patch_source(gray, config) if source is None else source
    if len(features) == 0:
        return np.zeros(0, np.float64)
    radius = config.patch_radius
    offsets = np.arange(-radius, radius + 1, dtype=np.float64)
    samples = _bilinear_grid(source, features.xy.astype(np.float64) + radius + 2, offsets)
    u, v = (grid.ravel() for grid in np.meshgrid(offsets, offsets))  # (v outer, as sampled)
    disc = u * u + v * v <= radius * radius
    samples = samples[:, disc]
    return np.arctan2(samples @ v[disc], samples @ u[disc])


def oriented_patches(
    gray: np.ndarray,
    features: SusanFeatures,
    config: AttributeConfig = AttributeConfig(),
    *,
    deadline: float | None = None,
    source: np.ndarray | None = None,
    scale: float = 1.0,
) -> np.ndarray:
    """(N, P) float64: the patch family (:func:`_patch_descriptor`) sampled in each
    feature's own frame, at ``p + scale R(theta) (u, v)`` with theta its
    :func:`orientations`, so that a turn of the frame (any angle) leaves the patch of a point
    unchanged (and a zoom by ``scale``, given it).
    """
    source = patch_source(gray, config) if source is None else source
    theta = orientations(gray, features, config, source=source)
    c, s = scale * np.cos(theta), scale * np.sin(theta)
    rotations = np.stack([np.stack([c, -s], axis=1), np.stack([s, c], axis=1)], axis=1)
    return _patch_descriptor(gray, features.xy, config, deadline, jacobian=rotations, source=source)


def _patch_sigma(config: AttributeConfig) -> float:
    """Smoothing of the patch family: at least half the sampling step (anti-aliasing)."""
    return max(config.sigma, 0.5 * config.patch_step)


def patch_source(gray: np.ndarray, config: AttributeConfig) -> np.ndarray:
    """The image the patch family samples: ``gray`` (H, W) uint8 with a border of
    ``patch_radius + 2`` px reflected (``BORDER_REFLECT_101``), smoothed with a Gaussian of
    sigma :func:`_patch_sigma` px, float32 (H + 2 pad, W + 2 pad). Made once per frame, it
    can be passed to :func:`compute_attributes` and :func:`attributes_seen_from` of that frame
    (``patch_source=``) so they do not smooth it again.
    """
    sigma = _patch_sigma(config)
    g_radius = int(np.ceil(3 * sigma))
    pad = config.patch_radius + 2
    kernel = cv2.getGaussianKernel(2 * g_radius + 1, sigma)
    return cv2.sepFilter2D(
        cv2.copyMakeBorder(gray, pad, pad, pad, pad, cv2.BORDER_REFLECT_101),
        cv2.CV_32F,
        kernel,
        kernel,
        borderType=cv2.BORDER_REFLECT_101,
    )


def _patch_descriptor(
    gray: np.ndarray,
    xy: np.ndarray,
    config: AttributeConfig,
    deadline: float | None = None,
    out: np.ndarray | None = None,
    jacobian: np.ndarray | None = None,
    source: np.ndarray | None = None,
) -> np.ndarray:
    """(N, P) normalised neighbourhood: the frame (border reflected) smoothed with a Gaussian
    of sigma :func:`_patch_sigma` (:func:`patch_source`; ``source``: that image, already
    made), read by bilinear interpolation at the sub-pixel
    points ``xy + (u, v)`` for u, v in ``-patch_radius..patch_radius`` every ``patch_step`` px,
    minus its mean, divided by its norm (unit length, so patch distances lie in [0, 2] and do
    not change with brightness or contrast). At integer positions the samples are the
    smoothed frame's pixels. With ``jacobian`` ((N, 2, 2)) the offsets of feature n are
    ``jacobian[n] @ (u, v)`` (see :func:`attributes_seen_from`). Written into ``out``
    ((N, P) float64) when given.
    """
    radius, step = config.patch_radius, config.patch_step
    pad = radius + 2
    if source is None:
        padded = patch_source(gray, config)
    else:
        padded = source
        expected = (gray.shape[0] + 2 * pad, gray.shape[1] + 2 * pad)
        if padded.shape != expected or padded.dtype != np.float32:
            raise ValueError(
                f"patch_source must be patch_source(gray, config): float32 {expected}, got "
                f"{padded.dtype} {padded.shape}"
            )
    offsets = (np.arange(-(radius // step), radius // step + 1) * step).astype(np.float64)
    points = xy.astype(np.float64) + pad
    flat = np.empty((len(points), len(offsets) ** 2)) if out is None else out
    for block in blocks(len(points), deadline, "attributes", size=_PATCH_BLOCK):
        if jacobian is None:
            samples = _bilinear_grid(padded, points[block], offsets)
        else:
            samples = _bilinear_mapped(padded, points[block], offsets, jacobian[block])
        samples -= samples.mean(axis=1, keepdims=True)
        norm = np.linalg.norm(samples, axis=1, keepdims=True)
        flat[block] = samples / np.where(norm > 1e-9, norm, 1.0)
    return flat


#: Features per deadline check of the patch family (about 1 ms of work at its largest size).
_PATCH_BLOCK = 256


@njit(cache=True, nogil=True)
def _bilinear_grid(  # pragma: no cover
    image: np.ndarray, points: np.ndarray, offsets: np.ndarray
) -> np.ndarray:
    """(N, S*S) bilinear samples of ``image`` at ``points[n] + (offsets[u], offsets[v])``,
    row by row (v outer); positions are clamped to the image (in floating point, before the
    conversion to int, so that no position can index outside it). ``image`` is at least 2x2.
    """
    samples = np.empty((points.shape[0], offsets.shape[0] * offsets.shape[0]))
    last_x, last_y = image.shape[1] - 2, image.shape[0] - 2
    for n in range(points.shape[0]):
        k = 0
        for v in range(offsets.shape[0]):
            y = min(max(points[n, 1] + offsets[v], 0.0), last_y + 1.0)
            y0 = min(int(y), last_y)
            fy = y - y0
            for u in range(offsets.shape[0]):
                x = min(max(points[n, 0] + offsets[u], 0.0), last_x + 1.0)
                x0 = min(int(x), last_x)
                fx = x - x0
                top = image[y0, x0] * (1 - fx) + image[y0, x0 + 1] * fx
                bottom = image[y0 + 1, x0] * (1 - fx) + image[y0 + 1, x0 + 1] * fx
                samples[n, k] = top * (1 - fy) + bottom * fy
                k += 1
    return samples


@njit(cache=True, nogil=True)
def _bilinear_mapped(  # pragma: no cover
    image: np.ndarray, points: np.ndarray, offsets: np.ndarray, jacobian: np.ndarray
) -> np.ndarray:
    """As :func:`_bilinear_grid`, with the offsets of point n mapped by ``jacobian[n]``
    ((N, 2, 2)): the sample (u, v) is at ``points[n] + jacobian[n] @ (offsets[u], offsets[v])``.
    Positions are clamped to the image the same way (non-finite ones to its corner).
    """
    samples = np.empty((points.shape[0], offsets.shape[0] * offsets.shape[0]))
    last_x, last_y = image.shape[1] - 2, image.shape[0] - 2
    for n in range(points.shape[0]):
        k = 0
        for v in range(offsets.shape[0]):
            for u in range(offsets.shape[0]):
                x = points[n, 0] + jacobian[n, 0, 0] * offsets[u] + jacobian[n, 0, 1] * offsets[v]
                y = points[n, 1] + jacobian[n, 1, 0] * offsets[u] + jacobian[n, 1, 1] * offsets[v]
                x = min(max(x, 0.0), last_x + 1.0) if x == x else 0.0
                y = min(max(y, 0.0), last_y + 1.0) if y == y else 0.0
                x0, y0 = min(int(x), last_x), min(int(y), last_y)
                fx, fy = x - x0, y - y0
                top = image[y0, x0] * (1 - fx) + image[y0, x0 + 1] * fx
                bottom = image[y0 + 1, x0] * (1 - fx) + image[y0 + 1, x0 + 1] * fx
                samples[n, k] = top * (1 - fy) + bottom * fy
                k += 1
    return samples


def _moravec(image: _PaddedImage, rows: np.ndarray, cols: np.ndarray, window: int) -> np.ndarray:
    """Moravec interest: min over the four shifts of the windowed sum of squared differences."""
    half = window // 2
    patch = image.patches(rows, cols, half + 1)  # window plus one pixel for the shift
    centre = patch[:, 1:-1, 1:-1]
    scores = []
    for dx, dy in _MORAVEC_SHIFTS:
        shifted = patch[:, 1 + dy : patch.shape[1] - 1 + dy, 1 + dx : patch.shape[2] - 1 + dx]
        scores.append(((shifted - centre) ** 2).sum(axis=(1, 2)))
    return np.min(scores, axis=0).astype(np.float64)


def normalise_pair(
    attributes1: np.ndarray,
    attributes2: np.ndarray,
    config: AttributeConfig = AttributeConfig(),
    *,
    deadline: float | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Standardise both frames' attributes with shared robust statistics, then weight them.

    For each scalar column j over the union of both frames' rows:
    ``z = w_j * (v - median_j) / s_j`` with ``s_j = 1.4826 * MAD_j`` (the standard deviation
    for Gaussian data), falling back to the standard deviation, then 1, when it is 0.
    Coordinates and the patch family keep their own units (``z = w_j * v``, with the
    coordinates' weight already divided by ``coordinate_scale``), so a pixel of motion costs
    the same in every frame pair.

    Parameters
    ----------
    attributes1, attributes2 : (N1, d), (N2, d) float
        Raw attribute vectors of the two frames (:func:`compute_attributes`).
    config : AttributeConfig
        The configuration that computed them (column layout and weights).
    deadline : float, optional
        ``time.perf_counter()`` value; checked between blocks of columns, raising
        :class:`~dac_ros.budget.OverBudget` once passed.

    Returns
    -------
    z1, z2 : (N1, d), (N2, d) float64
        Weighted, standardised vectors: DAC's inputs and initial weights.
    scales : (d,) float64
        The ``s_j`` used (1 for fixed-scale columns).
    """
    attributes1 = np.asarray(attributes1, np.float64)
    attributes2 = np.asarray(attributes2, np.float64)
    d = len(config.column_names())
    for label, a in (("attributes1", attributes1), ("attributes2", attributes2)):
        if a.ndim != 2 or a.shape[1] != d:
            raise ValueError(f"{label} must have shape (N, {d}), got {a.shape}")
    rows = len(attributes1) + len(attributes2)
    if rows == 0:
        return attributes1.copy(), attributes2.copy(), np.ones(d)
    centre, scale = np.zeros(d), np.ones(d)  # the fixed-scale columns' (all, by default)
    free = np.flatnonzero(~config.fixed_scale_columns())
    # statistics over blocks of >= 64 columns (rows stay contiguous enough to read fast) ...
    size = max(64, 16 * BLOCK // rows)
    for block in blocks(len(free), deadline, "attribute normalisation", size=size):
        columns = free[block]
        both = np.vstack([attributes1[:, columns], attributes2[:, columns]])
        centre[columns] = np.median(both, axis=0)
        mad = 1.4826 * np.median(np.abs(both - centre[columns]), axis=0)
        std = both.std(axis=0)
        scale[columns] = np.where(mad > 1e-12, mad, np.where(std > 1e-12, std, 1.0))
    weights = config.weight_vector()
    # ... and the weighted vectors over blocks of rows
    z1, z2 = np.empty(attributes1.shape), np.empty(attributes2.shape)
    for source, z in ((attributes1, z1), (attributes2, z2)):
        for block in blocks(
            len(source), deadline, "attribute normalisation", size=max(1, 16 * BLOCK // d)
        ):
            z[block] = (source[block] - centre) / scale * weights
    return z1, z2, scale
