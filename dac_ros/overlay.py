"""Debug overlay in the style of the paper's Fig. 3: arrows from each feature's previous
position to its current one, drawn on the current frame; occluded features in other colours;
a legend with the pair's counts.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import cv2
import numpy as np

if TYPE_CHECKING:
    from .frames import PairResult

MATCH_COLOUR = (0, 220, 0)  # BGR green: matched, arrow previous -> current
OCCLUDED_PREVIOUS_COLOUR = (0, 0, 255)  # red cross: previous feature occluded in this frame
OCCLUDED_CURRENT_COLOUR = (255, 160, 0)  # blue circle: current feature with no counterpart
WRONG_COLOUR = (255, 0, 255)  # magenta: a match known to be wrong (evaluation output)


def draw_matches(
    gray: np.ndarray,
    keypoints1: np.ndarray,
    keypoints2: np.ndarray,
    matches: np.ndarray,
    occluded1: np.ndarray,
    occluded2: np.ndarray,
    correct: np.ndarray | None = None,
    *,
    motion_scale: float = 1.0,
    caption: list[str] | None = None,
    legend_below: bool = False,
) -> np.ndarray:
    """Draw the matches and occlusions of one pair on the current frame.

    Parameters
    ----------
    gray : (H, W) uint8, or (H, W, 3) uint8 BGR
        The current frame, or a canvas already drawn on (not modified).
    keypoints1, keypoints2 : (N1, 2), (N2, 2) float
        Positions in the previous and current frame, px (x = column, y = row).
    matches : (M, 2) int
        Index pairs (i into keypoints1, j into keypoints2).
    occluded1, occluded2 : (N1,), (N2,) bool
        The features not visible in the other frame (``PairResult.not_visible1``/``2``).
    correct : (M,) bool, optional
        Per match; wrong ones are drawn in magenta (evaluation output).
    motion_scale : float
        Arrows end at the current position and start ``motion_scale`` times the motion
        behind it, so motions of a few pixels stay visible (1 = the previous position).
    caption : list of str, optional
        Lines of a legend, its text scaled to the image's width: in a darkened box at the top
        left, or with ``legend_below`` in a band under the image (which it then hides none
        of).

    Returns
    -------
    (H, W, 3) uint8, or (H + band, W, 3) with ``legend_below``
        BGR copy with the matches as arrows towards the current position.
    """
    canvas = (
        gray.copy()
        if gray.ndim == 3
        else cv2.cvtColor(np.ascontiguousarray(gray), cv2.COLOR_GRAY2BGR)
    )
    for m, (i, j) in enumerate(matches):
        q = np.asarray(keypoints2[j], np.float64)
        p = q - motion_scale * (q - np.asarray(keypoints1[i], np.float64))
        head = tuple(round(v) for v in q)
        colour = MATCH_COLOUR if correct is None or correct[m] else WRONG_COLOUR
        cv2.arrowedLine(
            canvas, tuple(round(v) for v in p), head, colour, 1, cv2.LINE_AA, tipLength=0.3
        )
        cv2.circle(canvas, head, 2, colour, -1, cv2.LINE_AA)
    for x, y in keypoints1[occluded1]:
        cv2.drawMarker(
            canvas, (round(x), round(y)), OCCLUDED_PREVIOUS_COLOUR, cv2.MARKER_TILTED_CROSS, 6, 1
        )
    for x, y in keypoints2[occluded2]:
        cv2.circle(canvas, (round(x), round(y)), 3, OCCLUDED_CURRENT_COLOUR, 1, cv2.LINE_AA)
    if caption and legend_below:
        return legend_band(canvas, caption)
    if caption:
        _draw_caption(canvas, caption)
    return canvas


#: Font scale of the legend per pixel of image width (0.45 at 640 px), and its bounds.
LEGEND_SCALE_PER_PIXEL = 0.45 / 640
LEGEND_SCALE_BOUNDS = (0.3, 1.2)


def _legend_font(width: int) -> tuple[float, int]:
    """Font scale and line step (px) of a legend on an image ``width`` px wide."""
    size = float(np.clip(width * LEGEND_SCALE_PER_PIXEL, *LEGEND_SCALE_BOUNDS))
    return size, round(38 * size)


def _draw_caption(canvas: np.ndarray, lines: list[str], top: int = 0) -> None:
    font, thickness = cv2.FONT_HERSHEY_SIMPLEX, 1
    size, step = _legend_font(canvas.shape[1])
    width = max(cv2.getTextSize(line, font, size, thickness)[0][0] for line in lines)
    height = step * len(lines) + step // 3
    box = canvas[top : top + height, : width + 10]
    box[:] = (0.35 * box).astype(np.uint8)  # darken, so the text reads on any image
    for k, line in enumerate(lines):
        cv2.putText(
            canvas,
            line,
            (5, top + step * (k + 1)),
            font,
            size,
            (255, 255, 255),
            thickness,
            cv2.LINE_AA,
        )


def legend_band(canvas: np.ndarray, lines: list[str]) -> np.ndarray:
    """``canvas`` (H, W, 3) with a dark band under it holding ``lines``: (H + band, W, 3)."""
    step = _legend_font(canvas.shape[1])[1]
    band = np.zeros((step * len(lines) + step // 3, canvas.shape[1], 3), np.uint8)
    out = np.vstack([canvas, band])
    _draw_caption(out, lines, top=canvas.shape[0])
    return out


def spread_matches(keypoints2: np.ndarray, matches: np.ndarray, spacing: float) -> np.ndarray:
    """At most one match per ``spacing`` x ``spacing`` px cell of the current frame, so
    arrows do not pile up in textured areas: the first of each cell in ``matches``' order.

    Parameters
    ----------
    keypoints2 : (N2, 2) float
        Current positions, px.
    matches : (M, 2) int
    spacing : float
        Cell size, px; <= 0 keeps every match.

    Returns
    -------
    (K,) int
        Indices into ``matches``, increasing.
    """
    if spacing <= 0 or len(matches) == 0:
        return np.arange(len(matches))
    cells = np.floor(np.asarray(keypoints2, np.float64)[matches[:, 1]] / spacing).astype(np.int64)
    _, first = np.unique(cells, axis=0, return_index=True)
    return np.sort(first)


def pair_caption(
    matches: int,
    occluded1: int,
    occluded2: int,
    epochs: int,
    stop_reason: str,
    milliseconds: float,
    motion_scale: float,
) -> list[str]:
    """The legend of one pair: what each colour means, with its count."""
    scale = f", arrows x{motion_scale:g}" if motion_scale != 1 else ""
    return [
        f"green: {matches} matches{scale}",
        f"red x: {occluded1} of the previous frame not seen in this one",
        f"blue o: {occluded2} of this frame not seen in the previous one",
        f"DAC {epochs} epochs ({stop_reason}), {milliseconds:.1f} ms",
    ]


#: Arrows of the debug overlay are drawn this many times the motion (small motions show).
OVERLAY_MOTION_SCALE = 3.0


class TrackTrails:
    """The last ``length`` positions of every live track, from consecutive pair results.

    :meth:`update` with each :class:`~dac_ros.pipeline.PairResult` in order (a result with
    ``reset_before``, or one whose previous frame is not the last current frame, starts
    over); :meth:`draw` puts each trail on a canvas as a polyline, one colour per track id.
    """

    def __init__(self, length: int = 8):
        self.length = length
        self.ids = np.zeros(0, np.uint64)  # sorted
        self.points = np.zeros((0, length, 2))  # oldest first, NaN before a track's start
        self._last_sequence: int | None = None

    def update(self, result: PairResult) -> None:
        """Extend the trails with a pair's tracks (a PairResult): continued, started, ended."""
        if result.reset_before or self._last_sequence != result.sequence1:
            self.ids = np.asarray(result.track_ids1, np.uint64)
            order = np.argsort(self.ids)
            self.ids = self.ids[order]
            self.points = np.full((len(self.ids), self.length, 2), np.nan)
            self.points[:, -1] = np.asarray(result.keypoints1, np.float64)[order]
        ids = np.asarray(result.track_ids2, np.uint64)
        points = np.full((len(ids), self.length, 2), np.nan)
        where = np.searchsorted(self.ids, ids)
        known = where < len(self.ids)
        known[known] = self.ids[where[known]] == ids[known]
        points[known, :-1] = self.points[where[known], 1:]
        points[:, -1] = np.asarray(result.keypoints2, np.float64)
        order = np.argsort(ids)
        self.ids, self.points = ids[order], points[order]
        self._last_sequence = result.sequence2

    def draw(self, canvas: np.ndarray) -> None:
        """Each trail of two positions or more, coloured by its id (golden-ratio hues)."""
        for track, trail in zip(self.ids.tolist(), self.points, strict=True):
            trail = trail[~np.isnan(trail[:, 0])]
            if len(trail) < 2:
                continue
            hue = int((track * 0.6180339887) % 1.0 * 180)
            colour = cv2.cvtColor(np.array([[[hue, 255, 255]]], np.uint8), cv2.COLOR_HSV2BGR)[0, 0]
            cv2.polylines(
                canvas,
                [np.rint(trail).astype(np.int32).reshape(-1, 1, 2)],
                False,
                tuple(int(c) for c in colour),
                1,
                cv2.LINE_AA,
            )


def draw_pair(
    gray: np.ndarray,
    result: PairResult,
    trails: TrackTrails | None = None,
    *,
    arrow_spacing: float = 0.0,
    legend_below: bool = False,
) -> np.ndarray:
    """The debug overlay of a :class:`~dac_ros.pipeline.PairResult` on its current frame:
    arrows x :data:`OVERLAY_MOTION_SCALE`, and a legend with the counts; with ``trails``
    (updated with this result), each track's recent positions under the arrows.

    Parameters
    ----------
    gray : (H, W) uint8, or (H, W, 3) uint8 BGR
        The current frame (a colour one is drawn on in colour).
    result : PairResult
    trails : TrackTrails, optional
    arrow_spacing : float
        Draw at most one arrow per cell of this size, px (0: every match; the legend says
        how many are drawn).
    legend_below : bool
        The legend in a band under the image instead of over its top left.

    Returns
    -------
    (H, W, 3) uint8, or taller with ``legend_below``
        BGR.
    """
    dac = result.dac
    caption = pair_caption(
        len(dac.matches),
        int(result.not_visible1.sum()),
        int(result.not_visible2.sum()),
        dac.epochs,
        dac.stop_reason,
        result.timings_ms.get("total", 0.0),
        OVERLAY_MOTION_SCALE,
    )
    drawn = spread_matches(result.keypoints2, dac.matches, arrow_spacing)
    if len(drawn) < len(dac.matches):
        caption[0] += f" ({len(drawn)} drawn, one per {arrow_spacing:g} px)"
    if trails is not None:
        caption.append(f"lines: the last {trails.length} positions of each track, a colour per id")
        if gray.ndim == 2:
            gray = cv2.cvtColor(np.ascontiguousarray(gray), cv2.COLOR_GRAY2BGR)
        else:
            gray = gray.copy()
        trails.draw(gray)
    return draw_matches(
        gray,
        result.keypoints1,
        result.keypoints2,
        dac.matches[drawn],
        result.not_visible1,
        result.not_visible2,
        motion_scale=OVERLAY_MOTION_SCALE,
        caption=caption,
        legend_below=legend_below,
    )
