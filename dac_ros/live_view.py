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

**Bounds.** The SDK's server listens on loopback only, on a port of its own; clients reach it
through :class:`ClientGate`, which listens where the node was asked to and admits at most
``max_clients`` clients and :data:`PENDING_HANDSHAKES` connections that have not yet sent
their WebSocket handshake, each for :data:`HANDSHAKE_TIMEOUT` s at most; others are closed at
once and counted (``refused``, in ``/diagnostics``). The SDK keeps :data:`CLIENT_BACKLOG`
messages per client (the oldest image dropped when a client reads too slowly), and the gate
at most :data:`SEND_BUFFER` bytes, so the live view holds at most ``max_clients x
(CLIENT_BACKLOG x the largest message + SEND_BUFFER)``: about 2.5 MB a client at VGA (a
message is at most one JPEG frame, 40-100 kB), 10 MB with 4 clients. A client that never
reads costs no more than that, and its memory is returned when it leaves. Accepting goes on
when file descriptors run out (asyncio retries), and the soft limit on them is raised to the
hard one at start. The server has **no authentication and no TLS**: anyone who can reach its
address sees the camera, so it listens on loopback by default and says so in a warning when
told to listen beyond it.
"""

from __future__ import annotations

import asyncio
import contextlib
import errno
import ipaddress
import resource
import threading
from collections import deque

import cv2
import numpy as np

from .visibility import OCCLUDED, OUT_OF_VIEW, UNCONFIRMED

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
            ("occluded_previous", "integer"),
            ("occluded_current", "integer"),
            ("out_of_view_previous", "integer"),
            ("out_of_view_current", "integer"),
            ("features", "integer"),
            ("epochs", "integer"),
            ("converged", "boolean"),
            ("stop_reason", "string"),
            ("prior", "string"),
            ("processing_ms", "number"),
            ("latency_ms", "number"),
        )
    },
}


#: Messages the SDK keeps for each client (its ``message_backlog_size``; the SDK's own default
#: is 1024, about 145 MB of VGA frames a client).
CLIENT_BACKLOG = 16
#: Bytes the gate holds for a client that reads more slowly than the view sends.
SEND_BUFFER = 1 << 20
#: s a connection may take to send its WebSocket handshake before it is closed.
HANDSHAKE_TIMEOUT = 5.0
#: Connections still to send their handshake, at most; more are closed at once.
PENDING_HANDSHAKES = 32
#: Bytes of a WebSocket handshake (an HTTP request) at most.
MAX_HANDSHAKE = 16 * 1024


def is_loopback(host: str) -> bool:
    """Whether ``host`` (an address or "localhost") names this machine only."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def raise_open_file_limit() -> tuple[int, int]:
    """Raise the soft limit on open files to the hard one (each client and each pending
    connection holds one); returns the (soft, hard) limits now in force.
    """
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    if hard == resource.RLIM_INFINITY or soft < hard:
        target = hard if hard != resource.RLIM_INFINITY else max(soft, 1 << 16)
        with contextlib.suppress(ValueError, OSError):
            resource.setrlimit(resource.RLIMIT_NOFILE, (target, hard))
    return resource.getrlimit(resource.RLIMIT_NOFILE)


class ClientGate:
    """The live view's listener: admits WebSocket clients to the SDK's server on loopback
    (``upstream_port``) within the bounds of the module docstring, on an asyncio loop in a
    thread of its own.

    Parameters
    ----------
    host, port : str, int
        Where to listen (port 0: any free port; :attr:`port` says which).
    upstream_port : int
        The SDK server's port on 127.0.0.1.
    max_clients : int
        Clients served at once.

    Attributes
    ----------
    refused : dict
        Connections closed by the gate, by reason ("over the client cap", "too many
        pending handshakes", "no handshake in time").

    Raises
    ------
    OSError
        It cannot listen there.
    """

    def __init__(self, host: str, port: int, upstream_port: int, max_clients: int):
        self.upstream_port, self.max_clients = upstream_port, max_clients
        self.clients = 0  # admitted and connected
        self.pending = 0  # connected, handshake not yet read
        self.refused = {
            "over the client cap": 0,
            "too many pending handshakes": 0,
            "no handshake in time": 0,
        }
        self._connections: set[asyncio.Task] = set()
        self._loop = asyncio.new_event_loop()
        self._thread = threading.Thread(
            target=self._loop.run_forever, name="live_view_gate", daemon=True
        )
        self._thread.start()
        try:
            self._server = asyncio.run_coroutine_threadsafe(
                asyncio.start_server(self._admit, host, port, limit=MAX_HANDSHAKE), self._loop
            ).result(timeout=30)
        except BaseException:
            self._stop_loop()
            raise

    @property
    def port(self) -> int:
        """The TCP port the gate listens on."""
        return self._server.sockets[0].getsockname()[1]

    async def _admit(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter):
        task = asyncio.current_task()
        if task is not None:
            self._connections.add(task)
        try:
            if self.pending >= PENDING_HANDSHAKES:
                self.refused["too many pending handshakes"] += 1
                return
            self.pending += 1
            try:
                request = await asyncio.wait_for(
                    reader.readuntil(b"\r\n\r\n"), timeout=HANDSHAKE_TIMEOUT
                )
            except (
                asyncio.TimeoutError,  # not yet TimeoutError itself on Python 3.10
                asyncio.IncompleteReadError,
                asyncio.LimitOverrunError,
                OSError,
            ):
                self.refused["no handshake in time"] += 1
                return
            finally:
                self.pending -= 1
            if self.clients >= self.max_clients:
                self.refused["over the client cap"] += 1
                writer.write(b"HTTP/1.1 503 Service Unavailable\r\nContent-Length: 0\r\n\r\n")
                return
            self.clients += 1
            try:
                await self._relay(request, reader, writer)
            finally:
                self.clients -= 1
        finally:
            with contextlib.suppress(Exception):
                writer.close()
            if task is not None:
                self._connections.discard(task)

    async def _relay(self, request: bytes, reader, writer) -> None:
        """Pass the handshake on, then the bytes both ways until either side closes."""
        try:
            up_reader, up_writer = await asyncio.open_connection("127.0.0.1", self.upstream_port)
        except OSError:
            return
        writer.transport.set_write_buffer_limits(high=SEND_BUFFER)
        up_writer.write(request)

        async def pipe(source: asyncio.StreamReader, sink: asyncio.StreamWriter) -> None:
            while chunk := await source.read(64 * 1024):
                sink.write(chunk)
                await sink.drain()  # a slow reader holds this, and the SDK drops for it

        directions = [
            asyncio.ensure_future(pipe(reader, up_writer)),
            asyncio.ensure_future(pipe(up_reader, writer)),
        ]
        try:
            await asyncio.wait(directions, return_when=asyncio.FIRST_COMPLETED)
        finally:
            for direction in directions:
                direction.cancel()
            await asyncio.gather(*directions, return_exceptions=True)
            with contextlib.suppress(Exception):
                up_writer.close()

    def diagnostic_values(self) -> dict[str, str]:
        """The gate's counts, for ``/diagnostics``."""
        values = {"live view clients": str(self.clients)}
        for reason, count in self.refused.items():
            values[f"live view refused, {reason} (since start)"] = str(count)
        return values

    def close(self) -> None:
        """Stop listening, close every connection and end the loop's thread."""

        async def shut() -> None:
            self._server.close()
            for task in list(self._connections):
                task.cancel()
            await asyncio.gather(*self._connections, return_exceptions=True)

        with contextlib.suppress(Exception):
            asyncio.run_coroutine_threadsafe(shut(), self._loop).result(timeout=10)
        self._stop_loop()

    def _stop_loop(self) -> None:
        self._loop.call_soon_threadsafe(self._loop.stop)
        self._thread.join(timeout=10)
        with contextlib.suppress(Exception):
            self._loop.close()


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


class LiveViewUnavailable(ValueError):
    """The live view cannot listen where it was asked to (a port in use, a host that is not
    this machine's): not a bad value, so the command line says so in words of its own.
    """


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
    max_clients : int
        Clients served at once (:class:`ClientGate`).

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
        max_clients: int = 4,
    ):
        foxglove, channels, self._messages = _import_foxglove()
        self.open_files = raise_open_file_limit()
        # Its own context, so two nodes in one process keep their channels apart; held here,
        # as channels and server do not keep it alive.
        self._context = context = foxglove.Context()
        try:
            self.server = foxglove.start_server(
                name=node_name,
                host="127.0.0.1",
                port=0,
                context=context,
                message_backlog_size=CLIENT_BACKLOG,
            )
        except Exception as error:
            raise ValueError(f"live view: cannot start the Foxglove server: {error}") from None
        try:
            self.gate = ClientGate(host, port, self.server.port, max_clients)
        except Exception as error:  # address in use, bad host
            self.server.stop()
            if getattr(error, "errno", None) == errno.EADDRINUSE:
                raise LiveViewUnavailable(
                    f"live view: port {port} on {host} is in use (another dac_node's live "
                    "view or a Foxglove bridge?): set live_view.port to a free port, or to 0 "
                    "for any free one"
                ) from None
            raise LiveViewUnavailable(
                f"live view: cannot listen on {host}:{port}: {error}"
            ) from None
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
        """The TCP port the view listens on (the one asked for, or the one given for 0)."""
        return self.gate.port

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
        occluded = result.not_visible2
        unconfirmed = result.states2 == UNCONFIRMED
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
            f"{len(matches)} matches, {int(occluded.sum())} not seen in the previous frame, "
            f"{int(unconfirmed.sum())} unconfirmed; epochs {result.dac.epochs} "
            f"({result.dac.stop_reason})"
        )
        return messages.ImageAnnotations(
            points=[
                points(line_list, "trails", self.trail_segments().reshape(-1, 2), 1.0),
                points(line_list, "matches", ends, 1.5),
                points(dots, "occluded", k2[occluded].astype(np.float64), 4.0),
                points(dots, "unconfirmed", k2[unconfirmed].astype(np.float64), 3.0),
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
            "occluded_previous": int((result.states1 == OCCLUDED).sum()),
            "occluded_current": int((result.states2 == OCCLUDED).sum()),
            "out_of_view_previous": int((result.states1 == OUT_OF_VIEW).sum()),
            "out_of_view_current": int((result.states2 == OUT_OF_VIEW).sum()),
            "features": len(result.keypoints2),
            "epochs": int(result.dac.epochs),
            "converged": bool(result.dac.converged),
            "stop_reason": str(result.dac.stop_reason),
            "prior": result.motion_prior,
            "processing_ms": float(result.timings_ms.get("total", 0.0)),
            "latency_ms": float(latency_ms),
        }

    def close(self) -> None:
        """Close the gate, the channels and the server."""
        self.gate.close()
        for channel in (self.image, self.annotations, self.statistics):
            channel.close()
        self.server.stop()
