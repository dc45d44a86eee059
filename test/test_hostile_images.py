"""Image data that is cheap to send and expensive to decode is refused from its header: a
progressive JPEG that repeats a scan thousands of times, and (dac_match) any image file whose
declared size is over the limit, in every format accepted; other formats are not decoded.
"""

import os
import subprocess
import sys
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from dac_ros.image_codec import (
    MAX_JPEG_SCANS,
    compressed_size,
    compressed_to_gray,
    file_image_size,
)

BIN = os.path.dirname(sys.executable)


def textured(height: int, width: int) -> np.ndarray:
    rng = np.random.default_rng(7)
    return cv2.GaussianBlur(rng.integers(0, 256, (height, width), dtype=np.uint8), (5, 5), 1.5)


def progressive_jpeg(image: np.ndarray) -> bytes:
    ok, data = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_PROGRESSIVE, 1])
    assert ok
    return data.tobytes()


def repeated_scan_jpeg(image: np.ndarray, copies: int) -> bytes:
    """A progressive JPEG whose last scan (SOS to EOI) is repeated ``copies`` times: the
    shape of the decode bomb, each copy another pass over the whole image.
    """
    data = progressive_jpeg(image)
    last = data.rindex(b"\xff\xda")
    scan = data[last:-2]  # up to the EOI
    return data[:last] + scan * copies + b"\xff\xd9"


def test_a_jpeg_repeating_a_scan_is_refused_before_decoding():
    image = textured(48, 64)
    normal = progressive_jpeg(image)
    assert 2 <= normal.count(b"\xff\xda") <= MAX_JPEG_SCANS
    gray = compressed_to_gray(SimpleNamespace(format="jpeg", data=normal))
    assert gray.shape == (48, 64)
    at_limit = repeated_scan_jpeg(image, MAX_JPEG_SCANS - normal.count(b"\xff\xda") + 1)
    assert at_limit.count(b"\xff\xda") == MAX_JPEG_SCANS
    assert compressed_size(at_limit) == ("jpeg", 64, 48)
    bomb = repeated_scan_jpeg(image, 10_000)
    assert cv2.imdecode(np.frombuffer(bomb, np.uint8), cv2.IMREAD_UNCHANGED) is not None  # valid
    with pytest.raises(ValueError, match=r"JPEG data with 10005 scans, more than the 64"):
        compressed_to_gray(SimpleNamespace(format="jpeg", data=bomb))


@pytest.mark.parametrize("extension", [".png", ".jpg", ".bmp", ".pgm", ".ppm", ".tiff"])
def test_file_sizes_read_from_headers_equal_what_opencv_decodes(extension):
    for height, width in [(1, 1), (37, 53), (480, 640)]:
        image = textured(height, width)
        if extension == ".ppm":
            image = cv2.merge([image, image[::-1], image])
        data = cv2.imencode(extension, image)[1]
        decoded = cv2.imdecode(data, cv2.IMREAD_UNCHANGED)
        assert file_image_size(data)[1:] == (decoded.shape[1], decoded.shape[0]), extension


def rle8_bmp_claiming(width: int, height: int) -> bytes:
    """A 1 kB 8-bit run-length BMP declaring ``width`` x ``height``, its data one short run."""
    palette = bytes(4 * 256)
    pixels = b"\x02\x07\x00\x01"  # two pixels, then end of bitmap
    offset = 14 + 40 + len(palette)
    info = (
        (40).to_bytes(4, "little")
        + width.to_bytes(4, "little")
        + height.to_bytes(4, "little")
        + (1).to_bytes(2, "little")
        + (8).to_bytes(2, "little")
        + (1).to_bytes(4, "little")  # BI_RLE8
        + len(pixels).to_bytes(4, "little")
        + bytes(16)
    )
    size = offset + len(pixels)
    return (
        b"BM"
        + size.to_bytes(4, "little")
        + bytes(4)
        + offset.to_bytes(4, "little")
        + info
        + (palette + pixels)
    )


PEAK_RSS = (
    "import resource, subprocess, sys\n"
    "done = subprocess.run(sys.argv[1:])\n"
    "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss, file=sys.stderr)\n"
    "sys.exit(done.returncode)\n"
)


def peak_rss_of(argv) -> tuple[subprocess.CompletedProcess, float]:
    """Run argv from a fresh process; its result and its peak resident memory, MB."""
    done = subprocess.run(
        [sys.executable, "-c", PEAK_RSS, *argv], capture_output=True, text=True, timeout=120
    )
    return done, int(done.stderr.split()[-1]) / 1024


@pytest.mark.child
def test_dac_match_refuses_an_rle_bmp_bomb_and_formats_it_cannot_check(tmp_path):
    image = textured(48, 64)
    good = tmp_path / "good.png"
    cv2.imwrite(str(good), image)
    bomb = tmp_path / "bomb.bmp"
    bomb.write_bytes(rle8_bmp_claiming(32000, 32000))
    assert len(bomb.read_bytes()) < 1100
    assert file_image_size(bomb.read_bytes()) == ("bmp", 32000, 32000)
    done, peak = peak_rss_of(
        [f"{BIN}/dac_match", str(good), str(bomb), "--json", str(tmp_path / "x.json")]
    )
    assert done.returncode == 2, done.stderr
    assert "32000x32000 is more than image.max_pixels" in done.stderr
    assert peak < 1000, peak  # decoding it took 2.2 GB
    webp = tmp_path / "a.webp"
    webp.write_bytes(cv2.imencode(".webp", image)[1].tobytes())
    done = subprocess.run(
        [f"{BIN}/dac_match", str(good), str(webp), "--json", str(tmp_path / "x.json")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 2 and "not a PNG, JPEG, BMP, PNM or TIFF file" in done.stderr
