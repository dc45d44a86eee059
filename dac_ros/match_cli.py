"""``dac_match IMAGE1 IMAGE2 [--json OUT.json] [--overlay OUT.png] [--params dac.yaml]``.

Runs the node's pipeline on two image files, without ROS. Exit codes: 0 success, 2 bad input
(unreadable file, different sizes, invalid parameter file).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from .config import pipeline_config, settings_from_file
from .image_codec import DEFAULT_MAX_PIXELS, decoded_to_gray, file_image_size
from .kernel_cache import print_notice_if_compiling
from .overlay import draw_pair
from .pipeline import FrameMatcher, PairResult
from .visibility import OCCLUDED, OUT_OF_VIEW


class InputError(Exception):
    """A user-facing problem with the inputs (exit code 2)."""


def read_gray(
    path: Path, *, bit_depth: int | None = None, max_pixels: int | None = DEFAULT_MAX_PIXELS
) -> np.ndarray:
    """``(H, W)`` uint8 gray from an image file, converted as the node converts frames: colour
    by luma, 16-bit and float data scaled by ``bit_depth`` (None: from the image's maximum,
    so 12-bit data is not crushed to black).

    The size is checked against ``max_pixels`` from the file's header, before decoding
    (:func:`~dac_ros.image_codec.file_image_size`: PNG, JPEG, BMP, PNM, TIFF); other formats
    are refused, as a size could not be checked before OpenCV allocates it.
    """
    if path.is_dir():
        raise InputError(f"cannot read {path}: it is a folder, not an image file")
    if not path.exists():
        raise InputError(f"cannot read {path}: no such file")
    try:
        data = np.fromfile(path, np.uint8)
    except OSError as error:
        raise InputError(f"cannot read {path}: {error.strerror}") from None
    try:
        _kind, width, height = file_image_size(data)
    except ValueError as error:
        raise InputError(f"cannot read {path}: {error}") from None
    _refuse_over(path, width, height, max_pixels)
    image = cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if data.size else None
    if image is None:
        raise InputError(f"cannot read {path}: not an image OpenCV can decode")
    _refuse_over(path, image.shape[1], image.shape[0], max_pixels)
    try:
        return decoded_to_gray(image, bit_depth=bit_depth)
    except ValueError as error:
        raise InputError(f"cannot read {path}: {error}") from None


def _refuse_over(path: Path, width: int, height: int, max_pixels: int | None) -> None:
    if max_pixels is not None and width * height > max_pixels:
        raise InputError(
            f"cannot read {path}: {width}x{height} is more than "
            f"image.max_pixels={max_pixels} pixels"
        )


#: dac_match's overlay: at most one arrow per cell of this many px.
ARROW_SPACING = 16.0


def overlay_background(path: Path, gray: np.ndarray) -> np.ndarray:
    """The picture to draw the overlay on: the file in colour (8-bit BGR, as OpenCV reads
    it) where it has colour and the size matched, else ``gray`` (what was matched).
    """
    colour = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if colour is None or colour.shape[:2] != gray.shape:
        return gray
    return colour


def match_files(
    image1: Path, image2: Path, params: Path | None = None
) -> tuple[PairResult, np.ndarray]:
    """Match two image files as the node matches two consecutive frames.

    Parameters
    ----------
    image1, image2 : Path
        Files OpenCV reads (16-bit ones are scaled as the node scales them).
    params : Path, optional
        A ROS 2 parameter file (``config/dac.yaml`` form).

    Returns
    -------
    (PairResult, (H, W) uint8)
        The result and the second image in gray, for the overlay.

    Raises
    ------
    InputError
        Unreadable or mismatched images, an invalid parameter file.
    """
    try:
        config = pipeline_config(settings_from_file(params))
    except ValueError as error:
        raise InputError(str(error)) from None
    gray1, gray2 = (
        read_gray(path, bit_depth=config.decode.bit_depth, max_pixels=config.decode.max_pixels)
        for path in (image1, image2)
    )
    if gray1.shape != gray2.shape:
        raise InputError(
            f"images differ in size: {image1} is {gray1.shape[1]}x{gray1.shape[0]},"
            f" {image2} is {gray2.shape[1]}x{gray2.shape[0]}"
        )
    matcher = FrameMatcher(config)
    matcher.process(gray1)
    pair = matcher.process(gray2)
    assert pair is not None  # two frames of one size, no stamps: never a reset between
    return pair, gray2


def check_writable(path: Path, option: str) -> None:
    """Check that ``path`` can be created, before any work.

    Parameters
    ----------
    path : Path
    option : str
        The command-line option, for the message.

    Raises
    ------
    InputError
        Its folder is missing, is a file, or is not writable.
    """
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise InputError(f"{option} {path}: folder {folder} does not exist")
    if not os.access(folder, os.W_OK):
        raise InputError(f"{option} {path}: folder {folder} is not writable")


def refuse_overwriting_inputs(
    outputs: dict[str, Path | None], inputs: Iterable[Path | None]
) -> None:
    """Refuse an output path that names an input file, or another output.

    Parameters
    ----------
    outputs : dict
        Option name -> Path (or None when not given).
    inputs : iterable of Path or None

    Raises
    ------
    InputError
        Naming the option and the file it would overwrite.
    """

    def same(a: Path, b: Path) -> bool:
        if a.exists() and b.exists():
            return os.path.samefile(a, b)
        return a.resolve() == b.resolve()

    given = [(option, path) for option, path in outputs.items() if path is not None]
    for option, path in given:
        for source in (p for p in inputs if p is not None):
            if same(path, source):
                raise InputError(
                    f"{option} {path} is the input file {source}; refusing to overwrite it"
                )
    for k, (option, path) in enumerate(given):
        for other, other_path in given[k + 1 :]:
            if same(path, other_path):
                raise InputError(f"{option} and {other} name the same file {path}")


def result_json(result: PairResult) -> dict[str, Any]:
    """The JSON document of one pair (README, "On two images")."""
    dac = result.dac
    return {
        "keypoints1": result.keypoints1.astype(float).tolist(),
        "keypoints2": result.keypoints2.astype(float).tolist(),
        "matches": dac.matches.tolist(),
        "distances": dac.distances.tolist(),
        "occluded1": np.flatnonzero(result.states1 == OCCLUDED).tolist(),
        "occluded2": np.flatnonzero(result.states2 == OCCLUDED).tolist(),
        "out_of_view1": np.flatnonzero(result.states1 == OUT_OF_VIEW).tolist(),
        "out_of_view2": np.flatnonzero(result.states2 == OUT_OF_VIEW).tolist(),
        "epochs": dac.epochs,
        "converged": dac.converged,
        "stop_reason": dac.stop_reason,
        "track_ids1": result.track_ids1.tolist(),
        "track_ids2": result.track_ids2.tolist(),
        "brightness_thresholds": [round(t, 4) for t in result.thresholds],
        "timings_ms": {k: round(v, 3) for k, v in result.timings_ms.items()},
    }


def main(argv: Sequence[str] | None = None) -> int:
    """``dac_match``: exit code 0, or 2 for bad input (nothing written)."""
    parser = argparse.ArgumentParser(
        prog="dac_match",
        description=("Match SUSAN features between two images with DAC (no ROS needed)."),
    )
    parser.add_argument("image1", type=Path)
    parser.add_argument("image2", type=Path)
    parser.add_argument("--params", type=Path, help="ROS 2 parameter file (config/dac.yaml form)")
    parser.add_argument("--json", type=Path, help="where to write the result")
    parser.add_argument("--overlay", type=Path, help="optional PNG with the matches drawn")
    parser.add_argument(
        "--arrow-spacing",
        type=float,
        default=ARROW_SPACING,
        metavar="PX",
        help=(
            "overlay: at most one arrow per PX x PX cell, so textured areas stay readable "
            f"(default {ARROW_SPACING:g}; 0 draws every match)"
        ),
    )
    args = parser.parse_args(argv)
    if not args.arrow_spacing >= 0:
        parser.error(f"--arrow-spacing must be >= 0, got {args.arrow_spacing}")
    try:
        if args.json is not None:
            check_writable(args.json, "--json")
        refuse_overwriting_inputs(
            {"--json": args.json, "--overlay": args.overlay},
            (args.image1, args.image2, args.params),
        )
        if args.overlay is not None:
            check_writable(args.overlay, "--overlay")
            if not cv2.haveImageWriter(str(args.overlay)):
                raise InputError(
                    f"--overlay {args.overlay}: OpenCV cannot write that file type "
                    "(use .png or .jpg)"
                )
        print_notice_if_compiling("dac_match")
        result, gray2 = match_files(args.image1, args.image2, args.params)
        if args.json is not None:
            args.json.write_text(json.dumps(result_json(result), indent=1))
        if args.overlay is not None:
            canvas = draw_pair(
                overlay_background(args.image2, gray2),
                result,
                arrow_spacing=args.arrow_spacing,
                legend_below=True,
            )
            if not cv2.imwrite(str(args.overlay), canvas):
                raise InputError(f"cannot write {args.overlay}")
    except (InputError, ValueError) as error:
        print(f"dac_match: error: {error}", file=sys.stderr)
        return 2
    except OSError as error:
        print(f"dac_match: error: cannot write {error.filename}: {error.strerror}", file=sys.stderr)
        return 2
    dac = result.dac
    print(
        f"{len(result.keypoints1)} and {len(result.keypoints2)} features, {len(dac.matches)} "
        f"matches, {int(result.not_visible1.sum())}/{int(result.not_visible2.sum())} not "
        "visible in the other image, "
        f"{dac.epochs} epochs ({dac.stop_reason}), {result.timings_ms['total']:.1f} ms"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
