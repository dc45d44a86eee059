"""A camera driving through a textured 3D scene, ray-cast with NumPy: frames with exact
motion *and* visibility for every pixel (test and benchmark data, like
:mod:`dac_ros.synthetic_sequence`).

The scene is a set of textured rectangles, each perpendicular to a world axis (a corridor's
floor, walls and ceiling, and boxes, which may move). World axes are the camera's at the
start: x right, y down, z forward (metres). A pixel's ray ``c + s R K^-1 (u, v, 1)`` (``c``
the camera centre, ``R`` camera -> world) meets a rectangle of axis ``a`` at ``s = (value -
c_a) / d_a``; the nearest hit inside its bounds is what the pixel sees, ``s`` its depth
along the optical axis. Its texture is read at ``scale`` px per metre from the mipmap level
of the pixel's footprint (so far surfaces do not alias).

Truth for a point ``p`` of frame t: its 3D point ``X`` (depth by the same ray cast), moved
with its rectangle, projected into frame t + 1: ``K R^T (X - c)``. It is *visible* there if
that lands inside the frame in front of the camera and the ray cast of frame t + 1 at that
pixel meets the same rectangle at the same depth (0.5 % or 2 cm), *hidden* if a nearer
surface is there, *out of view* if it lands outside the frame or behind the camera. A
feature on a depth edge counts as visible where a surface point within 2 px of it is
(:meth:`ForwardSequence.truth`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

#: :meth:`ForwardSequence.visibility` codes.
VISIBLE, HIDDEN, OUT_OF_VIEW = 0, 1, 2
#: How far from a feature (px) a visible surface point still makes it visible: SUSAN puts a
#: corner where two surfaces meet, to a pixel (:meth:`ForwardSequence.truth`).
EDGE_PX = 1
#: The whole-pixel offsets tried around a feature off the visible surface, nearest first.
EDGE_OFFSETS = tuple(
    np.array(o, np.float64)
    for o in sorted(
        (
            (dx, dy)
            for dx in range(-EDGE_PX, EDGE_PX + 1)
            for dy in range(-EDGE_PX, EDGE_PX + 1)
            if dx or dy
        ),
        key=lambda o: (np.hypot(*o), o),
    )
)


@dataclass(frozen=True)
class Rectangle:
    """A textured rectangle perpendicular to world axis ``axis`` at ``value`` (m), spanning
    ``bounds`` ((lo, hi) on each of the two other axes, in increasing axis order), moving by
    ``velocity`` (3,) m per frame; its ``texture`` (H, W) uint8 tiles the plane at ``scale``
    px per metre, darkened by ``shade`` (0-1).
    """

    axis: int
    value: float
    bounds: tuple[tuple[float, float], tuple[float, float]]
    texture: np.ndarray
    scale: float = 100.0
    shade: float = 1.0
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def others(self) -> tuple[int, int]:
        """The two axes the rectangle spans."""
        return tuple(a for a in range(3) if a != self.axis)  # type: ignore[return-value]

    def at(self, frame: int) -> Rectangle:
        """The rectangle where it is at ``frame`` (moved by ``frame`` times its velocity)."""
        if not any(self.velocity):
            return self
        offset = np.asarray(self.velocity) * frame
        b0, b1 = self.others()
        return Rectangle(
            self.axis,
            self.value + offset[self.axis],
            (
                (self.bounds[0][0] + offset[b0], self.bounds[0][1] + offset[b0]),
                (self.bounds[1][0] + offset[b1], self.bounds[1][1] + offset[b1]),
            ),
            self.texture,
            self.scale,
            self.shade,
            self.velocity,
        )


def box(
    lo: tuple[float, float, float],
    hi: tuple[float, float, float],
    texture: np.ndarray,
    *,
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0),
    scale: float = 100.0,
) -> list[Rectangle]:
    """The six faces of the axis-aligned box from ``lo`` to ``hi`` (3,) m, shaded by facing."""
    faces = []
    for axis in range(3):
        others = [a for a in range(3) if a != axis]
        bounds = ((lo[others[0]], hi[others[0]]), (lo[others[1]], hi[others[1]]))
        for value, shade in ((lo[axis], 0.95 - 0.1 * axis), (hi[axis], 0.85 - 0.1 * axis)):
            moving = (float(velocity[0]), float(velocity[1]), float(velocity[2]))
            faces.append(Rectangle(axis, value, bounds, texture, scale, shade, moving))
    return faces


def corridor(
    floor: np.ndarray,
    left: np.ndarray,
    right: np.ndarray,
    ceiling: np.ndarray,
    far: np.ndarray,
    *,
    width: float = 4.0,
    height: float = 3.0,
    length: float = 60.0,
) -> list[Rectangle]:
    """A corridor ``width`` x ``height`` m, ``length`` m deep, the camera's start on its axis
    (floor at y = height / 2: the camera is at half height): five textured rectangles.
    """
    x, y = width / 2, height / 2
    return [
        Rectangle(1, y, ((-x, x), (0.0, length)), floor, 80.0, 0.8),
        Rectangle(1, -y, ((-x, x), (0.0, length)), ceiling, 80.0, 0.6),
        Rectangle(0, -x, ((-y, y), (0.0, length)), left, 100.0, 0.9),
        Rectangle(0, x, ((-y, y), (0.0, length)), right, 100.0, 1.0),
        Rectangle(2, length, ((-x, x), (-y, y)), far, 60.0, 0.7),
    ]


def yaw(degrees: float) -> np.ndarray:
    """(3, 3) camera -> world rotation turned by ``degrees`` about y (to the right)."""
    a = np.deg2rad(degrees)
    return np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])


@dataclass
class ForwardSequence:
    """Frames of a camera moving through ``rectangles``: ``frames`` (n of (H, W) uint8),
    ``positions`` (n, 3) m and ``rotations`` (n, 3, 3) camera -> world, ``k`` (3, 3).
    """

    frames: list[np.ndarray]
    positions: np.ndarray
    rotations: np.ndarray
    k: np.ndarray
    rectangles: list[Rectangle]
    _mipmaps: dict[int, list[np.ndarray]] = field(default_factory=dict, repr=False)

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) px."""
        return self.frames[0].shape[1], self.frames[0].shape[0]

    def cast(self, t: int, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """What pixels ``points`` (N, 2) px of frame t see: depth along the optical axis (N,)
        m (inf: nothing) and the rectangle's index (N,) (-1: nothing).
        """
        rays = self._rays(t, points)
        return _nearest_hits(self.positions[t], rays, [r.at(t) for r in self.rectangles])

    def points_3d(self, t: int, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The 3D points (N, 3) m that ``points`` (N, 2) of frame t see, and their rectangles."""
        depth, which = self.cast(t, points)
        return self.positions[t] + depth[:, None] * self._rays(t, points), which

    def project(self, t: int, world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixels (N, 2) of world points (N, 3) in frame t, and their depths (N,) m."""
        camera = (world - self.positions[t]) @ self.rotations[t]  # R^T (X - c), row-wise
        depth = camera[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = (camera @ self.k.T)[:, :2] / depth[:, None]
        return uv, depth

    def expected(self, t: int, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Where ``points`` (N, 2) of frame t are in frame t + 1 (N, 2), and whether they are
        visible there (N,) bool (the ``bench/tracks.py`` interface).
        """
        moved, codes = self.truth(t, points)
        return moved, codes == VISIBLE

    def truth(
        self, t: int, points: np.ndarray, to: int | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Frame ``to``'s (default t + 1) pixels (N, 2) of ``points`` (N, 2) of frame t and
        their visibility codes (N,): :data:`VISIBLE`, :data:`HIDDEN` or :data:`OUT_OF_VIEW`.

        A feature on a depth edge (a box's silhouette) is where two surfaces meet, and the
        image structure that makes it a corner moves with whichever of them is in front: a
        point whose own surface point is hidden is VISIBLE if the surface point under one of
        the offsets of up to :data:`EDGE_PX` around it (the nearest first) is visible in
        frame ``to``, its pixel there that point's, less the offset. (The frame's border is
        not such an edge: a point landing outside it is OUT_OF_VIEW.)
        """
        points = np.asarray(points, np.float64).reshape(-1, 2)
        to = t + 1 if to is None else to
        moved, codes = self._point_truth(t, points, to)
        for offset in EDGE_OFFSETS:
            pending = np.flatnonzero(codes == HIDDEN)
            if not len(pending):
                break
            near, near_codes = self._point_truth(t, points[pending] + offset, to)
            seen = near_codes == VISIBLE
            moved[pending[seen]] = near[seen] - offset
            codes[pending[seen]] = VISIBLE
        return moved, codes

    def _point_truth(self, t: int, points: np.ndarray, to: int) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`truth` of the surface points exactly under ``points`` (no edge rule)."""
        world, which = self.points_3d(t, points)
        velocity = np.array([r.velocity for r in self.rectangles] + [(0.0, 0.0, 0.0)])
        world = world + (to - t) * velocity[which]
        moved, depth = self.project(to, world)
        width, height = self.size
        inside = (
            (which >= 0)
            & (depth > 1e-3)
            & np.all(np.isfinite(moved), axis=1)
            & (moved[:, 0] >= 0)
            & (moved[:, 0] <= width - 1)
            & (moved[:, 1] >= 0)
            & (moved[:, 1] <= height - 1)
        )
        codes = np.full(len(points), OUT_OF_VIEW, np.uint8)
        if inside.any():
            seen_depth, seen = self.cast(to, moved[inside])
            same = (seen == which[inside]) & (
                np.abs(seen_depth - depth[inside]) <= np.maximum(0.005 * depth[inside], 0.02)
            )
            codes[np.flatnonzero(inside)] = np.where(same, VISIBLE, HIDDEN)
        return moved, codes

    def visibility(self, t: int, points: np.ndarray, to: int | None = None) -> np.ndarray:
        """Visibility codes (N,) in frame ``to`` (default t + 1) of ``points`` (N, 2) of
        frame t.
        """
        return self.truth(t, points, to)[1]

    def correct(self, t: int, p1: np.ndarray, p2: np.ndarray, tolerance: float = 3.0) -> np.ndarray:
        """(M,) bool: matches ``p1`` (frame t) -> ``p2`` (frame t + 1) within ``tolerance``
        px of the truth, of points visible in frame t + 1.
        """
        moved, visible = self.expected(t, p1)
        p2 = np.asarray(p2, np.float64).reshape(-1, 2)
        return visible & (np.linalg.norm(moved - p2, axis=1) <= tolerance)

    def _rays(self, t: int, points: np.ndarray) -> np.ndarray:
        points = np.asarray(points, np.float64).reshape(-1, 2)
        homogeneous = np.column_stack([points, np.ones(len(points))])
        return homogeneous @ np.linalg.inv(self.k).T @ self.rotations[t].T


def _nearest_hits(
    origin: np.ndarray, rays: np.ndarray, rectangles: list[Rectangle]
) -> tuple[np.ndarray, np.ndarray]:
    """Depth (N,) and index (N,) of the nearest rectangle each ray (N, 3) meets (inf, -1)."""
    best = np.full(len(rays), np.inf)
    which = np.full(len(rays), -1, np.int64)
    for index, rectangle in enumerate(rectangles):
        a = rectangle.axis
        b0, b1 = rectangle.others()
        with np.errstate(divide="ignore", invalid="ignore"):
            s = (rectangle.value - origin[a]) / rays[:, a]
        h0 = origin[b0] + s * rays[:, b0]
        h1 = origin[b1] + s * rays[:, b1]
        (lo0, hi0), (lo1, hi1) = rectangle.bounds
        hit = (s > 1e-6) & (s < best) & (h0 >= lo0) & (h0 <= hi0) & (h1 >= lo1) & (h1 <= hi1)
        best[hit] = s[hit]
        which[hit] = index
    return best, which


def _mipmap(texture: np.ndarray, levels: int = 8) -> list[np.ndarray]:
    pyramid: list[np.ndarray] = [texture.astype(np.float32)]
    while len(pyramid) < levels and min(pyramid[-1].shape) > 8:
        pyramid.append(cv2.pyrDown(pyramid[-1]))
    return pyramid


def _sampled(texture: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Bilinear samples (N,) of ``texture`` at (x, y) px, wrapping (cv2.remap in rows of 1024,
    as it takes at most 32767 rows).
    """
    count = len(x)
    rows = -(-count // 1024)
    grid_x = np.zeros(rows * 1024, np.float32)
    grid_y = np.zeros(rows * 1024, np.float32)
    grid_x[:count], grid_y[:count] = x, y
    sampled = cv2.remap(
        texture,
        grid_x.reshape(rows, 1024),
        grid_y.reshape(rows, 1024),
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_WRAP,
    )
    return sampled.ravel()[:count]


def render(sequence: ForwardSequence, t: int, noise: float, rng: np.random.Generator) -> np.ndarray:
    """Frame t of ``sequence`` (H, W) uint8: each pixel's nearest rectangle, its texture at
    the mipmap level of the pixel's footprint, shaded, with Gaussian ``noise`` (grey levels).
    """
    width, height = sequence.size
    u, v = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    pixels = np.column_stack([u.ravel(), v.ravel()])
    rays = sequence._rays(t, pixels)
    rectangles = [r.at(t) for r in sequence.rectangles]
    depth, which = _nearest_hits(sequence.positions[t], rays, rectangles)
    image = np.zeros(len(pixels), np.float32)
    focal = sequence.k[0, 0]
    origin = sequence.positions[t]
    for index, rectangle in enumerate(rectangles):
        mine = np.flatnonzero(which == index)
        if not len(mine):
            continue
        b0, b1 = rectangle.others()
        s = depth[mine]
        along0 = origin[b0] + s * rays[mine, b0] - rectangle.bounds[0][0]
        along1 = origin[b1] + s * rays[mine, b1] - rectangle.bounds[1][0]
        # texture px per image px: the plane seen at distance s, foreshortened by the angle
        distance = s * np.linalg.norm(rays[mine], axis=1)
        facing = np.abs(rays[mine, rectangle.axis]) / np.linalg.norm(rays[mine], axis=1)
        footprint = rectangle.scale * distance / focal / np.maximum(facing, 0.05)
        level = np.clip(np.floor(np.log2(np.maximum(footprint, 1.0))), 0, None).astype(int)
        key = id(rectangle.texture)
        if key not in sequence._mipmaps:
            sequence._mipmaps[key] = _mipmap(rectangle.texture)
        pyramid = sequence._mipmaps[key]
        level = np.minimum(level, len(pyramid) - 1)
        for lv in np.unique(level):
            at = level == lv
            tex = pyramid[lv]
            factor = rectangle.scale / 2**lv
            map_x = (along0[at] * factor) % tex.shape[1]
            map_y = (along1[at] * factor) % tex.shape[0]
            image[mine[at]] = _sampled(tex, map_x, map_y) * rectangle.shade
    if noise > 0:
        image += rng.normal(0, noise, image.shape).astype(np.float32)
    return np.clip(image, 0, 255).astype(np.uint8).reshape(height, width)


def make_forward_sequence(
    rectangles: list[Rectangle],
    n_frames: int,
    *,
    size: tuple[int, int] = (640, 480),
    focal: float = 500.0,
    speed: float = 0.1,
    yaw_deg: float = 4.0,
    sway: float = 0.15,
    period_frames: float = 30.0,
    start_z: float = 1.0,
    noise: float = 2.0,
    seed: int = 0,
) -> ForwardSequence:
    """A camera driving forward at ``speed`` m per frame from ``start_z``, swaying ``sway`` m
    left and right and turning ``yaw_deg`` over a period of ``period_frames``; frames
    rendered with :func:`render`, seeded noise.
    """
    rng = np.random.default_rng(seed)
    width, height = size
    k = np.array([[focal, 0, (width - 1) / 2], [0, focal, (height - 1) / 2], [0, 0, 1.0]])
    t = np.arange(n_frames, dtype=np.float64)
    phase = 2 * np.pi * t / period_frames
    positions = np.column_stack(
        [sway * np.sin(phase), 0.1 * np.sin(0.7 * phase), start_z + speed * t]
    )
    rotations = np.array([yaw(yaw_deg * np.cos(p)) for p in phase]).reshape(-1, 3, 3)
    sequence = ForwardSequence([], positions, rotations, k, list(rectangles))
    sequence.frames = [np.zeros((height, width), np.uint8)]  # size for the first render
    sequence.frames = [render(sequence, f, noise, rng) for f in range(n_frames)]
    return sequence
