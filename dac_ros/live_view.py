"""A live view without ROS tools: the node's input and matches on a Foxglove WebSocket.

On the pip path there is no rviz, rqt or foxglove_bridge; the Foxglove SDK (``pip install
"dac_ros[foxglove]"``) serves the WebSocket protocol that the Foxglove app opens directly
("Open connection", ``ws://HOST:PORT``). :class:`LiveView` serves three channels:

- ``<input topic>/compressed`` (``foxglove.CompressedImage``): the current frame as JPEG (gray);
- ``<node>/annotations`` (``foxglove.ImageAnnotations``): the matches as a LINE_LIST from each
  feature's previous to its current position, the track trails (the last
  ``trail_length`` positions of every track still seen) as a LINE_LIST, the current frame's
  occluded and unconfirmed features as POINTS, and a text legend with the counts;
- ``<node>/statistics`` (JSON, for plots): the pair's counts and times.

The image and its annotations carry the frame's stamp, so the Image panel draws them together.
Positions are shifted by half a pixel: Foxglove's origin is the top-left corner of the top-left
pixel, this package's (OpenCV's) its centre. Nothing is encoded for a channel no client
subscribes to, so the view costs nothing while nobody watches.
"""

from __future__ import annotations

from collections import deque

import cv2
import numpy as np

#: (r, g, b, a) of each annotation, as in the debug overlay and ImageMarker styles.
COLOURS = {
    "matches": (0.1, 0.9, 0.2, 1.0),
    "trails": (0.2, 0.7, 1.0, 0.8),
    "occluded": (1.0, 0.2, 0.2, 1.0),
    "unconfirmed": (1.0, 0.85, 0.1, 1.0),
    "text": (1.0, 1.0, 1.0, 1.0),
    "text_background": (0.0, 0.0, 0.0, 0.6),
}

STATISTICS_SCHEMA = {
    "type": "object",
    "properties": {
        name: {"type": kind}
        for name, kind in (
            ("sequence", "integer"),
            ("matches", "integer"),
            ("occluded", "integer"),
            ("features", "integer"),
            ("epochs", "integer"),
            ("converged", "boolean"),
            ("prior", "string"),
            ("processing_ms", "number"),
            ("latency_ms", "number"),
        )
    },
}


def _import_foxglove():
    try:
        import foxglove
        from foxglove import channels, messages
    except ImportError:
        raise ValueError(
            "live_view.enabled needs the Foxglove SDK: pip install "
            '"dac_ros[foxglove]" (or pip install foxglove-sdk)'
        ) from None
    return foxglove, channels, messages


class LiveView:
    """A Foxglove WebSocket server showing each pair (see the module docstring).

    Parameters
    ----------
    image_topic : str
        The node's input topic; the image channel is ``<image_topic>/compressed`` (the input
        topic itself when it is already the compressed one).
    node_name : str
        The node's fully qualified name, the prefix of the other two channels.
    host, port : str, int
        Where to listen (port 0: any free port; :attr:`port` says which).
    trail_length : int
        Positions kept per track for the trails.

    Raises
    ------
    ValueError
        The Foxglove SDK is not installed, or the server cannot listen there.
    """

    def __init__(
        self,
        image_topic: str,
        node_name: str,
        *,
        host: str = "127.0.0.1",
        port: int = 8765,
        trail_length: int = 10,
    ):
        foxglove, channels, self._messages = _import_foxglove()
        # Its own context, so two nodes in one process keep their channels apart; held here,
        # as channels and server do not keep it alive.
        self._context = context = foxglove.Context()
        try:
            self.server = foxglove.start_server(
                name=node_name, host=host, port=port, context=context
            )
        except Exception as error:  # address in use, bad host
            raise ValueError(f"live view: cannot listen on {host}:{port}: {error}") from None
        compressed = (
            image_topic if image_topic.endswith("/compressed") else (image_topic + "/compressed")
        )
        self.image = channels.CompressedImageChannel(compressed, context=context)
        self.annotations = channels.ImageAnnotationsChannel(
            f"{node_name}/annotations", context=context
        )
        self.statistics = foxglove.Channel(
            f"{node_name}/statistics", context=context, schema=STATISTICS_SCHEMA
        )
        self.host = host
        self.trail_length = trail_length
        self._trails: dict[int, deque] = {}

    @property
    def port(self) -> int:
        """The TCP port the server listens on (the one asked for, or the one given for 0)."""
        return self.server.port

    @property
    def url(self) -> str:
        """The address to open in Foxglove (``ws://host:port``)."""
        return f"ws://{self.host}:{self.port}"

    def show(self, result, gray: np.ndarray, frame_id: str, latency_ms: float) -> None:
        """Log one pair: ``result`` (:class:`~dac_ros.pipeline.PairResult`), ``gray`` the
        current frame (H, W) uint8, its ``frame_id``, and the pair's latency (ms).
        """
        self._update_trails(result)
        stamp_ns = result.stamp2_ns or 0
        timestamp = self._messages.Timestamp(sec=stamp_ns // 10**9, nsec=stamp_ns % 10**9)
        if self.image.has_sinks():
            jpeg = cv2.imencode(
                ".jpg", np.ascontiguousarray(gray, np.uint8), [cv2.IMWRITE_JPEG_QUALITY, 85]
            )[1]
            self.image.log(
                self._messages.CompressedImage(
                    timestamp=timestamp, frame_id=frame_id, data=jpeg.tobytes(), format="jpeg"
                ),
                log_time=stamp_ns,
            )
        if self.annotations.has_sinks():
            self.annotations.log(self.image_annotations(result, timestamp), log_time=stamp_ns)
        if self.statistics.has_sinks():
            self.statistics.log(self.pair_statistics(result, latency_ms), log_time=stamp_ns)

    def _update_trails(self, result) -> None:
        """Each current track's last ``trail_length`` positions; tracks not seen end."""
        if result.reset_before:
            self._trails = {}
        for track, position in zip(
            result.track_ids1.tolist(), result.keypoints1.tolist(), strict=True
        ):
            if track not in self._trails:  # the first pair, or the view started since
                self._trails[track] = deque([position], maxlen=self.trail_length)
        trails = {}
        for track, position in zip(
            result.track_ids2.tolist(), result.keypoints2.tolist(), strict=True
        ):
            trail = self._trails.get(track) or deque(maxlen=self.trail_length)
            trail.append(position)
            trails[track] = trail
        self._trails = trails

    def trail_segments(self) -> np.ndarray:
        """(S, 2, 2) float: every segment of every trail, from older to newer position."""
        segments = [
            np.array(t)[k : k + 2]
            for t in self._trails.values()
            if len(t) > 1
            for k in range(len(t) - 1)
        ]
        return np.array(segments, np.float64).reshape(-1, 2, 2)

    def image_annotations(self, result, timestamp):
        """The ``foxglove.ImageAnnotations`` of one pair (see the module docstring)."""
        messages = self._messages
        matches = result.dac.matches
        k1, k2 = result.keypoints1, result.keypoints2
        matched = np.zeros(len(k2), bool)
        matched[matches[:, 1]] = True
        occluded = result.dac.occluded2
        ends = np.empty((2 * len(matches), 2), np.float64)
        ends[0::2], ends[1::2] = k1[matches[:, 0]], k2[matches[:, 1]]

        def colour(name):
            r, g, b, a = COLOURS[name]
            return messages.Color(r=r, g=g, b=b, a=a)

        def points(kind, name, positions, thickness):
            return messages.PointsAnnotation(
                timestamp=timestamp,
                type=kind,
                outline_color=colour(name),
                thickness=thickness,
                points=[messages.Point2(x=x + 0.5, y=y + 0.5) for x, y in positions.tolist()],
            )

        kinds = messages.PointsAnnotationType
        line_list, dots = kinds.LineList, kinds.Points
        legend = (
            f"{len(matches)} matches, {int(occluded.sum())} occluded, "
            f"{int((~occluded & ~matched).sum())} unconfirmed; epochs {result.dac.epochs}"
        )
        return messages.ImageAnnotations(
            points=[
                points(line_list, "trails", self.trail_segments().reshape(-1, 2), 1.0),
                points(line_list, "matches", ends, 1.5),
                points(dots, "occluded", k2[occluded].astype(np.float64), 4.0),
                points(dots, "unconfirmed", k2[~occluded & ~matched].astype(np.float64), 3.0),
            ],
            texts=[
                messages.TextAnnotation(
                    timestamp=timestamp,
                    position=messages.Point2(x=8.0, y=20.0),
                    text=legend,
                    font_size=14.0,
                    text_color=colour("text"),
                    background_color=colour("text_background"),
                )
            ],
        )

    @staticmethod
    def pair_statistics(result, latency_ms: float) -> dict:
        """The ``<node>/statistics`` JSON of a pair (a PairResult)."""
        return {
            "sequence": int(result.sequence2),
            "matches": len(result.dac.matches),
            "occluded": int(result.dac.occluded1.sum() + result.dac.occluded2.sum()),
            "features": len(result.keypoints2),
            "epochs": int(result.dac.epochs),
            "converged": bool(result.dac.converged),
            "prior": result.prior,
            "processing_ms": float(result.timings_ms.get("total", 0.0)),
            "latency_ms": float(latency_ms),
        }

    def close(self) -> None:
        """Close the channels and stop the server."""
        for channel in (self.image, self.annotations, self.statistics):
            channel.close()
        self.server.stop()
