"""Conversion between ``sensor_msgs/Image`` / ``CompressedImage`` and numpy arrays (no cv_bridge).

The functions are duck-typed on the message fields (``height``, ``width``, ``encoding``,
``is_bigendian``, ``step``, ``data``; ``format`` and ``data`` for compressed images), so rclpy
messages and messages deserialised by ``rosbags`` both work. Decoding is zero-copy where the
layout allows: the returned array is a read-only view of ``msg.data`` when no byte swap or
colour conversion is needed. The input message is never modified.

Array layouts follow the ROS ``sensor_msgs/image_encodings`` names: ``(H, W)`` for one channel,
``(H, W, C)`` for several, channel order as the encoding says (``bgr8`` gives B, G, R);
``yuv422`` / ``yuv422_yuy2`` give the raw ``(H, W, 2)`` byte pairs, ``nv12`` / ``nv21`` the raw
``(3H/2, W)`` planes. Pixel (row y, column x) is ``array[y, x]``.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass

import cv2
import numpy as np

__all__ = [
    "ENCODINGS",
    "compressed_to_gray",
    "imgmsg_to_gray",
    "imgmsg_to_numpy",
    "numpy_to_imgmsg",
    "to_gray",
]


@dataclass(frozen=True)
class Encoding:
    """Memory layout of one ``sensor_msgs/Image`` encoding.

    ``dtype`` is the element type, ``channels`` the elements per pixel, ``gray_code`` the
    ``cv2.cvtColor`` code that turns the decoded array into one gray channel (None when it
    already is one), ``gray_channel`` an alternative: the channel that holds luma.
    """

    dtype: np.dtype
    channels: int
    gray_code: int | None = None
    gray_channel: int | None = None
    planar_rows: float = 1.0  # rows of data per image row (1.5 for nv12/nv21)

    @property
    def bytes_per_pixel(self) -> int:
        return self.dtype.itemsize * self.channels


_U8, _U16, _F32 = np.dtype(np.uint8), np.dtype(np.uint16), np.dtype(np.float32)

ENCODINGS: dict[str, Encoding] = {
    "mono8": Encoding(_U8, 1),
    "8UC1": Encoding(_U8, 1),
    "mono16": Encoding(_U16, 1),
    "16UC1": Encoding(_U16, 1),
    "32FC1": Encoding(_F32, 1),
    "8UC3": Encoding(_U8, 3, cv2.COLOR_BGR2GRAY),
    "bgr8": Encoding(_U8, 3, cv2.COLOR_BGR2GRAY),
    "rgb8": Encoding(_U8, 3, cv2.COLOR_RGB2GRAY),
    "bgra8": Encoding(_U8, 4, cv2.COLOR_BGRA2GRAY),
    "rgba8": Encoding(_U8, 4, cv2.COLOR_RGBA2GRAY),
    "bgr16": Encoding(_U16, 3, cv2.COLOR_BGR2GRAY),
    "rgb16": Encoding(_U16, 3, cv2.COLOR_RGB2GRAY),
    # Packed 4:2:2, two bytes per pixel: UYVY holds Y in byte 1, YUYV in byte 0.
    "yuv422": Encoding(_U8, 2, gray_channel=1),
    "uyvy": Encoding(_U8, 2, gray_channel=1),
    "yuv422_yuy2": Encoding(_U8, 2, gray_channel=0),
    "yuyv": Encoding(_U8, 2, gray_channel=0),
    # Semi-planar 4:2:0: H rows of Y, then H/2 rows of interleaved chroma.
    "nv12": Encoding(_U8, 1, planar_rows=1.5),
    "nv21": Encoding(_U8, 1, planar_rows=1.5),
    # ROS names the 2x2 pattern from the top-left pixel; OpenCV names it from the second
    # row's second pixel, hence RGGB -> BayerBG (as cv_bridge maps them).
    "bayer_rggb8": Encoding(_U8, 1, cv2.COLOR_BayerBG2GRAY),
    "bayer_bggr8": Encoding(_U8, 1, cv2.COLOR_BayerRG2GRAY),
    "bayer_gbrg8": Encoding(_U8, 1, cv2.COLOR_BayerGR2GRAY),
    "bayer_grbg8": Encoding(_U8, 1, cv2.COLOR_BayerGB2GRAY),
    "bayer_rggb16": Encoding(_U16, 1, cv2.COLOR_BayerBG2GRAY),
    "bayer_bggr16": Encoding(_U16, 1, cv2.COLOR_BayerRG2GRAY),
    "bayer_gbrg16": Encoding(_U16, 1, cv2.COLOR_BayerGR2GRAY),
    "bayer_grbg16": Encoding(_U16, 1, cv2.COLOR_BayerGB2GRAY),
}

_HOST_BIG_ENDIAN = sys.byteorder == "big"


def _lookup(encoding: str) -> Encoding:
    try:
        return ENCODINGS[encoding]
    except KeyError:
        raise ValueError(
            f"unsupported image encoding {encoding!r}; supported: {', '.join(sorted(ENCODINGS))}"
        ) from None


def imgmsg_to_numpy(msg) -> np.ndarray:
    """Decode a ``sensor_msgs/Image`` into a numpy array, honouring ``step`` and ``is_bigendian``.

    Parameters
    ----------
    msg : sensor_msgs/Image-like
        Any object with ``height``, ``width``, ``encoding``, ``is_bigendian``, ``step`` (bytes
        per row, padding included) and ``data`` (bytes-like, ``height * step`` bytes).

    Returns
    -------
    numpy.ndarray
        ``(H, W)`` or ``(H, W, C)`` of the encoding's dtype in native byte order (``(3H/2, W)``
        for nv12/nv21). A read-only view of ``msg.data`` unless a byte swap was needed.

    Raises
    ------
    ValueError
        Unknown encoding, zero size, ``step`` shorter than a row, or ``len(data)`` different
        from ``height * step``; the message names the field and its value.
    """
    layout = _lookup(msg.encoding)
    height, width, step = int(msg.height), int(msg.width), int(msg.step)
    if height <= 0 or width <= 0:
        raise ValueError(f"image has zero size: height={height}, width={width}")
    row_bytes = width * layout.bytes_per_pixel
    if step < row_bytes:
        raise ValueError(
            f"step={step} is smaller than width*bytes_per_pixel={width}*{layout.bytes_per_pixel}"
            f"={row_bytes} for encoding {msg.encoding!r}"
        )
    rows = int(round(height * layout.planar_rows))
    if layout.planar_rows != 1.0 and (height % 2 or width % 2):
        raise ValueError(f"{msg.encoding} needs even height and width, got {height}x{width}")
    buffer = np.frombuffer(msg.data, dtype=np.uint8)
    if buffer.size != rows * step:
        raise ValueError(
            f"len(data)={buffer.size} does not match height*step={rows}*{step}={rows * step}"
            f" for encoding {msg.encoding!r}"
        )
    pixels = buffer.reshape(rows, step)[:, :row_bytes]
    big_endian = bool(msg.is_bigendian)
    dtype = layout.dtype.newbyteorder(">" if big_endian else "<")
    image = pixels.view(dtype)
    shape = (rows, width) if layout.channels == 1 else (rows, width, layout.channels)
    image = image.reshape(shape)
    if layout.dtype.itemsize > 1 and big_endian != _HOST_BIG_ENDIAN:
        image = image.astype(layout.dtype)  # byte swap into native order (a copy)
    elif layout.dtype.itemsize > 1:
        image = image.view(layout.dtype)
    return image


def _scale_to_uint8(image: np.ndarray, bit_depth: int | None, value_range) -> np.ndarray:
    """Map a 16-bit or float gray image to uint8.

    ``value_range=(lo, hi)``: ``255 * (v - lo) / (hi - lo)``, clipped. Otherwise integers use
    ``bit_depth`` (``v >> (bit_depth - 8)``, clipped; a 12-bit camera passes ``bit_depth=12``);
    with neither given, integers take the smallest bit depth ≥ 8 that holds the frame's maximum
    (so 12-bit data is not crushed to black) and floats the frame's finite min/max.
    """
    if value_range is not None:
        lo, hi = (float(v) for v in value_range)
        if not hi > lo:
            raise ValueError(f"value_range must have hi > lo, got {value_range!r}")
        scaled = (np.nan_to_num(image.astype(np.float32), nan=lo) - lo) * (255.0 / (hi - lo))
        return np.clip(scaled, 0, 255).astype(np.uint8)
    if image.dtype.kind == "f":
        finite = image[np.isfinite(image)]
        if finite.size == 0:
            return np.zeros(image.shape, np.uint8)
        lo, hi = float(finite.min()), float(finite.max())
        return _scale_to_uint8(image, None, (lo, hi if hi > lo else lo + 1.0))
    if bit_depth is None:
        peak = int(image.max()) if image.size else 0
        bit_depth = max(8, peak.bit_length())
    if not 8 <= int(bit_depth) <= 16:
        raise ValueError(f"bit_depth must be in [8, 16], got {bit_depth!r}")
    shifted = image >> (int(bit_depth) - 8)
    return np.minimum(shifted, 255).astype(np.uint8)


def to_gray(image: np.ndarray, encoding: str, *, bit_depth: int | None = None,
            value_range=None) -> np.ndarray:
    """Turn an array decoded from ``encoding`` into the ``(H, W)`` uint8 gray image SUSAN needs.

    Colour is converted with OpenCV's luma weights (0.299 R + 0.587 G + 0.114 B), Bayer
    mosaics are demosaiced, YUV takes the Y plane; 16-bit and float data are scaled as
    described in :func:`_scale_to_uint8` (``bit_depth``, ``value_range``).
    """
    layout = _lookup(encoding)
    if layout.planar_rows != 1.0:
        gray = image[: int(round(image.shape[0] / layout.planar_rows))]
    elif layout.gray_channel is not None:
        gray = image[:, :, layout.gray_channel]
    elif layout.gray_code is not None:
        gray = cv2.cvtColor(np.ascontiguousarray(image), layout.gray_code)
    else:
        gray = image
    if gray.dtype != np.uint8:
        gray = _scale_to_uint8(gray, bit_depth, value_range)
    return np.ascontiguousarray(gray)


def imgmsg_to_gray(msg, *, bit_depth: int | None = None, value_range=None) -> np.ndarray:
    """Decode a ``sensor_msgs/Image`` to an ``(H, W)`` uint8 gray image.

    Parameters
    ----------
    msg : sensor_msgs/Image-like
        See :func:`imgmsg_to_numpy`.
    bit_depth : int, optional
        Significant bits of 16-bit data (e.g. 12 for a 12-bit camera): gray = v >> (bit_depth-8).
        Default: the smallest depth ≥ 8 bits that holds the frame's maximum.
    value_range : (float, float), optional
        Map [lo, hi] linearly to [0, 255] (clipped); overrides ``bit_depth``. Default for float
        images: the frame's finite min and max.
    """
    return to_gray(imgmsg_to_numpy(msg), msg.encoding, bit_depth=bit_depth,
                   value_range=value_range)


def compressed_to_gray(msg, *, bit_depth: int | None = None, value_range=None) -> np.ndarray:
    """Decode a ``sensor_msgs/CompressedImage`` (jpeg or png) to ``(H, W)`` uint8 gray.

    16-bit PNGs are scaled as in :func:`imgmsg_to_gray`. Raises ``ValueError`` naming the
    ``format`` field when the data is empty or cannot be decoded.
    """
    fmt = str(getattr(msg, "format", ""))
    data = np.frombuffer(msg.data, dtype=np.uint8)
    if data.size == 0:
        raise ValueError(f"compressed image has empty data (format={fmt!r})")
    decoded = cv2.imdecode(data, cv2.IMREAD_UNCHANGED)
    if decoded is None:
        raise ValueError(
            f"cannot decode compressed image: format={fmt!r}, len(data)={data.size}"
        )
    if decoded.ndim == 3:
        code = cv2.COLOR_BGRA2GRAY if decoded.shape[2] == 4 else cv2.COLOR_BGR2GRAY
        decoded = cv2.cvtColor(decoded, code)
    if decoded.dtype != np.uint8:
        decoded = _scale_to_uint8(decoded, bit_depth, value_range)
    return decoded


_ENCODE_LAYOUTS = {
    "mono8": (_U8, 1), "8UC1": (_U8, 1), "bgr8": (_U8, 3), "rgb8": (_U8, 3),
    "8UC3": (_U8, 3), "bgra8": (_U8, 4), "rgba8": (_U8, 4),
    "mono16": (_U16, 1), "16UC1": (_U16, 1), "32FC1": (_F32, 1),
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
        Message class to instantiate; default ``sensor_msgs.msg.Image`` (imported lazily so the
        rest of this module works without ROS).
    """
    if encoding not in _ENCODE_LAYOUTS:
        raise ValueError(
            f"cannot encode to {encoding!r}; supported: {', '.join(sorted(_ENCODE_LAYOUTS))}"
        )
    dtype, channels = _ENCODE_LAYOUTS[encoding]
    array = np.asarray(array)
    expected_ndim = 2 if channels == 1 else 3
    if array.ndim == 3 and channels == 1 and array.shape[2] == 1:
        array = array[:, :, 0]
    if array.ndim != expected_ndim or (channels > 1 and array.shape[2] != channels):
        raise ValueError(
            f"array of shape {array.shape} does not fit encoding {encoding!r} "
            f"({channels} channel{'s' if channels > 1 else ''})"
        )
    if array.dtype != dtype:
        raise ValueError(f"array dtype {array.dtype} does not fit encoding {encoding!r} ({dtype})")
    if msg_type is None:
        from sensor_msgs.msg import Image as msg_type
    import array as pyarray

    msg = msg_type()
    if header is not None:
        msg.header = header
    msg.height, msg.width = int(array.shape[0]), int(array.shape[1])
    msg.encoding = encoding
    msg.is_bigendian = _HOST_BIG_ENDIAN
    msg.step = int(array.shape[1] * channels * dtype.itemsize)
    msg.data = pyarray.array("B", np.ascontiguousarray(array).tobytes())
    return msg
