"""Image messages in, dac_ros/msg messages out: the frame path of the node and of dac_bag.

ROS adapter. :class:`MessageMatcher` decodes an image message, runs the core
:class:`~dac_ros.pipeline.FrameMatcher` and builds the output messages with
:func:`pair_to_messages`. The messages are built from a :class:`MessageTypes` kit: rclpy's
generated classes for the node (:func:`rclpy_types`), or the classes of a ``rosbags``
typestore for ``dac_bag`` (:func:`typestore_types`), which then needs no rclpy at all. Both
kinds of class take every field as a keyword; only the array type of sequence fields differs
(``array.array`` for rclpy, numpy arrays for rosbags).
"""

from __future__ import annotations

import array
import sys
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from .budget import OverBudget, check
from .camera import CameraModel
from .config import PipelineConfig
from .gyro import rotation_homography
from .image_codec import message_to_gray, short_repr
from .overlay import TrackTrails, draw_pair
from .pipeline import FrameDetection, FrameMatcher, PairResult
from .visibility import UNCONFIRMED

__all__ = [
    "MARKER_STYLES",
    "MessageMatcher",
    "MessagePair",
    "MessageTypes",
    "image_markers",
    "numpy_to_imgmsg",
    "pair_to_messages",
    "rclpy_types",
    "typestore_types",
]

_ARRAY_CODES = {
    np.dtype(np.float32): "f",
    np.dtype(np.uint32): "I",
    np.dtype(np.int32): "i",
    np.dtype(np.uint8): "B",
    np.dtype(np.uint64): "Q",
}


@dataclass(frozen=True)
class MessageTypes:
    """The classes to build messages with, and how to fill their sequence fields.

    ``sequence(values, dtype)`` turns an array into what a ``T[]`` field of that kind of
    class takes; ``serialize(msg)`` gives its CDR bytes.
    """

    Correspondences: type
    OcclusionMaps: type
    Header: type
    Time: type
    Image: type
    ImageMarker: type
    Point: type
    ColorRGBA: type
    Duration: type
    sequence: Callable[[Any, Any], Any]
    serialize: Callable[[Any], bytes]


def _as_array_array(values, dtype) -> array.array:
    dtype = np.dtype(dtype)
    return array.array(_ARRAY_CODES[dtype], np.ascontiguousarray(values, dtype).tobytes())


def rclpy_types() -> MessageTypes:
    """The generated rclpy classes (``dac_ros.msg``, ``std_msgs``, ``sensor_msgs``)."""
    from builtin_interfaces.msg import Duration, Time
    from geometry_msgs.msg import Point
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import Image
    from std_msgs.msg import ColorRGBA, Header
    from visualization_msgs.msg import ImageMarker

    from dac_ros.msg import Correspondences, OcclusionMaps

    return MessageTypes(
        Correspondences,
        OcclusionMaps,
        Header,
        Time,
        Image,
        ImageMarker,
        Point,
        ColorRGBA,
        Duration,
        sequence=_as_array_array,
        serialize=serialize_message,
    )


def typestore_types(store) -> MessageTypes:
    """The classes of a ``rosbags`` typestore that has ``dac_ros/msg/*`` registered
    (:func:`dac_ros.bags.typestore_with_dac_messages`).
    """
    types = store.types
    return MessageTypes(
        types["dac_ros/msg/Correspondences"],
        types["dac_ros/msg/OcclusionMaps"],
        types["std_msgs/msg/Header"],
        types["builtin_interfaces/msg/Time"],
        types["sensor_msgs/msg/Image"],
        types["visualization_msgs/msg/ImageMarker"],
        types["geometry_msgs/msg/Point"],
        types["std_msgs/msg/ColorRGBA"],
        types["builtin_interfaces/msg/Duration"],
        sequence=lambda values, dtype: np.ascontiguousarray(values, dtype),
        serialize=lambda msg: bytes(store.serialize_cdr(msg, msg.__msgtype__)),
    )


def pair_to_messages(
    result: PairResult, header, types: MessageTypes | None = None, camera: CameraModel | None = None
):
    """The two output messages of one pair.

    Parameters
    ----------
    result : PairResult
    header : std_msgs/Header
        The current image's, of ``types``' kind; ``previous_stamp`` comes from the result's
        ``stamp1_ns`` (exact: the core carries integer nanoseconds).
    types : MessageTypes, optional
        Default :func:`rclpy_types`.
    camera : CameraModel, optional
        Fills ``camera_model`` and the undistorted normalised keypoint arrays.

    Returns
    -------
    (Correspondences, OcclusionMaps)
    """
    types = types or rclpy_types()
    seq = types.sequence
    dac = result.dac
    k1, k2 = result.keypoints1, result.keypoints2
    sec, nanosec = divmod(int(result.stamp1_ns or 0), 10**9)
    previous_stamp = types.Time(sec=sec, nanosec=nanosec)
    common = dict(
        header=header,
        previous_stamp=previous_stamp,
        previous_sequence=result.sequence1,
        current_sequence=result.sequence2,
    )
    keypoints = dict(
        previous_x=seq(k1[:, 0], np.float32),
        previous_y=seq(k1[:, 1], np.float32),
        current_x=seq(k2[:, 0], np.float32),
        current_y=seq(k2[:, 1], np.float32),
    )
    n1, n2 = (
        (camera.normalise(k1), camera.normalise(k2))
        if camera is not None
        else (np.zeros((0, 2)), np.zeros((0, 2)))
    )
    normalised = dict(
        camera_model=camera.model if camera is not None else "",
        previous_normalized_x=seq(n1[:, 0], np.float32),
        previous_normalized_y=seq(n1[:, 1], np.float32),
        current_normalized_x=seq(n2[:, 0], np.float32),
        current_normalized_y=seq(n2[:, 1], np.float32),
    )
    corr = types.Correspondences(
        **common,
        reset_before=bool(result.reset_before),
        image_width=result.image_size[0],
        image_height=result.image_size[1],
        **keypoints,
        **normalised,
        match_previous=seq(dac.matches[:, 0], np.uint32),
        match_current=seq(dac.matches[:, 1], np.uint32),
        match_distance=seq(dac.distances, np.float32),
        previous_track_ids=seq(result.track_ids1, np.uint64),
        current_track_ids=seq(result.track_ids2, np.uint64),
        current_track_lengths=seq(result.track_lengths2, np.uint32),
        epochs=int(dac.epochs),
        converged=bool(dac.converged),
        stop_reason=str(dac.stop_reason),
        processing_time_ms=float(
            result.timings_ms.get("total", 0.0) + result.timings_ms.get("detect_ahead", 0.0)
        ),
        motion_prior=result.motion_prior,
    )
    maps = types.OcclusionMaps(
        **common,
        **keypoints,
        previous_state=seq(result.states1, np.uint8),
        current_state=seq(result.states2, np.uint8),
        previous_winner=seq(dac.state1, np.int32),
        current_winner=seq(dac.state2, np.int32),
    )
    return corr, maps


def overlay_message(canvas: np.ndarray, header, types: MessageTypes):
    """A bgr8 ``sensor_msgs/Image`` of an overlay canvas
    (:func:`dac_ros.overlay.draw_pair`), stamped with ``header``.
    """
    return types.Image(
        header=header,
        height=canvas.shape[0],
        width=canvas.shape[1],
        encoding="bgr8",
        is_bigendian=0,
        step=canvas.shape[1] * 3,
        data=types.sequence(canvas.reshape(-1), np.uint8),
    )


#: ``~/image_markers``: (namespace, ImageMarker type, RGBA colour, scale px) of each marker.
MARKER_STYLES = {
    "matches": (2, (0.1, 0.9, 0.1, 1.0), 2.0),  # LINE_LIST previous -> current position
    # POINTS: current features not seen in the previous frame (OCCLUDED or OUT_OF_VIEW)
    "occluded": (4, (0.95, 0.15, 0.15, 1.0), 4.0),
    "unconfirmed": (4, (0.2, 0.5, 1.0, 1.0), 4.0),  # POINTS: visible, in no match
}


def image_markers(result: PairResult, header, types: MessageTypes) -> list:
    """``visualization_msgs/ImageMarker`` messages of one pair, for viewers that draw them
    over the camera image (Foxglove's Image panel, rqt).

    Parameters
    ----------
    result : PairResult
    header : std_msgs/Header
        The current image's: the markers overlay that image.
    types : MessageTypes

    Returns
    -------
    list of ImageMarker
        In :data:`MARKER_STYLES` order, ids 0, 1, 2 (each replaces its predecessor):
        "matches", a LINE_LIST with one segment per match from the previous to the current
        position (px); "occluded" and "unconfirmed", POINTS at the current frame's occluded
        and unmatched features.
    """
    k1, k2 = result.keypoints1, result.keypoints2
    matches = result.dac.matches
    occluded = result.not_visible2
    ends = np.empty((2 * len(matches), 2), np.float64)
    ends[0::2], ends[1::2] = k1[matches[:, 0]], k2[matches[:, 1]]
    positions = {
        "matches": ends,
        "occluded": k2[occluded],
        "unconfirmed": k2[result.states2 == UNCONFIRMED],
    }
    markers = []
    for marker_id, (ns, (kind, rgba, scale)) in enumerate(MARKER_STYLES.items()):
        colour = types.ColorRGBA(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])
        markers.append(
            types.ImageMarker(
                header=header,
                ns=ns,
                id=marker_id,
                type=kind,
                action=0,
                position=types.Point(x=0.0, y=0.0, z=0.0),
                scale=scale,
                outline_color=colour,
                filled=0,
                fill_color=types.ColorRGBA(r=0.0, g=0.0, b=0.0, a=0.0),
                lifetime=types.Duration(sec=0, nanosec=0),
                points=[types.Point(x=float(x), y=float(y), z=0.0) for x, y in positions[ns]],
                outline_colors=[],
            )
        )
    return markers


@dataclass(frozen=True)
class MessagePair:
    """One processed pair: the core result, the current gray frame and both messages."""

    result: PairResult
    gray: np.ndarray
    correspondences: Any  # dac_ros/msg/Correspondences
    occlusion_maps: Any  # dac_ros/msg/OcclusionMaps


def header_stamp_ns(msg) -> int:
    """A message's header stamp in integer nanoseconds (``sec * 10**9 + nanosec``, exact)."""
    return int(msg.header.stamp.sec) * 10**9 + int(msg.header.stamp.nanosec)


class MessageMatcher:
    """``sensor_msgs/Image`` or ``CompressedImage`` messages (rclpy or rosbags, duck-typed) in
    order; for each pair of consecutive frames a :class:`MessagePair`.

    Frames are decoded with ``config.decode`` (bit depth, size limit); each message's
    ``header.frame_id`` is the frame's source (a change resets the matcher) and its stamp the
    capture time. Output messages are built from ``types`` (default: rclpy's classes). The
    input message is never modified.
    """

    def __init__(self, config: PipelineConfig, types: MessageTypes | None = None):
        self.matcher = FrameMatcher(config)
        self.types = types or rclpy_types()
        self.trails = TrackTrails()

    @property
    def config(self) -> PipelineConfig:
        """The pipeline's settings."""
        return self.matcher.config

    def decode(self, msg) -> np.ndarray:
        """The message's frame as (H, W) uint8 (``config.decode``); ``ValueError`` if it
        cannot be decoded.
        """
        decode = self.matcher.config.decode
        return message_to_gray(msg, bit_depth=decode.bit_depth, max_pixels=decode.max_pixels)

    def process(
        self,
        msg,
        *,
        deadline: float | None = None,
        cancel=None,
        camera: CameraModel | None = None,
        sequence: int | None = None,
        describe: bool = True,
        gray: np.ndarray | None = None,
        detection: FrameDetection | None = None,
        rotation: np.ndarray | None = None,
    ) -> MessagePair | None:
        """Match ``msg`` against the previous frame; None for the first frame after a reset.

        ``camera`` (the image's camera model, if known) adds the undistorted normalised
        keypoints to the Correspondences message; with it, ``rotation`` (3, 3), the camera's
        rotation since the previous frame (:meth:`dac_ros.gyro.GyroBuffer.rotation_between`),
        gives the pair its gyro prior (:func:`dac_ros.gyro.rotation_homography`; ignored
        without ``camera``); ``deadline``, ``cancel``, ``sequence``,
        ``describe`` and ``detection`` are those of :meth:`FrameMatcher.process` (the
        deadline is checked after decoding too); ``gray``: the message's frame if already
        decoded (:meth:`decode`; ``detection``'s frame). Raises ``ValueError`` (nothing changes)
        when the image cannot be decoded, :class:`~dac_ros.budget.OverBudget` as
        :meth:`FrameMatcher.process` does.
        """
        if gray is None:
            gray = self.decode(msg)
        stamp = msg.header.stamp
        header = self.types.Header(
            stamp=self.types.Time(sec=int(stamp.sec), nanosec=int(stamp.nanosec)),
            frame_id=str(msg.header.frame_id),
        )
        stamp_ns = header_stamp_ns(msg)
        try:
            check(deadline, "decoding")
        except OverBudget:
            self.matcher.skip(stamp_ns)
            raise
        gyro = None
        if rotation is not None and camera is not None:
            gyro = rotation_homography(camera, rotation, (gray.shape[1], gray.shape[0]))[0]
            if not np.all(np.isfinite(gyro)):  # the frame is matched without the gyro
                gyro = None
        result = self.matcher.process(
            gray,
            stamp_ns,
            source=header.frame_id,
            deadline=deadline,
            cancel=cancel,
            sequence=sequence,
            describe=describe,
            detection=detection,
            gyro_homography=gyro,
        )
        if result is None:
            return None
        correspondences, maps = pair_to_messages(result, header, self.types, camera)
        return MessagePair(result, gray, correspondences, maps)

    def overlay_canvas(self, pair: MessagePair) -> np.ndarray:
        """The debug overlay of ``pair`` with its tracks' trails (:func:`draw_pair`); call it
        for consecutive pairs, since the trails follow the pairs it has seen.
        """
        self.trails.update(pair.result)
        return draw_pair(pair.gray, pair.result, self.trails)

    def overlay(self, pair: MessagePair, canvas: np.ndarray | None = None):
        """The debug overlay message of ``pair`` (of ``canvas`` if already drawn)."""
        if canvas is None:
            canvas = self.overlay_canvas(pair)
        return overlay_message(canvas, pair.correspondences.header, self.types)

    def markers(self, pair: MessagePair) -> list:
        """The ``~/image_markers`` messages of ``pair`` (:func:`image_markers`)."""
        return image_markers(pair.result, pair.correspondences.header, self.types)


_U8, _U16, _F32 = np.dtype(np.uint8), np.dtype(np.uint16), np.dtype(np.float32)
#: The encodings :func:`numpy_to_imgmsg` writes: name -> (element type, channels).
ENCODE_LAYOUTS: dict[str, tuple[np.dtype, int]] = {
    "mono8": (_U8, 1),
    "8UC1": (_U8, 1),
    "bgr8": (_U8, 3),
    "rgb8": (_U8, 3),
    "8UC3": (_U8, 3),
    "bgra8": (_U8, 4),
    "rgba8": (_U8, 4),
    "mono16": (_U16, 1),
    "16UC1": (_U16, 1),
    "32FC1": (_F32, 1),
}


def numpy_to_imgmsg(array: np.ndarray, encoding: str, header=None, *, msg_type=None):
    """Build a ``sensor_msgs/Image`` from an array (mono8, bgr8, rgb8, bgra8, rgba8, mono16, 32FC1).

    Parameters
    ----------
    array : numpy.ndarray
        ``(H, W)`` for one channel or ``(H, W, C)``; its dtype must match the encoding
        (uint8, uint16 or float32). It is copied, never referenced.
    encoding : str
        Target encoding; the data is written in host byte order, ``step = W * bytes_per_pixel``.
    header : std_msgs/Header, optional
        Copied into the message.
    msg_type : type, optional
        Message class to instantiate (e.g. a ``rosbags`` typestore's); default
        ``sensor_msgs.msg.Image``, imported when needed.
    """
    if encoding not in ENCODE_LAYOUTS:
        raise ValueError(
            f"cannot encode to {short_repr(encoding)}; "
            f"supported: {', '.join(sorted(ENCODE_LAYOUTS))}"
        )
    dtype, channels = ENCODE_LAYOUTS[encoding]
    array = np.asarray(array)
    expected_ndim = 2 if channels == 1 else 3
    if array.ndim == 3 and channels == 1 and array.shape[2] == 1:
        array = array[:, :, 0]
    if array.ndim != expected_ndim or (channels > 1 and array.shape[2] != channels):
        raise ValueError(
            f"array of shape {array.shape} does not fit encoding {short_repr(encoding)} "
            f"({channels} channel{'s' if channels > 1 else ''})"
        )
    if array.dtype != dtype:
        raise ValueError(
            f"array dtype {array.dtype} does not fit encoding {short_repr(encoding)} ({dtype})"
        )
    if msg_type is None:
        from sensor_msgs.msg import Image

        msg_type = Image
    import array as pyarray

    msg = msg_type()
    if header is not None:
        msg.header = header
    msg.height, msg.width = int(array.shape[0]), int(array.shape[1])
    msg.encoding = encoding
    msg.is_bigendian = sys.byteorder == "big"
    msg.step = int(array.shape[1] * channels * dtype.itemsize)
    msg.data = pyarray.array("B", np.ascontiguousarray(array).tobytes())
    return msg
