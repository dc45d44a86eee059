"""What the bag tools share: the output topics, a run's options (:class:`BagOptions`), the
errors, the stop request of the command lines, the run summary (:class:`BagSummary`) and the
progress line.

This module is rclpy-free and rosbags-free.
"""

from __future__ import annotations

import re
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")


OUTPUT_TOPICS = {
    "correspondences": ("/correspondences", "dac_ros/msg/Correspondences"),
    "occlusion_maps": ("/occlusion_maps", "dac_ros/msg/OcclusionMaps"),
    "debug_image": ("/dac_node/debug_image", "sensor_msgs/msg/Image"),
    "image_markers": ("/dac_node/image_markers", "visualization_msgs/msg/ImageMarker"),
}


class BagError(Exception):
    """A user-facing problem with the bag or the arguments (exit code 2)."""


@dataclass(frozen=True)
class BagOptions:
    """How a run of ``dac_bag`` reads and writes, beyond the pipeline's settings: one object
    from the command line (or the caller) to every unit of work (picklable).

    Attributes
    ----------
    storage : {"sqlite3", "mcap"}
        The output bags' storage.
    debug_image, image_markers : bool
        Also write the overlays on ``/dac_node/debug_image`` and ``visualization_msgs/
        ImageMarker`` records of the matches on ``/dac_node/image_markers`` (stamped like
        their images: open the input and output bags together in Foxglove); the keys of
        :data:`OUTPUT_TOPICS` beyond the correspondences and occlusion maps.
    camera_info_topic : str, optional
        Its ``sensor_msgs/CameraInfo`` records give the Correspondences their camera model
        and undistorted normalised coordinates, as in the node (a frame takes the record of
        its stamp, else the last before it). None: the topic beside the image topic, if the
        bag has it; "": none.
    imu_topic : str, optional
        A ``sensor_msgs/Imu`` topic: each pair's rotation is integrated from its gyro and
        becomes the pair's prior, as in the node (needs camera_info).
    gyro_config : GyroConfig, optional
        The IMU's time offset, rotation to the camera and longest gap
        (:func:`~dac_ros.bags.inputs.gyro_config_from` the ``imu.*`` settings of a parameter
        file).
    threads : int
        1: decode, detect and match each record in turn; 2: detect the next record in a
        worker process meanwhile (the same output); 0: the cores available, at most 2
        (:func:`~dac_ros.pipeline.pipeline_threads`).
    """

    storage: str = "sqlite3"
    debug_image: bool = False
    image_markers: bool = False
    camera_info_topic: str | None = None
    imu_topic: str | None = None
    gyro_config: Any = None
    threads: int = 1

    def __post_init__(self):
        if self.storage not in ("sqlite3", "mcap"):
            raise BagError(f"storage must be sqlite3 or mcap, got {self.storage!r}")
        if self.threads < 0:
            raise BagError(f"threads must be >= 0, got {self.threads!r}")

    def writes(self, key: str) -> bool:
        """Whether the output bags have the topic ``key`` of :data:`OUTPUT_TOPICS`."""
        return {"debug_image": self.debug_image, "image_markers": self.image_markers}.get(key, True)


#: Set by the command lines' signal handlers (:func:`request_stop`): the run stops at the next
#: record, and DAC within milliseconds, even where the exception the handler raises was
#: swallowed (Python drops an exception raised while a finaliser runs, for one).
STOP = threading.Event()


_stop_reason = ["interrupted"]


def request_stop(reason: str = "SIGINT") -> None:
    """Ask the running :func:`process_bag` or batch to stop (signal-handler safe): the next
    check raises KeyboardInterrupt for "SIGINT", else :class:`Interrupted` (``reason``).
    """
    _stop_reason[0] = reason
    STOP.set()


def check_stop() -> None:
    """Raise what :func:`request_stop` asked for (KeyboardInterrupt or Interrupted), if it did."""
    if STOP.is_set():
        if _stop_reason[0] == "SIGINT":
            raise KeyboardInterrupt
        raise Interrupted(_stop_reason[0])


class Interrupted(BaseException):
    """Raised by a SIGTERM handler (``dac_bag`` installs one): stop like Ctrl-C does. A
    BaseException, as KeyboardInterrupt is, so that no ``except Exception`` (a record that
    does not decode, a bag that does not open) takes it for an error of the input.
    """


def skip_category(reason: str) -> str:
    """The reason with its numbers replaced, so 55 frames with different sizes are one line."""
    return re.sub(r"\d+(\.\d+)?", "N", reason)


@dataclass
class BagSummary:
    """What a :func:`process_bag` run did. ``occluded`` counts the occluded features of both
    frames of every pair (as the node's statistics do); ``skipped`` maps a reason category
    to ``[count, first example]``; ``stopped_by`` says why a partial run ended.
    """

    frames: int = 0
    pairs: int = 0
    matches: int = 0
    occluded: int = 0
    resets: int = 0
    skipped: dict = field(default_factory=dict)  # category -> [count, first reason]
    seconds: float = 0.0
    output: Path | None = None
    partial: bool = False
    stopped_by: str | None = None
    camera_info_topic: str | None = None  # read for the normalised coordinates
    camera_infos: int = 0  # its valid records ...
    camera_infos_refused: int = 0  # ... and those that failed validation
    imu_topic: str | None = None  # --imu-topic: its gyro gives the pairs' rotation
    imu_samples: int = 0  # its samples kept ...
    imu_refused: int = 0  # ... and refused (not finite, a stamp already seen)
    gyro_used: int = 0  # pairs whose prior came from the gyro's rotation ...
    gyro_fallbacks: int = 0  # ... and pairs left without it (no camera_info, a gap, ...)
    gyro_fallback_reason: str = ""  # the first reason

    def add_pair(self, result) -> None:
        """Count one written pair (``result``: its :class:`~dac_ros.pipeline.PairResult`;
        occluded: its features not visible in the other frame, OCCLUDED or OUT_OF_VIEW).
        """
        self.pairs += 1
        self.matches += len(result.matches)
        self.occluded += int(result.not_visible1.sum() + result.not_visible2.sum())

    def merge(self, frames: int, resets: int, skipped: dict) -> None:
        """Add another part's frame, reset and skipped-record counts."""
        self.frames += frames
        self.resets += resets
        for category, (count, example) in skipped.items():
            self.skipped.setdefault(category, [0, example])[0] += count

    def skip(self, reason: str) -> None:
        """Count a skipped record under its reason's category (numbers masked)."""
        entry = self.skipped.setdefault(skip_category(reason), [0, reason])
        entry[0] += 1

    @property
    def skipped_records(self) -> int:
        """Records skipped, over every category."""
        return sum(count for count, _ in self.skipped.values())

    def text(self) -> str:
        """The run's summary for the terminal and ``PARTIAL.txt``."""
        skipped = (
            "; ".join(
                f"{count} x {example}" + (" (and similar)" if count > 1 else "")
                for count, example in self.skipped.values()
            )
            or "none"
        )
        rate = self.frames / self.seconds if self.seconds else 0.0
        state = f"PARTIAL ({self.stopped_by})" if self.partial else "complete"
        cameras = "no camera_info"
        if self.camera_info_topic is not None:
            cameras = f"camera_info: {self.camera_infos} from {self.camera_info_topic}" + (
                f" ({self.camera_infos_refused} refused)" if self.camera_infos_refused else ""
            )
        if self.imu_topic is not None:
            cameras += (
                f"; imu: {self.imu_samples} samples from {self.imu_topic}"
                + (f" ({self.imu_refused} refused)" if self.imu_refused else "")
                + f", gyro for {self.gyro_used} pairs, {self.gyro_fallbacks} without"
                + (f" (first: {self.gyro_fallback_reason})" if self.gyro_fallbacks else "")
            )
        return (
            f"{self.frames} frames, {self.pairs} pairs, {self.matches} matches, "
            f"{self.occluded} occluded features, {self.resets} resets; "
            f"{self.skipped_records} skipped records: {skipped}; {cameras}; "
            f"{self.seconds:.1f} s ({rate:.1f} frames/s); output {state}: {self.output}"
        )


#: Seconds between progress lines when stderr is not a terminal (a log, a pipe, systemd).
PROGRESS_PERIOD = 3.0


class Progress:
    """Progress of a long run on stderr: a bar redrawn in place on a terminal, else one line
    every :data:`PROGRESS_PERIOD` s (so a log gets a bounded number of lines) and a last line
    with the rate and what was made.
    """

    def __init__(self, program: str, what: str, total: int | None, stream=None):
        self.program, self.what, self.total = program, what, total
        self.stream = sys.stderr if stream is None else stream
        self.started = self._last = time.monotonic()
        self.tty = self.stream.isatty()

    def update(self, done: int) -> None:
        """Show ``done`` of the total (rewritten in place on a terminal, else a line every
        PROGRESS_PERIOD s).
        """
        now = time.monotonic()
        if self.total == 0 or (not self.tty and now - self._last < PROGRESS_PERIOD):
            return
        self._last = now
        elapsed = now - self.started
        rate = done / elapsed if elapsed > 0 else 0.0
        start, end = ("\r", " ") if self.tty else ("", "\n")
        if self.total is None:  # no end known (a loop)
            self.stream.write(f"{start}{self.program}: {done} {self.what}, {rate:.1f}/s{end}")
            self.stream.flush()
            return
        eta = (self.total - done) / rate if rate > 0 else 0.0
        if self.tty:
            filled = int(30 * done / self.total)
            self.stream.write(
                f"\r[{'#' * filled}{'.' * (30 - filled)}] {done}/{self.total} "
                f"{self.what} {rate:.1f}/s ETA {eta:.0f} s "
            )
        else:
            self.stream.write(
                f"{self.program}: {done}/{self.total} {self.what}, {rate:.1f}/s, ETA {eta:.0f} s\n"
            )
        self.stream.flush()

    def end(self, done: int | None = None, result: str = "") -> None:
        """End the progress: a newline on a terminal; in a log, with ``done`` given, the last
        line: "``done what`` in ``s`` (``rate``/s); ``result``".
        """
        if self.tty:
            self.stream.write("\n")
        elif done is not None:
            elapsed = time.monotonic() - self.started
            rate = f" ({done / elapsed:.1f} {self.what}/s)" if elapsed > 0 and done else ""
            tail = f"; {result}" if result else ""
            self.stream.write(
                f"{self.program}: {done} {self.what} in {elapsed:.1f} s{rate}{tail}\n"
            )
        self.stream.flush()
