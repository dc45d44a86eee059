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
from typing import Any, Literal

import cv2
import numpy as np

__all__ = [
    "DEFAULT_MAX_PIXELS",
    "ENCODINGS",
    "MAX_JPEG_SCANS",
    "DecodeConfig",
    "compressed_size",
    "compressed_to_gray",
    "decoded_to_gray",
    "file_image_size",
    "imgmsg_to_gray",
    "imgmsg_to_numpy",
    "message_to_gray",
    "short_repr",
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

#: Default limit on width x height of an image to decode: DCI 4K (4096 x 2160).
DEFAULT_MAX_PIXELS = 4096 * 2160
#: The most scans (SOS markers) a JPEG may hold. libjpeg makes one pass over the whole
#: image per scan of a progressive JPEG, so a few hundred bytes that repeat a tiny scan
#: 10 000 times cost seconds of ``cv2.imdecode``, which cannot be interrupted; encoders
#: write 1 (baseline) to about 10-20 (progressive, libjpeg's and mozjpeg's scripts).
MAX_JPEG_SCANS = 64


#: An optional (low, high) of float data mapped to 0..255.
ValueRange = tuple[float, float] | None
#: An encoded image: a message's ``data`` (bytes, a list of ints, an array of uint8).
ImageData = bytes | bytearray | memoryview | np.ndarray | list[int]


@dataclass(frozen=True)
class DecodeConfig:
    """How image messages become gray frames: ``bit_depth`` of 16-bit data (None: from each
    frame's maximum; else 8 to 16) and ``max_pixels``, the largest width x height accepted
    (None: no limit).
    """

    bit_depth: int | None = None
    max_pixels: int | None = DEFAULT_MAX_PIXELS

    def __post_init__(self) -> None:
        if self.bit_depth is not None and not 8 <= self.bit_depth <= 16:
            raise ValueError(f"bit_depth must be None or 8 to 16, got {self.bit_depth!r}")
        if self.max_pixels is not None and self.max_pixels < 1:
            raise ValueError(f"max_pixels must be None or >= 1, got {self.max_pixels!r}")


def _check_pixels(width: int, height: int, max_pixels: int | None, what: str) -> None:
    if max_pixels is not None and width * height > max_pixels:
        raise ValueError(
            f"{what} is {width}x{height} = {width * height} pixels, more than the "
            f"limit image.max_pixels={max_pixels}"
        )


def short_repr(value: object, limit: int = 80) -> str:
    """``repr(value)`` for a message or log, cut after ``limit`` characters with the full
    length said, so that a hostile 1 MiB ``encoding`` or ``frame_id`` gives a short line.
    """
    text = repr(value)
    if len(text) <= limit:
        return text
    return f"{text[:limit]}... ({len(str(value))} characters)"


def _lookup(encoding: str) -> Encoding:
    try:
        return ENCODINGS[encoding]
    except KeyError:
        raise ValueError(
            f"unsupported image encoding {short_repr(encoding)}; "
            f"supported: {', '.join(sorted(ENCODINGS))}"
        ) from None


def imgmsg_to_numpy(msg: Any, *, max_pixels: int | None = None) -> np.ndarray:
    """Decode a ``sensor_msgs/Image`` into a numpy array, honouring ``step`` and ``is_bigendian``.

    Parameters
    ----------
    msg : sensor_msgs/Image-like
        Any object with ``height``, ``width``, ``encoding``, ``is_bigendian``, ``step`` (bytes
        per row, padding included) and ``data`` (bytes-like, ``height * step`` bytes).
    max_pixels : int, optional
        Refuse images whose declared ``width * height`` exceeds this (checked first).

    Returns
    -------
    numpy.ndarray
        ``(H, W)`` or ``(H, W, C)`` of the encoding's dtype in native byte order (``(3H/2, W)``
        for nv12/nv21). A read-only view of ``msg.data`` unless a byte swap was needed.

    Raises
    ------
    ValueError
        Unknown encoding, zero size, more than ``max_pixels``, ``step`` shorter than a row, or
        ``len(data)`` different from ``height * step``; the message names the field and its
        value.
    """
    layout = _lookup(msg.encoding)
    height, width, step = int(msg.height), int(msg.width), int(msg.step)
    if height <= 0 or width <= 0:
        raise ValueError(f"image has zero size: height={height}, width={width}")
    _check_pixels(width, height, max_pixels, "image")
    row_bytes = width * layout.bytes_per_pixel
    if step < row_bytes:
        raise ValueError(
            f"step={step} is smaller than width*bytes_per_pixel={width}*{layout.bytes_per_pixel}"
            f"={row_bytes} for encoding {short_repr(msg.encoding)}"
        )
    rows = round(height * layout.planar_rows)
    if layout.planar_rows != 1.0 and (height % 2 or width % 2):
        raise ValueError(
            f"{short_repr(msg.encoding)} needs even height and width, got {height}x{width}"
        )
    buffer = np.frombuffer(msg.data, dtype=np.uint8)
    if buffer.size != rows * step:
        raise ValueError(
            f"len(data)={buffer.size} does not match height*step={rows}*{step}={rows * step}"
            f" for encoding {short_repr(msg.encoding)}"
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


def _scale_to_uint8(
    image: np.ndarray, bit_depth: int | None, value_range: ValueRange
) -> np.ndarray:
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
        # float64: float32 cannot tell lo from lo + 1 above 2**24
        with np.errstate(invalid="ignore"):  # signalling NaNs in the data warn when cast
            values = np.nan_to_num(image.astype(np.float64), nan=lo, posinf=hi, neginf=lo)
        scaled = (values - lo) * (255.0 / (hi - lo))
        return np.clip(scaled, 0, 255).astype(np.uint8)
    if image.dtype.kind == "f":
        finite = image[np.isfinite(image)]
        if finite.size == 0:
            return np.zeros(image.shape, np.uint8)
        lo, hi = float(finite.min()), float(finite.max())
        if not hi > lo:  # a constant frame: uniformly black, whatever its value
            return np.zeros(image.shape, np.uint8)
        return _scale_to_uint8(image, None, (lo, hi))
    if bit_depth is None:
        peak = int(image.max()) if image.size else 0
        bit_depth = max(8, peak.bit_length())
    if not 8 <= int(bit_depth) <= 16:
        raise ValueError(f"bit_depth must be in [8, 16], got {bit_depth!r}")
    shifted = image >> (int(bit_depth) - 8)
    return np.minimum(shifted, 255).astype(np.uint8)


def to_gray(
    image: np.ndarray,
    encoding: str,
    *,
    bit_depth: int | None = None,
    value_range: ValueRange = None,
) -> np.ndarray:
    """Turn an array decoded from ``encoding`` into the ``(H, W)`` uint8 gray image SUSAN needs.

    Colour is converted with OpenCV's luma weights (0.299 R + 0.587 G + 0.114 B), Bayer
    mosaics are demosaiced, YUV takes the Y plane.

    Parameters
    ----------
    image : numpy.ndarray
        As :func:`imgmsg_to_numpy` returns it for ``encoding``.
    encoding : str
        A ``sensor_msgs/image_encodings`` name from :data:`ENCODINGS`.
    bit_depth, value_range
        Scaling of 16-bit and float data, as in :func:`imgmsg_to_gray`.

    Returns
    -------
    (H, W) uint8, C-contiguous.

    Raises
    ------
    ValueError
        Unknown encoding, or a conversion OpenCV refuses.
    """
    layout = _lookup(encoding)
    if layout.planar_rows != 1.0:
        gray = image[: round(image.shape[0] / layout.planar_rows)]
    elif layout.gray_channel is not None:
        gray = image[:, :, layout.gray_channel]
    elif layout.gray_code is not None:
        try:
            gray = cv2.cvtColor(np.ascontiguousarray(image), layout.gray_code)
        except cv2.error as error:
            raise ValueError(
                f"cannot convert a {image.shape[1]}x{image.shape[0]} {encoding} "
                f"image to gray: {str(error).strip().splitlines()[-1]}"
            ) from None
    else:
        gray = image
    if gray.dtype != np.uint8:
        gray = _scale_to_uint8(gray, bit_depth, value_range)
    return np.ascontiguousarray(gray)


def imgmsg_to_gray(
    msg: Any,
    *,
    bit_depth: int | None = None,
    value_range: ValueRange = None,
    max_pixels: int | None = DEFAULT_MAX_PIXELS,
) -> np.ndarray:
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
        images: the frame's finite min and max (a constant frame gives black).
    max_pixels : int, optional
        Largest ``width * height`` accepted (None: no limit).
    """
    return to_gray(
        imgmsg_to_numpy(msg, max_pixels=max_pixels),
        msg.encoding,
        bit_depth=bit_depth,
        value_range=value_range,
    )


_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
# Start-of-frame markers: libjpeg reads the size from the first one it meets (and refuses the
# processes it does not support, so no other frame header is ever read).
_JPEG_SOF = frozenset(
    {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC8, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}
)
# Markers libjpeg accepts before the frame and reads as a length-prefixed segment: DHT, DAC,
# DQT, DNL, DRI, APP0-APP15, COM (jdmarker.c, read_markers).
_JPEG_SEGMENTS = frozenset({0xC4, 0xCC, 0xDB, 0xDC, 0xDD, *range(0xE0, 0xF0), 0xFE})
# Markers without a length: TEM, RST0-RST7.
_JPEG_STANDALONE = frozenset({0x01, *range(0xD0, 0xD8)})


def _png_size(data: bytes) -> tuple[int, int]:
    """``(width, height)`` from the IHDR chunk, which PNG requires first and libpng reads."""
    if len(data) < 24 or data[12:16] != b"IHDR":
        raise ValueError("PNG data without a complete IHDR header")
    if int.from_bytes(data[8:12], "big") != 13:
        raise ValueError(f"PNG IHDR chunk of length {int.from_bytes(data[8:12], 'big')}, not 13")
    return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")


def _jpeg_size(data: bytes) -> tuple[int, int]:
    """``(width, height)`` of the frame header libjpeg will decode, found by its own rules.

    ``jdmarker.c`` reads SOI as the first two bytes, then looks for each next marker by
    skipping any bytes up to an ``FF``, any further ``FF`` fill bytes, and ``FF 00`` pairs
    (stuffed data, not a marker); it skips the segments in :data:`_JPEG_SEGMENTS` by their
    length field and stops at the first SOF. Anything libjpeg refuses before the frame header
    (a second SOI, SOS or EOI, an unknown marker, a length below 2) is refused here too, so a
    size is returned only for the header the decoder itself reads, wherever it lies in the
    data.
    """
    at, end = 2, len(data)
    while True:
        at = data.find(b"\xff", at)
        if at < 0:
            raise ValueError("JPEG data without a frame header (SOF)")
        while at < end and data[at] == 0xFF:
            at += 1
        if at == end:
            raise ValueError("JPEG data without a frame header (SOF)")
        marker, at = data[at], at + 1
        if marker == 0x00 or marker in _JPEG_STANDALONE:
            continue
        if marker not in _JPEG_SEGMENTS and marker not in _JPEG_SOF:
            raise ValueError(
                f"JPEG data with marker FF{marker:02X} at byte {at - 2} before its "
                "frame header (SOF)"
            )
        if at + 2 > end:
            raise ValueError(f"JPEG data cut short in marker FF{marker:02X} at byte {at - 2}")
        length = int.from_bytes(data[at : at + 2], "big")
        if length < 2:
            raise ValueError(f"JPEG marker FF{marker:02X} at byte {at - 2} has length {length}")
        if marker in _JPEG_SOF:
            if at + 7 > end:
                raise ValueError(f"JPEG data cut short in its frame header at byte {at - 2}")
            _check_jpeg_scans(data)
            height = int.from_bytes(data[at + 3 : at + 5], "big")
            return int.from_bytes(data[at + 5 : at + 7], "big"), height
        at += length


def _check_jpeg_scans(data: bytes) -> None:
    """ValueError when the data holds more than :data:`MAX_JPEG_SCANS` scans.

    Counted as the ``FF DA`` (SOS) pairs anywhere in the data: in entropy-coded data an
    ``FF`` byte is always followed by ``00`` or a marker, so every scan libjpeg would start is
    counted; a thumbnail inside an APP segment adds its own few scans, far below the limit.
    """
    scans = data.count(b"\xff\xda")
    if scans > MAX_JPEG_SCANS:
        raise ValueError(
            f"JPEG data with {scans} scans, more than the {MAX_JPEG_SCANS} a JPEG may have "
            "here (each scan of a progressive JPEG is a pass over the whole image)"
        )


def compressed_size(data: ImageData) -> tuple[str, int, int]:
    """``(kind, width, height)`` of PNG or JPEG data, read from its header without decoding.

    The size is the one the decoder will allocate: PNG's IHDR chunk, which the format requires
    first; for JPEG the frame header libjpeg reads, found by libjpeg's marker rules
    (:func:`_jpeg_size`), however much data lies before it. Raises ``ValueError`` for anything
    else, a header cut short or malformed, or a JPEG of more than :data:`MAX_JPEG_SCANS`
    scans (the decoding time of a JPEG grows with its scans, not with its pixels alone).
    """
    data = bytes(data)
    if data.startswith(_PNG_SIGNATURE):
        return ("png", *_png_size(data))
    if data.startswith(b"\xff\xd8\xff"):  # what OpenCV takes for JPEG
        return ("jpeg", *_jpeg_size(data))
    raise ValueError(f"compressed data is neither PNG nor JPEG (first bytes {data[:8].hex(' ')})")


def file_image_size(data: ImageData) -> tuple[str, int, int]:
    """``(kind, width, height)`` of an image file's data, read from its header: PNG and JPEG
    as :func:`compressed_size` reads them, BMP (its info header), PNM (``P1``-``P6``) and TIFF
    (the first image's tags 256 and 257, which OpenCV decodes). ``ValueError`` for any other
    format, so that no file is decoded whose size was not checked first (a 1 kB RLE BMP can
    declare 32000 x 32000).
    """
    data = bytes(data)
    if data.startswith((_PNG_SIGNATURE, b"\xff\xd8\xff")):
        return compressed_size(data)
    if data.startswith(b"BM"):
        return ("bmp", *_bmp_size(data))
    if len(data) >= 2 and data[0:1] == b"P" and data[1:2] in b"123456":
        return ("pnm", *_pnm_size(data))
    if data.startswith((b"II*\x00", b"MM\x00*")):
        return ("tiff", *_tiff_size(data))
    raise ValueError(
        "not a PNG, JPEG, BMP, PNM or TIFF file (the formats whose size can be checked "
        f"before decoding; first bytes {data[:8].hex(' ')})"
    )


def _bmp_size(data: bytes) -> tuple[int, int]:
    """BMP: the info header's size at byte 14 says which header follows (12: OS/2 core,
    16-bit sizes; else 32-bit, a negative height meaning top-down rows).
    """
    if len(data) < 26:
        raise ValueError("BMP data cut short in its headers")
    header = int.from_bytes(data[14:18], "little")
    if header == 12:
        return int.from_bytes(data[18:20], "little"), int.from_bytes(data[20:22], "little")
    width = int.from_bytes(data[18:22], "little", signed=True)
    height = int.from_bytes(data[22:26], "little", signed=True)
    return abs(width), abs(height)


def _pnm_size(data: bytes) -> tuple[int, int]:
    """PNM: the magic, then width and height as decimal tokens (``#`` comments between)."""
    tokens: list[bytes] = []
    for line in data[2:4096].splitlines():
        tokens += line.split(b"#", 1)[0].split()
        if len(tokens) >= 2:
            break
    if len(tokens) < 2 or not all(token.isdigit() for token in tokens[:2]):
        raise ValueError("PNM data without a width and height in its header")
    return int(tokens[0]), int(tokens[1])


def _tiff_size(data: bytes) -> tuple[int, int]:
    """TIFF: ImageWidth (256) and ImageLength (257) of the first image file directory."""
    order: Literal["little", "big"] = "little" if data[:2] == b"II" else "big"
    if len(data) < 8:
        raise ValueError("TIFF data cut short in its header")
    at = int.from_bytes(data[4:8], order)
    if at + 2 > len(data):
        raise ValueError("TIFF data cut short before its first directory")
    size: dict[int, int] = {}
    for k in range(int.from_bytes(data[at : at + 2], order)):
        entry = data[at + 2 + 12 * k : at + 14 + 12 * k]
        if len(entry) < 12:
            raise ValueError("TIFF data cut short in its first directory")
        tag, kind = int.from_bytes(entry[0:2], order), int.from_bytes(entry[2:4], order)
        if tag in (256, 257):
            size[tag] = int.from_bytes(entry[8:10] if kind == 3 else entry[8:12], order)
    if len(size) < 2:
        raise ValueError("TIFF data whose first image has no width or height tag")
    return size[256], size[257]


def decoded_to_gray(
    decoded: np.ndarray, *, bit_depth: int | None = None, value_range: ValueRange = None
) -> np.ndarray:
    """Gray uint8 from what ``cv2.imdecode``/``cv2.imread`` return with ``IMREAD_UNCHANGED``:
    ``(H, W)``, ``(H, W, 3)`` BGR or ``(H, W, 4)`` BGRA, of uint8, uint16 or float32; 16-bit
    and float data are scaled as in :func:`imgmsg_to_gray`.
    """
    if decoded.ndim == 3:
        if decoded.shape[2] == 1:
            decoded = decoded[:, :, 0]
        else:
            code = cv2.COLOR_BGRA2GRAY if decoded.shape[2] == 4 else cv2.COLOR_BGR2GRAY
            decoded = cv2.cvtColor(decoded, code)
    if decoded.dtype != np.uint8:
        decoded = _scale_to_uint8(decoded, bit_depth, value_range)
    return np.ascontiguousarray(decoded)


def compressed_to_gray(
    msg: Any,
    *,
    bit_depth: int | None = None,
    value_range: ValueRange = None,
    max_pixels: int | None = DEFAULT_MAX_PIXELS,
) -> np.ndarray:
    """Decode a ``sensor_msgs/CompressedImage`` (PNG or JPEG data) to ``(H, W)`` uint8 gray.

    The size in the data's header is checked against ``max_pixels`` before decoding, so a
    small message claiming a huge image costs nothing. 16-bit PNGs are scaled as in
    :func:`imgmsg_to_gray`. Raises ``ValueError`` naming the ``format`` field when the data is
    empty, not PNG/JPEG, too large, or cannot be decoded.
    """
    fmt = short_repr(str(getattr(msg, "format", "")))
    data = np.frombuffer(msg.data, dtype=np.uint8)
    if data.size == 0:
        raise ValueError(f"compressed image has empty data (format={fmt})")
    try:
        kind, width, height = compressed_size(data)
    except ValueError as error:
        raise ValueError(f"{error} (format={fmt}, len(data)={data.size})") from None
    if width <= 0 or height <= 0:
        raise ValueError(f"{kind} header gives zero size {width}x{height} (format={fmt})")
    _check_pixels(width, height, max_pixels, f"{kind} image (format={fmt})")
    try:
        decoded = cv2.imdecode(data, cv2.IMREAD_UNCHANGED)
    except cv2.error as error:
        decoded = None
        reason = str(error).strip().splitlines()[-1]
    else:
        reason = "OpenCV could not decode it"
    if decoded is None:
        raise ValueError(
            f"cannot decode compressed image: format={fmt}, len(data)={data.size}: {reason}"
        )
    return decoded_to_gray(decoded, bit_depth=bit_depth, value_range=value_range)


def message_to_gray(
    msg: Any, *, bit_depth: int | None = None, max_pixels: int | None = DEFAULT_MAX_PIXELS
) -> np.ndarray:
    """``(H, W)`` uint8 gray from a ``sensor_msgs/Image`` or ``CompressedImage`` (told apart by
    the ``format`` field only the latter has). Raises ``ValueError`` for a bad image.
    """
    if hasattr(msg, "format"):
        return compressed_to_gray(msg, bit_depth=bit_depth, max_pixels=max_pixels)
    return imgmsg_to_gray(msg, bit_depth=bit_depth, max_pixels=max_pixels)
