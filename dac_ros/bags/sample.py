"""A sample bag to try the tools on (``dac_sample_bag``): a camera turning over a real
picture, with the calibration and a gyro consistent with it.

The frames are :func:`~dac_ros.synthetic_sequence.make_rotation_sequence` of scikit-image's
astronaut (640 x 480 mono8 at 10 Hz, turning at up to 10 degrees per frame); beside them a
``sensor_msgs/CameraInfo`` per frame (plumb_bob, no distortion, focal 500 px) and a
``sensor_msgs/Imu`` at 200 Hz with the camera's body rates plus a small bias and noise, so a
node with ``imu.enabled`` predicts each pair from it. Frames are logged 30 ms after their
stamps, as a recorder would receive them. rclpy-free (written with rosbags).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from .common import BagError

#: The sample's topics, as the node reads them beside ``-r image:=/camera/image_raw``.
IMAGE_TOPIC = "/camera/image_raw"
CAMERA_INFO_TOPIC = "/camera/camera_info"
IMU_TOPIC = "/imu"

#: Stamp of the first frame, ns.
FIRST_STAMP_NS = 5_000_000_000

#: The frames are logged this long after their stamps, as a recorder receives them (the IMU
#: at its stamps), so a replay brings the gyro samples around a frame before the frame.
LOG_DELAY_NS = 30_000_000


def write_sample_bag(path, frames: int = 40, storage: str = "sqlite3", seed: int = 0) -> Path:
    """Write the sample bag at ``path`` (a new folder).

    Parameters
    ----------
    path : str or Path
    frames : int
        Number of images, >= 2 (at 10 Hz).
    storage : str
        "sqlite3" or "mcap".
    seed : int
        Seeds the image and gyro noise.

    Returns
    -------
    Path

    Raises
    ------
    BagError
        ``path`` exists, ``frames < 2``, an unknown storage, or scikit-image is missing.
    """
    import cv2

    from ..synthetic_sequence import make_rotation_sequence
    from ..testing import write_image_bag

    path = Path(path)
    if frames < 2:
        raise BagError(f"--frames must be at least 2, got {frames}")
    if storage not in ("sqlite3", "mcap"):
        raise BagError(f"--storage must be sqlite3 or mcap, got {storage!r}")
    if path.exists() or path.is_symlink():
        raise BagError(f"{path} exists; name a new folder")
    try:
        from skimage.data import astronaut
    except ImportError:
        raise BagError(
            "the sample's picture comes from scikit-image: pip install scikit-image"
        ) from None
    source = cv2.resize(astronaut()[..., 1], (1024, 768))
    camera = make_rotation_sequence(source, frames, seed=seed)
    period_ns = round(1e9 * (camera.frame_times[1] - camera.frame_times[0]))
    gyro_ns = FIRST_STAMP_NS + np.round(camera.gyro_times * 1e9).astype(np.int64)
    return write_image_bag(
        path,
        camera.sequence.frames,
        topic=IMAGE_TOPIC,
        storage=storage,
        first_stamp_ns=FIRST_STAMP_NS,
        period_ns=period_ns,
        frame_id="camera_optical_frame",
        camera_info={
            "k": camera.k.ravel().tolist(),
            "d": [0.0] * 5,
            "distortion_model": "plumb_bob",
        },
        camera_info_topic=CAMERA_INFO_TOPIC,
        imu=(gyro_ns, camera.gyro_rates),
        imu_topic=IMU_TOPIC,
        log_delay_ns=LOG_DELAY_NS,
    )


def main(argv=None) -> int:
    """``dac_sample_bag OUT``: exit code 0 written, 2 refused (the reason on stderr)."""
    parser = argparse.ArgumentParser(
        prog="dac_sample_bag",
        description=(
            "Write a short rosbag2 to try dac_play and dac_bag on: a camera turning over a "
            f"real picture ({IMAGE_TOPIC}), its calibration ({CAMERA_INFO_TOPIC}) and a gyro "
            f"({IMU_TOPIC})."
        ),
    )
    parser.add_argument("out", type=Path, help="the bag folder to create")
    parser.add_argument("--frames", type=int, default=40, help="images at 10 Hz (default 40)")
    parser.add_argument("--storage", choices=("sqlite3", "mcap"), default="sqlite3")
    args = parser.parse_args(argv)
    try:
        path = write_sample_bag(args.out, args.frames, args.storage)
    except BagError as error:
        print(f"dac_sample_bag: error: {error}", file=sys.stderr)
        return 2
    print(
        f"dac_sample_bag: wrote {path} ({args.storage}): {args.frames} frames on {IMAGE_TOPIC}, "
        f"{args.frames} on {CAMERA_INFO_TOPIC}, the gyro at 200 Hz on {IMU_TOPIC}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
