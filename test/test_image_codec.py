"""Image conversion: every encoding against cv2/hand-built references, padding, endianness,
errors.
"""

import zlib
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from dac_ros.image_codec import (
    ENCODINGS,
    compressed_to_gray,
    imgmsg_to_gray,
    imgmsg_to_numpy,
)
from dac_ros.ros_messages import numpy_to_imgmsg
from dac_ros.testing import jpeg_with_hidden_frame, png_claiming

RNG = np.random.default_rng(7)
H, W = 6, 8


def make_msg(
    array: np.ndarray, encoding: str, *, pad: int = 0, big_endian: bool = False, data_type=bytes
):
    """A message-like object built by hand: rows padded by ``pad`` bytes, chosen byte order."""
    array = np.ascontiguousarray(array)
    if array.dtype.itemsize > 1:
        array = array.astype(array.dtype.newbyteorder(">" if big_endian else "<"))
    rows = array.reshape(array.shape[0], -1).view(np.uint8)
    padded = np.zeros((rows.shape[0], rows.shape[1] + pad), np.uint8)
    padded[:, : rows.shape[1]] = rows
    padded[:, rows.shape[1] :] = 0xAB  # garbage in the padding must be ignored
    height = array.shape[0] if encoding not in ("nv12", "nv21") else array.shape[0] * 2 // 3
    return SimpleNamespace(
        height=height,
        width=array.shape[1],
        encoding=encoding,
        is_bigendian=big_endian,
        step=padded.shape[1],
        data=data_type(padded.tobytes()),
    )


def random_image(dtype, channels):
    shape = (H, W) if channels == 1 else (H, W, channels)
    if dtype == np.float32:
        return RNG.random(shape, dtype=np.float32) * 100
    return RNG.integers(0, np.iinfo(dtype).max + 1, size=shape, dtype=dtype)


@pytest.mark.parametrize("encoding", sorted(e for e in ENCODINGS if ENCODINGS[e].planar_rows == 1))
@pytest.mark.parametrize("pad", [0, 3])
@pytest.mark.parametrize("big_endian", [False, True])
def test_every_encoding_round_trips_with_padding_and_byte_order(encoding, pad, big_endian):
    layout = ENCODINGS[encoding]
    image = random_image(layout.dtype.type, layout.channels)
    decoded = imgmsg_to_numpy(make_msg(image, encoding, pad=pad, big_endian=big_endian))
    assert decoded.dtype == layout.dtype and decoded.dtype.isnative
    np.testing.assert_array_equal(decoded, image)


def test_decoding_is_zero_copy_when_no_swap_is_needed():
    image = random_image(np.uint8, 3)
    msg = make_msg(image, "bgr8", pad=4)
    decoded = imgmsg_to_numpy(msg)
    assert np.shares_memory(decoded, np.frombuffer(msg.data, np.uint8))
    assert not decoded.flags.writeable  # the message can not be modified through the view


@pytest.mark.parametrize("data_type", [bytes, bytearray, lambda b: np.frombuffer(b, np.uint8)])
def test_rclpy_and_rosbags_style_data_fields(data_type):
    import array

    image = random_image(np.uint16, 1)
    for wrap in (data_type, lambda b: array.array("B", b)):
        decoded = imgmsg_to_numpy(make_msg(image, "mono16", data_type=wrap))
        np.testing.assert_array_equal(decoded, image)


@pytest.mark.parametrize(
    "encoding,code",
    [
        ("bgr8", cv2.COLOR_BGR2GRAY),
        ("rgb8", cv2.COLOR_RGB2GRAY),
        ("8UC3", cv2.COLOR_BGR2GRAY),
        ("bgra8", cv2.COLOR_BGRA2GRAY),
        ("rgba8", cv2.COLOR_RGBA2GRAY),
    ],
)
def test_colour_to_gray_matches_cvtcolor(encoding, code):
    image = random_image(np.uint8, ENCODINGS[encoding].channels)
    gray = imgmsg_to_gray(make_msg(image, encoding, pad=2))
    np.testing.assert_array_equal(gray, cv2.cvtColor(image, code))


def test_16bit_colour_gray_uses_cvtcolor_then_bit_depth():
    image = RNG.integers(0, 4096, size=(H, W, 3), dtype=np.uint16)
    gray = imgmsg_to_gray(make_msg(image, "rgb16", big_endian=True), bit_depth=12)
    expected = np.minimum(cv2.cvtColor(image, cv2.COLOR_RGB2GRAY) >> 4, 255).astype(np.uint8)
    np.testing.assert_array_equal(gray, expected)


def test_12bit_mono16_is_not_black_by_default():
    image = np.full((H, W), 4095, np.uint16)
    image[0, 0] = 0
    gray = imgmsg_to_gray(make_msg(image, "mono16"))
    assert gray.dtype == np.uint8 and gray.max() == 255 and gray.min() == 0
    np.testing.assert_array_equal(
        imgmsg_to_gray(make_msg(image, "mono16"), bit_depth=16), (image >> 8).astype(np.uint8)
    )


def test_value_range_scaling_for_16bit_and_float():
    image = np.array([[0, 1000, 2000, 3000]], np.uint16)
    gray = imgmsg_to_gray(make_msg(image, "16UC1"), value_range=(1000, 2000))
    np.testing.assert_array_equal(gray, [[0, 0, 255, 255]])
    depth = np.array([[0.5, 1.0, np.nan, 2.0]], np.float32)
    gray = imgmsg_to_gray(make_msg(depth, "32FC1"))
    np.testing.assert_array_equal(gray, [[0, 85, 0, 255]])


def test_yuv422_takes_the_luma_bytes_and_matches_cvtcolor():
    packed = random_image(np.uint8, 2)
    np.testing.assert_array_equal(
        imgmsg_to_gray(make_msg(packed, "yuv422")), cv2.cvtColor(packed, cv2.COLOR_YUV2GRAY_UYVY)
    )
    np.testing.assert_array_equal(
        imgmsg_to_gray(make_msg(packed, "yuv422_yuy2")),
        cv2.cvtColor(packed, cv2.COLOR_YUV2GRAY_YUY2),
    )


@pytest.mark.parametrize("encoding", ["nv12", "nv21"])
def test_semi_planar_yuv(encoding):
    planes = random_image(np.uint8, 1)[:H]
    planes = np.vstack([planes, planes[: H // 2]])  # H rows of Y, H/2 rows of chroma
    msg = make_msg(planes, encoding, pad=2)
    np.testing.assert_array_equal(imgmsg_to_numpy(msg), planes)
    np.testing.assert_array_equal(imgmsg_to_gray(msg), planes[:H])


def mosaic(bgr: np.ndarray, pattern: str) -> np.ndarray:
    """Sample a BGR image through a Bayer filter named as ROS does (top-left 2x2 block)."""
    channel = {"r": 2, "g": 1, "b": 0}
    out = np.zeros(bgr.shape[:2], bgr.dtype)
    for k, name in enumerate(pattern):
        dy, dx = divmod(k, 2)
        out[dy::2, dx::2] = bgr[dy::2, dx::2, channel[name]]
    return out


@pytest.mark.parametrize("pattern", ["rggb", "bggr", "gbrg", "grbg"])
@pytest.mark.parametrize("depth", [8, 16])
def test_bayer_patterns_demosaic_to_the_right_gray(pattern, depth):
    # A flat colour: the correct demosaic gives its exact luma, a wrong pattern does not.
    dtype = np.uint8 if depth == 8 else np.uint16
    colour = np.array([40, 120, 220], dtype) * (1 if depth == 8 else 256)  # B, G, R
    bgr = np.broadcast_to(colour, (16, 16, 3)).copy()
    msg = make_msg(mosaic(bgr, pattern), f"bayer_{pattern}{depth}")
    gray = imgmsg_to_gray(msg, bit_depth=16) if depth == 16 else imgmsg_to_gray(msg)
    expected = 0.299 * 220 + 0.587 * 120 + 0.114 * 40
    assert np.abs(gray[4:-4, 4:-4].astype(float) - expected).max() <= 1.5


def test_compressed_jpeg_and_png():
    image = cv2.GaussianBlur(random_image(np.uint8, 3), (3, 3), 0)
    _, png = cv2.imencode(".png", image)
    gray = compressed_to_gray(SimpleNamespace(format="png", data=png.tobytes()))
    np.testing.assert_array_equal(gray, cv2.cvtColor(image, cv2.COLOR_BGR2GRAY))
    _, jpg = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 100])
    gray = compressed_to_gray(SimpleNamespace(format="bgr8; jpeg compressed bgr8", data=jpg))
    assert np.abs(gray.astype(int) - cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)).mean() < 4
    deep = np.array([[0, 4095]], np.uint16)
    _ok, png16 = cv2.imencode(".png", deep)
    np.testing.assert_array_equal(
        compressed_to_gray(SimpleNamespace(format="16UC1; png compressed", data=png16)), [[0, 255]]
    )


@pytest.mark.parametrize("data", [b"", b"not an image at all"])
def test_compressed_garbage_raises_naming_format(data):
    with pytest.raises(ValueError, match="format='jpeg'"):
        compressed_to_gray(SimpleNamespace(format="jpeg", data=data))


@pytest.mark.ros
@pytest.mark.parametrize(
    "encoding,dtype,channels",
    [
        ("mono8", np.uint8, 1),
        ("bgr8", np.uint8, 3),
        ("rgb8", np.uint8, 3),
        ("mono16", np.uint16, 1),
        ("32FC1", np.float32, 1),
    ],
)
def test_numpy_to_imgmsg_round_trip_with_real_message(encoding, dtype, channels):
    from sensor_msgs.msg import Image
    from std_msgs.msg import Header

    image = random_image(dtype, channels)
    header = Header(frame_id="camera")
    msg = numpy_to_imgmsg(image, encoding, header)
    assert isinstance(msg, Image) and msg.header.frame_id == "camera"
    assert (msg.height, msg.width, msg.step) == (H, W, W * channels * np.dtype(dtype).itemsize)
    np.testing.assert_array_equal(imgmsg_to_numpy(msg), image)


@pytest.mark.parametrize(
    "mutate,match",
    [
        (dict(encoding="hsv9"), "unsupported image encoding 'hsv9'"),
        (dict(height=0), "zero size: height=0"),
        (dict(width=0), "zero size: height=6, width=0"),
        (dict(step=5), r"step=5 is smaller than width\*bytes_per_pixel=8\*3=24"),
        (dict(data=b"\0" * 10), r"len\(data\)=10 does not match height\*step=6\*24=144"),
    ],
)
def test_malformed_messages_raise_value_error_naming_the_field(mutate, match):
    msg = make_msg(random_image(np.uint8, 3), "bgr8")
    for key, value in mutate.items():
        setattr(msg, key, value)
    with pytest.raises(ValueError, match=match):
        imgmsg_to_numpy(msg)


def test_numpy_to_imgmsg_rejects_mismatched_arrays():
    with pytest.raises(ValueError, match="shape"):
        numpy_to_imgmsg(np.zeros((4, 4), np.uint8), "bgr8")
    with pytest.raises(ValueError, match="dtype float64"):
        numpy_to_imgmsg(np.zeros((4, 4)), "mono8")
    with pytest.raises(ValueError, match="cannot encode to 'yuv422'"):
        numpy_to_imgmsg(np.zeros((4, 4), np.uint8), "yuv422")


def test_input_message_is_never_modified():
    image = random_image(np.uint16, 3)
    msg = make_msg(image, "bgr16", pad=2, big_endian=True, data_type=bytearray)
    before = bytes(msg.data)
    imgmsg_to_gray(msg)
    assert bytes(msg.data) == before


def test_compressed_size_reads_png_and_jpeg_headers_without_decoding():
    from dac_ros.image_codec import compressed_size

    image = RNG.integers(0, 255, (37, 53, 3), dtype=np.uint8)
    assert compressed_size(cv2.imencode(".png", image)[1]) == ("png", 53, 37)
    assert compressed_size(cv2.imencode(".jpg", image)[1]) == ("jpeg", 53, 37)
    progressive = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_PROGRESSIVE, 1])[1]
    assert compressed_size(progressive) == ("jpeg", 53, 37)
    assert compressed_size(png_claiming(40000, 40000)) == ("png", 40000, 40000)
    with pytest.raises(ValueError, match="neither PNG nor JPEG"):
        compressed_size(cv2.imencode(".bmp", image)[1])
    with pytest.raises(ValueError, match="without a frame header"):
        compressed_size(cv2.imencode(".jpg", image)[1][:20])


def test_images_above_max_pixels_are_refused_before_decoding():
    bomb = SimpleNamespace(format="png", data=png_claiming(40000, 40000))  # 69 bytes
    assert len(bomb.data) < 100
    with pytest.raises(
        ValueError,
        match=r"png image \(format='png'\) is 40000x40000 = "
        r"1600000000 pixels, more than the limit "
        r"image.max_pixels=8847360",
    ):
        compressed_to_gray(bomb)
    # just inside the limit, the header check passes and decoding itself fails cleanly
    # (the data holds 8x8 pixels): a ValueError, never cv2.error
    fake_4k = SimpleNamespace(format="png", data=png_claiming(4096, 2160))
    with pytest.raises(ValueError, match="cannot decode compressed image"):
        compressed_to_gray(fake_4k)
    raw = SimpleNamespace(
        height=20000, width=20000, encoding="mono8", is_bigendian=0, step=20000, data=b"\0" * 10
    )
    with pytest.raises(ValueError, match="image is 20000x20000 = 400000000 pixels, more than"):
        imgmsg_to_gray(raw)
    small = make_msg(RNG.integers(0, 255, (H, W), dtype=np.uint8), "mono8")
    with pytest.raises(ValueError, match=r"more than the limit image\.max_pixels=47"):
        imgmsg_to_gray(small, max_pixels=47)
    assert imgmsg_to_gray(small, max_pixels=48).shape == (H, W)


def test_opencv_errors_become_value_errors():
    # without our limit, OpenCV's own (2**30 pixels) makes imdecode raise cv2.error
    bomb = SimpleNamespace(format="png", data=png_claiming(40000, 40000))
    with pytest.raises(cv2.error):
        cv2.imdecode(np.frombuffer(bomb.data, np.uint8), cv2.IMREAD_UNCHANGED)
    with pytest.raises(ValueError, match="cannot decode compressed image: format='png'"):
        compressed_to_gray(bomb, max_pixels=None)


def test_constant_float_frames_are_black_whatever_their_value():
    for value in (0.0, 7.5, 1e16, -3e20):
        msg = make_msg(np.full((H, W), value, np.float32), "32FC1")
        assert not imgmsg_to_gray(msg).any(), value
    ramp = np.linspace(1e16, 2e16, H * W, dtype=np.float32).reshape(H, W)
    gray = imgmsg_to_gray(make_msg(ramp, "32FC1"))
    assert (
        gray[0, 0] == 0 and gray[-1, -1] == 255 and np.all(np.diff(gray.ravel().astype(int)) >= 0)
    )


def test_message_to_gray_tells_compressed_from_raw_and_bit_depth_range_is_enforced():
    from dac_ros.config import pipeline_config
    from dac_ros.image_codec import message_to_gray

    image = RNG.integers(0, 4096, (H, W), dtype=np.uint16)
    raw = make_msg(image, "mono16")
    packed = SimpleNamespace(
        format="16UC1; png compressed", data=cv2.imencode(".png", image)[1].tobytes()
    )
    np.testing.assert_array_equal(message_to_gray(raw, bit_depth=12), (image >> 4).astype(np.uint8))
    np.testing.assert_array_equal(
        message_to_gray(packed, bit_depth=12), (image >> 4).astype(np.uint8)
    )
    for bad in (1, 7, 17):
        with pytest.raises(ValueError, match=r"image\.bit_depth"):
            pipeline_config({"image.bit_depth": bad})
    assert pipeline_config({"image.bit_depth": 12}).decode.bit_depth == 12


def test_jpeg_size_is_the_frame_libjpeg_reads_not_a_pseudo_markers():
    from dac_ros.image_codec import compressed_size

    # FF 00 hides a 640x480 frame from a naive walk, which would find the 16x16 one
    smuggled = jpeg_with_hidden_frame(640, 480)
    assert compressed_size(smuggled) == ("jpeg", 640, 480)
    assert cv2.imdecode(np.frombuffer(smuggled, np.uint8), cv2.IMREAD_UNCHANGED).shape == (480, 640)
    bomb = SimpleNamespace(format="jpeg", data=jpeg_with_hidden_frame(24000, 24000))
    assert len(bomb.data) < 2000
    with pytest.raises(ValueError, match=r"jpeg image \(format='jpeg'\) is 24000x24000 = "):
        compressed_to_gray(bomb)
    # more than 64 KiB of APP segments before the frame header is still a valid JPEG
    image = RNG.integers(0, 255, (37, 53), dtype=np.uint8)
    plain = cv2.imencode(".jpg", image)[1].tobytes()
    app1 = b"\xff\xe1" + (65535).to_bytes(2, "big") + bytes(65533)
    padded = plain[:2] + app1 * 3 + plain[2:]
    assert compressed_size(padded) == ("jpeg", 53, 37)
    assert compressed_to_gray(SimpleNamespace(format="jpeg", data=padded)).shape == (37, 53)
    # fill bytes and stuffed zeros between segments are skipped, as libjpeg does
    assert compressed_size(plain[:2] + b"\xff\x00\xff\xff" + plain[2:]) == ("jpeg", 53, 37)
    # what libjpeg refuses before the frame header is refused here
    for before_frame, what in (
        (b"\xff\xd8", "FFD8"),
        (b"\xff\xd9", "FFD9"),
        (b"\xff\xda\x00\x02", "FFDA"),
        (b"\xff\xe1\x00\x01", "length 1"),
    ):
        with pytest.raises(ValueError, match=what):
            compressed_size(plain[:2] + before_frame + plain[2:])


def _jpeg_fuzz_case(rng, frame) -> bytes:
    """One JPEG of a header fuzz: SOI, 1-4 random parts, a frame; sometimes bytes flipped or cut.

    ``frame(width, height)`` gives a 16x16 JPEG without SOI whose frame header claims that size.
    """

    def size():
        return int(rng.integers(1, 200)), int(rng.integers(1, 200))

    def segment(marker, payload, length=None):
        length = len(payload) + 2 if length is None else length
        return bytes([0xFF, marker]) + length.to_bytes(2, "big") + payload

    def payload():
        data = bytearray(rng.integers(0, 256, int(rng.integers(0, 300)), dtype=np.uint8).tobytes())
        if data and rng.random() < 0.5:  # a frame header inside the payload
            at = int(rng.integers(0, len(data)))
            data[at:at] = frame(*size())[frame(1, 1).index(b"\xff\xc0") :][:13]
        return bytes(data)

    parts = []
    for _ in range(int(rng.integers(1, 5))):
        kind = int(rng.integers(0, 9))
        if kind == 0:
            parts.append(segment(0xE0 + int(rng.integers(0, 16)), payload()))
        elif kind == 1:
            parts.append(segment(0xFE, payload()))
        elif kind == 2:  # FF 00 and a length hiding a frame from a naive walk
            hidden = frame(*size())
            parts.append(b"\xff\x00" + (len(hidden) + 2).to_bytes(2, "big") + hidden)
        elif kind == 3:
            parts.append(b"\xff" * int(rng.integers(1, 5)))
        elif kind == 4:  # stray bytes (no FF among them)
            parts.append(rng.integers(0, 255, int(rng.integers(1, 20)), dtype=np.uint8).tobytes())
        elif kind == 5:
            parts.append(bytes([0xFF, int(rng.choice([0x01, *range(0xD0, 0xD8)]))]))
        elif kind == 6:  # another frame's tables and header
            parts.append(frame(*size())[: frame(1, 1).index(b"\xff\xc4")])
        elif kind == 7:  # a length field that lies
            parts.append(segment(0xE1, payload(), int(rng.integers(0, 65536))))
        else:  # segments over 64 KiB in all
            parts.append(segment(0xE2, bytes(65533)) * 2)
    data = bytearray(b"\xff\xd8" + b"".join(parts) + frame(*size()))
    if rng.random() < 0.3:
        for at in rng.integers(2, min(len(data), 400), int(rng.integers(1, 4))):
            data[at] = int(rng.integers(0, 256))
    if rng.random() < 0.1:
        del data[int(rng.integers(2, len(data))) :]
    return bytes(data)


def _png_fuzz_case(rng, plain: bytes) -> bytes:
    """One PNG of a header fuzz: IHDR sizes (CRC right or wrong), chunks before or after it,
    APNG frame controls claiming other sizes, flipped bytes, a cut.
    """

    def chunk(kind, body, crc=True):
        check = zlib.crc32(kind + body) if crc else int(rng.integers(0, 2**32))
        return len(body).to_bytes(4, "big") + kind + body + check.to_bytes(4, "big")

    width, height = int(rng.integers(1, 200)), int(rng.integers(1, 200))
    ihdr = width.to_bytes(4, "big") + height.to_bytes(4, "big") + plain[24:29]
    chunks = [chunk(b"IHDR", ihdr, crc=rng.random() < 0.8)]
    kind = int(rng.integers(0, 5))
    if kind == 1:
        chunks.insert(0, chunk(b"tEXt", b"a\0b"))
    elif kind == 2:
        chunks.append(chunk(b"IHDR", (400).to_bytes(4, "big") * 2 + plain[24:29]))
    elif kind == 3:
        chunks[0] = chunk(b"IHDR", ihdr + b"\0" * int(rng.integers(1, 8)))
    elif kind == 4:  # APNG: one frame whose control claims another size
        fctl = (
            (0).to_bytes(4, "big")
            + int(rng.integers(1, 400)).to_bytes(4, "big") * 2
            + bytes(8)
            + (1).to_bytes(2, "big") * 2
            + b"\0\0"
        )
        chunks += [chunk(b"acTL", (1).to_bytes(4, "big") + bytes(4)), chunk(b"fcTL", fctl)]
    data = bytearray(plain[:8] + b"".join(chunks) + plain[33:])
    if rng.random() < 0.2:
        for at in rng.integers(8, min(len(data), 60), int(rng.integers(1, 3))):
            data[at] = int(rng.integers(0, 256))
    if rng.random() < 0.1:
        del data[int(rng.integers(8, len(data))) :]
    return bytes(data)


def test_seeded_fuzz_of_jpeg_and_png_headers_never_decodes_more_than_the_limit():
    """Whatever the markers, lengths, pseudo-markers and chunks, a decode that the size check
    lets through gives exactly the size it read, so never more than ``max_pixels``.
    """
    from dac_ros.image_codec import compressed_size

    rng = np.random.default_rng(22)
    limit = 64 * 64
    decoy = cv2.imencode(".jpg", RNG.integers(0, 256, (16, 16), dtype=np.uint8))[1].tobytes()
    sof = decoy.index(b"\xff\xc0")

    def frame(width, height):
        data = bytearray(decoy)
        data[sof + 5 : sof + 9] = height.to_bytes(2, "big") + width.to_bytes(2, "big")
        return bytes(data[2:])

    plain_png = cv2.imencode(".png", np.zeros((16, 16), np.uint8))[1].tobytes()
    outcomes = {"refused": 0, "over the limit": 0, "decoded": 0, "undecodable": 0}
    for case in range(3000):
        data = _jpeg_fuzz_case(rng, frame) if case % 3 else _png_fuzz_case(rng, plain_png)
        try:
            _kind, width, height = compressed_size(data)
        except ValueError:
            outcomes["refused"] += 1
            continue
        if width * height > limit or width * height == 0:
            outcomes["over the limit"] += 1
            continue
        decoded = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
        if decoded is None:
            outcomes["undecodable"] += 1
            continue
        outcomes["decoded"] += 1
        assert decoded.shape[:2] == (height, width), (case, data[:64].hex())
    # every branch is exercised, so the property was tested, not skipped
    assert min(outcomes.values()) >= 100, outcomes
