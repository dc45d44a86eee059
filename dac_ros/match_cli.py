"""``dac_match IMAGE1 IMAGE2 --json OUT.json [--params dac.yaml] [--overlay OUT.png]``.

Runs the node's pipeline on two image files, without ROS. Exit codes: 0 success, 2 bad input
(unreadable file, different sizes, invalid parameter file).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import cv2
import numpy as np

from .config import SETTINGS_BY_NAME, load_yaml_settings, pipeline_config
from .overlay import draw_matches
from .pipeline import FrameMatcher


class InputError(Exception):
    """A user-facing problem with the inputs (exit code 2)."""


def read_gray(path: Path) -> np.ndarray:
    if not path.is_file():
        raise InputError(f"cannot read {path}: no such file")
    image = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if image is None:
        raise InputError(f"cannot read {path}: not an image OpenCV can decode")
    return image


def settings_from_file(path: Path | None) -> dict:
    """Pipeline settings from a ROS parameter file; node-only entries are ignored."""
    if path is None:
        return {}
    flat = load_yaml_settings(path)
    return {k: v for k, v in flat.items() if k in SETTINGS_BY_NAME}


def match_files(image1: Path, image2: Path, params: Path | None = None):
    """Match two image files; returns (PairResult, gray2)."""
    gray1, gray2 = read_gray(image1), read_gray(image2)
    if gray1.shape != gray2.shape:
        raise InputError(f"images differ in size: {image1} is {gray1.shape[1]}x{gray1.shape[0]},"
                         f" {image2} is {gray2.shape[1]}x{gray2.shape[0]}")
    try:
        config = pipeline_config(settings_from_file(params))
    except ValueError as error:
        raise InputError(str(error)) from None
    matcher = FrameMatcher(config)
    matcher.process(gray1)
    return matcher.process(gray2), gray2


def result_json(result) -> dict:
    dac = result.dac
    return {
        "keypoints1": result.keypoints1.astype(float).tolist(),
        "keypoints2": result.keypoints2.astype(float).tolist(),
        "matches": dac.matches.tolist(),
        "distances": dac.distances.tolist(),
        "occluded1": np.flatnonzero(dac.occluded1).tolist(),
        "occluded2": np.flatnonzero(dac.occluded2).tolist(),
        "epochs": dac.epochs,
        "converged": dac.converged,
        "stop_reason": dac.stop_reason,
        "timings_ms": {k: round(v, 3) for k, v in result.timings_ms.items()},
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="dac_match", description=(
        "Match SUSAN features between two images with DAC (no ROS needed)."))
    parser.add_argument("image1", type=Path)
    parser.add_argument("image2", type=Path)
    parser.add_argument("--params", type=Path, help="ROS 2 parameter file (config/dac.yaml form)")
    parser.add_argument("--json", type=Path, required=True, help="where to write the result")
    parser.add_argument("--overlay", type=Path, help="optional PNG with the matches drawn")
    args = parser.parse_args(argv)
    try:
        result, gray2 = match_files(args.image1, args.image2, args.params)
    except (InputError, ValueError) as error:
        print(f"dac_match: error: {error}", file=sys.stderr)
        return 2
    args.json.write_text(json.dumps(result_json(result), indent=1))
    if args.overlay is not None:
        canvas = draw_matches(gray2, result.keypoints1, result.keypoints2, result.matches,
                              result.dac.occluded1, result.dac.occluded2)
        if not cv2.imwrite(str(args.overlay), canvas):
            print(f"dac_match: error: cannot write {args.overlay}", file=sys.stderr)
            return 2
    dac = result.dac
    print(f"{len(result.keypoints1)} and {len(result.keypoints2)} features, {len(dac.matches)} "
          f"matches, {int(dac.occluded1.sum())}/{int(dac.occluded2.sum())} occluded, "
          f"{dac.epochs} epochs ({dac.stop_reason}), {result.timings_ms['total']:.1f} ms")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
