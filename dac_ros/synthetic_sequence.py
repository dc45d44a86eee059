"""A camera sequence with exact ground truth: a real image seen by a moving camera, with a
textured patch moving across it so that occlusions are real.

Frame t shows ``warpPerspective(source, H_t)``: ``H_t`` maps source pixels to frame-t pixels
(small rotation, scale and translation per frame, like a hand-held 30 Hz camera). A rectangle
of texture (cut from elsewhere in the source, mirrored) moves in frame coordinates with a
constant velocity and is drawn over the background. For a feature at p in frame t:

* on the occluder: its position in frame t+1 is ``p + velocity``;
* on the background: ``H_{t+1} H_t^{-1} p``, unless that lands under the occluder or outside
  the frame, in which case it has no counterpart (it is occluded in frame t+1).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

__all__ = [
    "RotatingCamera",
    "SyntheticSequence",
    "camera_rotation",
    "make_rotation_sequence",
    "make_sequence",
]


@dataclass(frozen=True)
class SyntheticSequence:
    """Frames with known motion: ``homographies[t]`` maps source pixels into frame t, and the
    occluder covers ``boxes[t]`` in frame t.
    """

    frames: list[np.ndarray]  # (H, W) uint8 each
    homographies: list[np.ndarray]  # 3x3: source -> frame t
    # the occluder's (x0, y0, x1, y1) in frame t, pixels, x1 and y1 exclusive
    boxes: list[tuple[int, int, int, int]]
    velocity: np.ndarray  # occluder motion per frame, px (dx, dy)

    def expected(self, t: int, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Where points of frame t are in frame t+1: ``(positions (N, 2), visible (N,) bool)``."""
        points = np.asarray(points, np.float64).reshape(-1, 2)
        on_patch = _inside(points, self.boxes[t])
        relative = self.homographies[t + 1] @ np.linalg.inv(self.homographies[t])
        moved = cv2.perspectiveTransform(points[None], relative)[0] if len(points) else points
        moved = np.where(on_patch[:, None], points + self.velocity, moved)
        h, w = self.frames[t + 1].shape
        inside = (
            (moved[:, 0] >= 0)
            & (moved[:, 0] <= w - 1)
            & (moved[:, 1] >= 0)
            & (moved[:, 1] <= h - 1)
        )
        covered = _inside(moved, self.boxes[t + 1], margin=2) & ~on_patch
        return moved, inside & ~covered

    def correct(
        self, t: int, points1: np.ndarray, points2: np.ndarray, tolerance: float = 3.0
    ) -> np.ndarray:
        """Per match: whether ``points2`` lies within ``tolerance`` px of where ``points1``
        moved.
        """
        moved, visible = self.expected(t, points1)
        error = np.linalg.norm(moved - np.asarray(points2, np.float64).reshape(-1, 2), axis=1)
        return visible & (error <= tolerance)


def _rotated(vector: np.ndarray, degrees: float) -> np.ndarray:
    """``vector`` (2,) rotated by ``degrees`` (the frame's rotation undone: the step is then
    the scene's motion in the frame, up to the sign convention of getRotationMatrix2D).
    """
    c, s = np.cos(np.radians(degrees)), np.sin(np.radians(degrees))
    return np.array([c * vector[0] - s * vector[1], s * vector[0] + c * vector[1]])


def _inside(points: np.ndarray, box: tuple[int, int, int, int], margin: float = 0.0) -> np.ndarray:
    x0, y0, x1, y1 = box
    return (
        (points[:, 0] >= x0 - margin)
        & (points[:, 0] < x1 + margin)
        & (points[:, 1] >= y0 - margin)
        & (points[:, 1] < y1 + margin)
    )


def make_sequence(
    source: np.ndarray,
    n_frames: int = 20,
    size: tuple[int, int] = (640, 480),
    *,
    seed: int = 0,
    step_px: float = 4.0,
    rotation_deg: float = 0.5,
    scale_step: float = 0.003,
    occluder: bool = True,
    occluder_size: tuple[int, int] = (140, 110),
    occluder_speed: float = 9.0,
    noise: float = 2.0,
    zoom: float = 1.0,
    steps: np.ndarray | None = None,
) -> SyntheticSequence:
    """Render views of ``source`` under a moving camera, with a moving textured occluder.

    Parameters
    ----------
    source : (H, W) uint8
        The scene, any size.
    n_frames : int
    size : (int, int)
        (width, height) of the frames, px.
    seed : int
        Seeds the motion, the occluder's texture and the noise.
    step_px, rotation_deg, scale_step : float
        Per frame the camera translates by about ``step_px`` px, rotates by up to
        ``rotation_deg`` degrees and zooms by ``scale_step``.
    occluder, occluder_size, occluder_speed
        A textured patch of (w, h) = ``occluder_size`` px moving ``occluder_speed`` px per
        frame in front of the scene, or none.
    noise : float
        Gaussian sensor noise, grey levels.
    zoom : float
        Magnification of the source in the frames (above 1 leaves room for long pans).
    steps : (n_frames, 2) float, optional
        The camera's translation into each frame, frame px (row 0 unused): replaces
        ``step_px`` and the slowly turning random direction, e.g. for pans that reverse.

    Returns
    -------
    SyntheticSequence
        The frames and the exact motion: :meth:`SyntheticSequence.expected` and
        :meth:`SyntheticSequence.correct` give ground truth for any points.
    """
    if source.ndim != 2 or source.dtype != np.uint8:
        raise ValueError("source must be an (H, W) uint8 image")
    rng = np.random.default_rng(seed)
    width, height = size
    sh, sw = source.shape
    # Start centred, with the frame covering the middle of the source.
    base_scale = 0.8 * min(width / sw, height / sh) * 1.6 * zoom
    if steps is not None:
        steps = np.asarray(steps, np.float64)
        if steps.shape != (n_frames, 2):
            raise ValueError(f"steps must have shape ({n_frames}, 2), got {steps.shape}")
    homographies = _camera_path(
        rng,
        n_frames,
        size,
        np.array([sw / 2, sh / 2]),
        base_scale,
        steps,
        (step_px, rotation_deg, scale_step),
    )
    patch_w, patch_h = occluder_size
    texture = cv2.resize(
        np.ascontiguousarray(source[::-1, ::-1][: sh // 3, : sw // 3]), (patch_w, patch_h)
    )
    velocity = np.round([occluder_speed, 0.35 * occluder_speed])  # whole pixels: exact truth
    start = np.array([40.0, height / 2 - patch_h / 2 - 60])
    frames, boxes = [], []
    for t, homography in enumerate(homographies):
        frame = cv2.warpPerspective(
            source,
            homography,
            (width, height),
            flags=cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_REFLECT_101,
        )
        box = (0, 0, 0, 0)
        if occluder:
            x0, y0 = np.round(start + t * velocity).astype(int)
            box = (x0, y0, x0 + patch_w, y0 + patch_h)
            fx0, fy0 = max(x0, 0), max(y0, 0)
            fx1, fy1 = min(x0 + patch_w, width), min(y0 + patch_h, height)
            if fx1 > fx0 and fy1 > fy0:
                frame[fy0:fy1, fx0:fx1] = texture[fy0 - y0 : fy1 - y0, fx0 - x0 : fx1 - x0]
        if noise > 0:
            frame = np.clip(frame + rng.normal(0, noise, frame.shape), 0, 255).astype(np.uint8)
        frames.append(frame)
        boxes.append(box)
    return SyntheticSequence(frames, homographies, boxes, velocity)


def _camera_path(
    rng: np.random.Generator,
    n_frames: int,
    size: tuple[int, int],
    centre: np.ndarray,
    scale: float,
    steps: np.ndarray | None,
    motion: tuple[float, float, float],
) -> list[np.ndarray]:
    """:func:`make_sequence`'s camera: the (3, 3) source -> frame homography of each frame,
    starting at the source point ``centre`` (2,) px magnified by ``scale``; per frame it
    turns by up to ``rotation_deg``, zooms by up to ``scale_step`` and moves by ``step_px``
    in a slowly turning random direction, or by ``steps[t]`` (``motion``: (step_px,
    rotation_deg, scale_step)).
    """
    step_px, rotation_deg, scale_step = motion
    width, height = size
    angle = 0.0
    direction = rng.normal(size=2)
    direction /= np.linalg.norm(direction)
    homographies = []
    for t in range(n_frames):
        if t:
            angle += rng.uniform(-rotation_deg, rotation_deg)
            scale *= 1 + rng.uniform(-scale_step, scale_step)
            direction = direction + 0.2 * rng.normal(size=2)
            direction /= np.linalg.norm(direction)
            step = direction * step_px if steps is None else _rotated(steps[t], -angle)
            centre = centre + step / scale
        affine = cv2.getRotationMatrix2D((float(centre[0]), float(centre[1])), angle, scale)
        affine[:, 2] += np.array([width / 2, height / 2]) - centre
        homographies.append(np.vstack([affine, [0, 0, 1]]))
    return homographies


def camera_rotation(yaw_deg: float, pitch_deg: float, roll_deg: float = 0.0) -> np.ndarray:
    """The camera's orientation (camera -> world, optical axes: x right, y down, z forward)
    after turning by ``yaw`` about y, then ``pitch`` about x, then ``roll`` about z (3, 3).
    """
    yaw, pitch, roll = np.radians([yaw_deg, pitch_deg, roll_deg])
    about_y = np.array([[np.cos(yaw), 0, np.sin(yaw)], [0, 1, 0], [-np.sin(yaw), 0, np.cos(yaw)]])
    about_x = np.array(
        [[1, 0, 0], [0, np.cos(pitch), -np.sin(pitch)], [0, np.sin(pitch), np.cos(pitch)]]
    )
    about_z = np.array(
        [[np.cos(roll), -np.sin(roll), 0], [np.sin(roll), np.cos(roll), 0], [0, 0, 1]]
    )
    return about_y @ about_x @ about_z


@dataclass(frozen=True)
class RotatingCamera:
    """A camera that only rotates, with its gyro: ``sequence`` (the frames and exact
    homographies), ``k`` (3, 3) its intrinsics, ``frame_times`` (n,) s, and the gyro's
    ``gyro_times`` (M,) s and ``gyro_rates`` (M, 3) rad/s (body rates in the camera's optical
    axes, with the noise and bias asked for).
    """

    sequence: SyntheticSequence
    k: np.ndarray
    frame_times: np.ndarray
    gyro_times: np.ndarray
    gyro_rates: np.ndarray


def make_rotation_sequence(
    source: np.ndarray,
    n_frames: int = 40,
    size: tuple[int, int] = (640, 480),
    *,
    focal: float = 500.0,
    frame_rate: float = 10.0,
    yaw_deg: float = 20.0,
    pitch_deg: float = 8.0,
    roll_deg: float = 0.0,
    period_frames: float = 12.5,
    gyro_rate: float = 200.0,
    gyro_noise: float = 0.003,
    gyro_bias: tuple[float, float, float] = (0.002, -0.003, 0.001),
    noise: float = 2.0,
    seed: int = 0,
) -> RotatingCamera:
    """Views of ``source`` from a camera turning on the spot, with a gyro consistent with it.

    The source is a picture seen from the first pose with focal length ``0.4 * source
    width`` (it spans about +-51 degrees), so frame t is ``warpPerspective(source, K C_t^T
    K_s^-1)`` exactly, C_t the camera's orientation (:func:`camera_rotation`): yaw
    ``yaw_deg * sin(2 pi t / period_frames)``, pitch ``pitch_deg * sin(2 pi t / (1.6 period)
    + 1)``, roll ``roll_deg * sin(2 pi t / (0.7 period))``; the peak yaw rate is ``2 pi yaw_deg /
    period_frames`` degrees per frame (20, 12.5: 10 degrees). The gyro samples at ``gyro_rate``
    Hz the body rate ``w = vee(C^T dC/dt)`` (central differences of the exact C) plus a
    constant ``gyro_bias`` (rad/s) and white noise of ``gyro_noise`` rad/s per sample,
    seeded.
    """
    rng = np.random.default_rng(seed)
    width, height = size
    sh, sw = source.shape
    k = np.array([[focal, 0, (width - 1) / 2], [0, focal, (height - 1) / 2], [0, 0, 1.0]])
    source_focal = 0.4 * sw
    k_source = np.array(
        [[source_focal, 0, (sw - 1) / 2], [0, source_focal, (sh - 1) / 2], [0, 0, 1.0]]
    )

    def orientation(frame_time: float) -> np.ndarray:
        phase = 2 * np.pi * frame_time / period_frames
        return camera_rotation(
            yaw_deg * np.sin(phase),
            pitch_deg * np.sin(phase / 1.6 + 1),
            roll_deg * np.sin(phase / 0.7),
        )

    homographies, frames = [], []
    for t in range(n_frames):
        homography = k @ orientation(t).T @ np.linalg.inv(k_source)
        homographies.append(homography / homography[2, 2])
        frame = cv2.warpPerspective(
            source,
            homographies[-1],
            (width, height),
            flags=cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_REFLECT_101,
        )
        if noise > 0:
            frame = np.clip(frame + rng.normal(0, noise, frame.shape), 0, 255).astype(np.uint8)
        frames.append(frame)
    frame_times = np.arange(n_frames) / frame_rate
    gyro_times = np.arange(-0.1, frame_times[-1] + 0.1, 1 / gyro_rate)
    step = 1e-4 * frame_rate  # in frames
    rates = []
    for time_s in gyro_times:
        t = time_s * frame_rate
        derivative = (orientation(t + step) - orientation(t - step)) / (2 * step / frame_rate)
        body = orientation(t).T @ derivative
        rates.append([body[2, 1], body[0, 2], body[1, 0]])
    rates = (
        np.array(rates) + np.asarray(gyro_bias) + rng.normal(0, gyro_noise, (len(gyro_times), 3))
    )
    empty = (0, 0, 0, 0)
    sequence = SyntheticSequence(frames, homographies, [empty] * n_frames, np.zeros(2))
    return RotatingCamera(sequence, k, frame_times, gyro_times, rates)
