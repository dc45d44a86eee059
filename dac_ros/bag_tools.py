"""Offline bag processing (``dac_bag``) and replay (``dac_play``), built on ``rosbags``.

``process_bag`` reads ``sensor_msgs/Image`` or ``CompressedImage`` records of one topic in
timestamp order, runs the node's pipeline on every consecutive pair (no frame is dropped) and
writes a rosbag2 (sqlite3 or MCAP) with ``/correspondences``, ``/occlusion_maps`` and
optionally ``/dac_node/debug_image``, each record stamped with its source image's log time.
The message definitions are registered in the output, so rosbags, ``ros2 bag`` and Foxglove
can decode it. Nothing is lost: the input is only read; the output is written to
``OUT.partial/<name of OUT>`` and moved to ``OUT`` when complete; an interrupted run closes
the bag properly and leaves it inside ``OUT.partial/`` (it opens; the folder name and a
``PARTIAL.txt`` say it is incomplete); undecodable records are skipped, counted and reported.
"""

from __future__ import annotations

import bisect
import os
import re
import shutil
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

from .mcap_recovery import needs_recovery, pairs_held

IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
OUTPUT_TOPICS = {
    "correspondences": ("/correspondences", "dac_ros/msg/Correspondences"),
    "occlusion_maps": ("/occlusion_maps", "dac_ros/msg/OcclusionMaps"),
    "debug_image": ("/dac_node/debug_image", "sensor_msgs/msg/Image"),
    "image_markers": ("/dac_node/image_markers", "visualization_msgs/msg/ImageMarker"),
}


class BagError(Exception):
    """A user-facing problem with the bag or the arguments (exit code 2)."""


#: Set by the command lines' signal handlers (:func:`request_stop`): the run stops at the next
#: record, and DAC within milliseconds, even where the exception the handler raises was
#: swallowed (Python drops an exception raised while a finaliser runs, for one).
STOP = threading.Event()
_stop_reason = ["interrupted"]


def request_stop(reason: str = "SIGINT") -> None:
    """Ask the running :func:`process_bag` or batch to stop (signal-handler safe): the next
    check raises KeyboardInterrupt for "SIGINT", else :class:`Interrupted` (``reason``)."""
    _stop_reason[0] = reason
    STOP.set()


def _check_stop() -> None:
    if STOP.is_set():
        if _stop_reason[0] == "SIGINT":
            raise KeyboardInterrupt
        raise Interrupted(_stop_reason[0])


class Interrupted(BaseException):
    """Raised by a SIGTERM handler (``dac_bag`` installs one): stop like Ctrl-C does. A
    BaseException, as KeyboardInterrupt is, so that no ``except Exception`` (a record that
    does not decode, a bag that does not open) takes it for an error of the input."""


def _skip_category(reason: str) -> str:
    """The reason with its numbers replaced, so 55 frames with different sizes are one line."""
    return re.sub(r"\d+(\.\d+)?", "N", reason)


@dataclass
class BagSummary:
    """What a :func:`process_bag` run did. ``occluded`` counts the occluded features of both
    frames of every pair (as the node's statistics do); ``skipped`` maps a reason category
    to ``[count, first example]``; ``stopped_by`` says why a partial run ended."""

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
        """Count one written pair (``result``: its :class:`~dac_ros.dac.DacResult`)."""
        self.pairs += 1
        self.matches += len(result.matches)
        self.occluded += int(result.occluded1.sum() + result.occluded2.sum())

    def merge(self, frames: int, resets: int, skipped: dict) -> None:
        """Add another part's frame, reset and skipped-record counts."""
        self.frames += frames
        self.resets += resets
        for category, (count, example) in skipped.items():
            self.skipped.setdefault(category, [0, example])[0] += count

    def skip(self, reason: str) -> None:
        entry = self.skipped.setdefault(_skip_category(reason), [0, reason])
        entry[0] += 1

    @property
    def skipped_records(self) -> int:
        return sum(count for count, _ in self.skipped.values())

    def text(self) -> str:
        skipped = "; ".join(f"{count} x {example}" + (" (and similar)" if count > 1 else "")
                            for count, example in self.skipped.values()) or "none"
        rate = self.frames / self.seconds if self.seconds else 0.0
        state = f"PARTIAL ({self.stopped_by})" if self.partial else "complete"
        cameras = "no camera_info"
        if self.camera_info_topic is not None:
            cameras = f"camera_info: {self.camera_infos} from {self.camera_info_topic}" + (
                f" ({self.camera_infos_refused} refused)" if self.camera_infos_refused else "")
        if self.imu_topic is not None:
            cameras += (f"; imu: {self.imu_samples} samples from {self.imu_topic}"
                        + (f" ({self.imu_refused} refused)" if self.imu_refused else "")
                        + f", gyro for {self.gyro_used} pairs, {self.gyro_fallbacks} without"
                        + (f" (first: {self.gyro_fallback_reason})" if self.gyro_fallbacks
                           else ""))
        return (f"{self.frames} frames, {self.pairs} pairs, {self.matches} matches, "
                f"{self.occluded} occluded features, {self.resets} resets; "
                f"{self.skipped_records} skipped records: {skipped}; {cameras}; "
                f"{self.seconds:.1f} s ({rate:.1f} frames/s); output {state}: {self.output}")


def camera_info_topic_for(reader, image_topic: str, requested: str | None) -> str | None:
    """The camera_info topic to read: ``requested`` ("" for none), or by default the one
    beside the image topic if the bag has it. Raises BagError if a requested topic is not a
    ``sensor_msgs/CameraInfo`` topic of the bag."""
    infos = sorted({c.topic for c in reader.connections
                    if c.msgtype == "sensor_msgs/msg/CameraInfo"})
    if requested is None:
        beside = camera_info_topic_beside(image_topic)
        return beside if beside in infos else None
    if requested == "":
        return None
    if requested not in infos:
        raise BagError(f"camera_info topic {requested!r} is not in the bag; CameraInfo topics: "
                       f"{', '.join(infos) or 'none'}")
    return requested


def camera_info_topic_beside(image_topic: str) -> str:
    """The ``sensor_msgs/CameraInfo`` topic image_transport pairs with an image topic (the
    node's rule): ``/cam/image_raw`` and ``/cam/image_raw/compressed`` -> ``/cam/camera_info``."""
    base = image_topic.removesuffix("/compressed")
    return base.rsplit("/", 1)[0] + "/camera_info"


class BagCameras:
    """The valid camera models of a bag's camera_info topic, by stamp: a frame gets the one
    of its own stamp, else the last one before it, else the first (fixed intrinsics, as the
    node assumes). ``refused``: camera_info records that failed validation."""

    def __init__(self, reader, topic: str | None):
        from .camera import CameraModel

        self.topic = topic
        self.stamps: list[int] = []
        self.models: list = []
        self.refused = 0
        connections = [c for c in reader.connections if topic is not None and c.topic == topic
                       and c.msgtype == "sensor_msgs/msg/CameraInfo"]
        if not connections:
            return
        found = []
        for connection, _, rawdata in reader.messages(connections=connections):
            try:
                msg = reader.deserialize(rawdata, connection.msgtype)
                model = CameraModel.from_camera_info(msg)
            except Exception:  # a record that does not decode, or an invalid calibration
                self.refused += 1
                continue
            found.append((msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec, model))
        found.sort(key=lambda item: item[0])
        self.stamps = [stamp for stamp, _ in found]
        self.models = [model for _, model in found]

    def __len__(self) -> int:
        return len(self.models)

    def for_stamp(self, stamp_ns: int):
        """The camera model of an image stamped ``stamp_ns`` (ns), or None if there is none."""
        if not self.models:
            return None
        index = bisect.bisect_right(self.stamps, stamp_ns) - 1
        return self.models[max(index, 0)]


def check_imu_topic(reader, topic: str) -> None:
    """BagError when the bag has no ``sensor_msgs/Imu`` topic ``topic`` (naming those it has)."""
    if not any(c.topic == topic and c.msgtype == "sensor_msgs/msg/Imu"
               for c in reader.connections):
        found = sorted({c.topic for c in reader.connections
                        if c.msgtype == "sensor_msgs/msg/Imu"})
        raise BagError(f"no sensor_msgs/Imu topic {topic} in the bag (Imu topics: "
                       f"{', '.join(found) or 'none'})")


class BagGyro:
    """The gyro samples of a bag's ``sensor_msgs/Imu`` topic, all read first and put in stamp
    order (a bag records in arrival order), in a :class:`~dac_ros.gyro.GyroBuffer`. Samples
    that do not decode, are not finite or repeat a stamp are ``refused``.

    Raises
    ------
    BagError
        The bag has no ``sensor_msgs/Imu`` topic of that name.
    """

    def __init__(self, reader, topic: str, config=None):
        from .gyro import GyroBuffer

        self.topic = topic
        self.buffer = GyroBuffer(config, keep=float("inf"))
        self.refused = 0
        check_imu_topic(reader, topic)
        connections = [c for c in reader.connections if c.topic == topic
                       and c.msgtype == "sensor_msgs/msg/Imu"]
        samples = []
        for connection, _, rawdata in reader.messages(connections=connections):
            try:
                msg = reader.deserialize(rawdata, connection.msgtype)
                rate = msg.angular_velocity
                samples.append((msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec,
                                (rate.x, rate.y, rate.z)))
            except Exception:
                self.refused += 1
        samples.sort(key=lambda sample: sample[0])
        for stamp, rate in samples:
            self.refused += self.buffer.add(stamp, rate) is not None

    def __len__(self) -> int:
        return len(self.buffer)


def gyro_config_from(settings: dict | None):
    """The :class:`~dac_ros.gyro.GyroConfig` of the ``imu.*`` settings (the node's names, e.g.
    :func:`~dac_ros.config.imu_settings_from_file`), the defaults for those not given;
    BagError when they are invalid."""
    from .config import SETTINGS_BY_NAME
    from .gyro import GyroConfig

    def value(name):
        return (settings or {}).get(name, SETTINGS_BY_NAME[name].default)

    try:
        return GyroConfig(time_offset=float(value("imu.time_offset")),
                          max_gap=float(value("imu.max_gap")),
                          camera_from_imu=tuple(float(value(f"imu.camera_from_imu.{axis}"))
                                                for axis in "xyzw"))
    except (TypeError, ValueError) as error:
        raise BagError(f"imu: {error}") from None


def typestore_with_dac_messages():
    """The ROS 2 Kilted typestore plus this package's message definitions (read from msg/)."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_KILTED)
    types = {}
    for name in ("Correspondences", "OcclusionMaps"):
        types.update(get_types_from_msg(message_definition(name), f"dac_ros/msg/{name}"))
    store.register(types)
    return store


def message_definition(name: str) -> str:
    """Text of ``msg/<name>.msg``: from the installed share/ (pip or colcon), else the source."""
    candidates = [Path(sys.prefix) / "share" / "dac_ros" / "msg" / f"{name}.msg",
                  Path(__file__).resolve().parents[1] / "msg" / f"{name}.msg"]
    try:
        from ament_index_python.packages import get_package_share_directory

        candidates.insert(0, Path(get_package_share_directory("dac_ros")) / "msg" / f"{name}.msg")
    except Exception:  # ament index absent or package not registered there
        pass
    for path in candidates:
        if path.is_file():
            return path.read_text()
    raise BagError(f"cannot find the definition of dac_ros/msg/{name}")


def open_image_topic(reader, topic: str):
    """The connections of an image topic.

    Parameters
    ----------
    reader : rosbags.highlevel.AnyReader
        Opened.
    topic : str

    Returns
    -------
    list of rosbags connections
        Those of ``topic``.

    Raises
    ------
    BagError
        ``topic`` is absent or not an image type; the message lists the bag's image topics.
    """
    images = sorted({c.topic for c in reader.connections if c.msgtype in IMAGE_TYPES})
    connections = [c for c in reader.connections if c.topic == topic]
    if not connections:
        raise BagError(f"topic {topic!r} is not in the bag; image topics: "
                       f"{', '.join(images) or 'none'}")
    types = {c.msgtype for c in connections}
    if not types <= set(IMAGE_TYPES):
        raise BagError(f"topic {topic!r} has type {', '.join(sorted(types))}, expected "
                       f"sensor_msgs/msg/Image or CompressedImage; image topics: "
                       f"{', '.join(images) or 'none'}")
    return connections


#: Seconds between progress lines when stderr is not a terminal (a log, a pipe, systemd).
PROGRESS_PERIOD = 10.0


class _Progress:
    """Progress of a long run on stderr: a bar redrawn in place on a terminal, else one line
    every :data:`PROGRESS_PERIOD` s (so a log gets a bounded number of lines)."""

    def __init__(self, program: str, what: str, total: int | None, stream=None):
        self.program, self.what, self.total = program, what, total
        self.stream = sys.stderr if stream is None else stream
        self.started = self._last = time.monotonic()
        self.tty = self.stream.isatty()

    def update(self, done: int) -> None:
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
            self.stream.write(f"\r[{'#' * filled}{'.' * (30 - filled)}] {done}/{self.total} "
                              f"{self.what} {rate:.1f}/s ETA {eta:.0f} s ")
        else:
            self.stream.write(f"{self.program}: {done}/{self.total} {self.what}, "
                              f"{rate:.1f}/s, ETA {eta:.0f} s\n")
        self.stream.flush()

    def end(self) -> None:
        if self.tty:
            self.stream.write("\n")


def open_reader(input_bag: Path, store):
    """An opened AnyReader, or BagError naming what is wrong with ``input_bag``."""
    from rosbags.highlevel import AnyReader

    if not input_bag.exists():
        raise BagError(f"input bag {input_bag} does not exist")
    try:
        reader = AnyReader([input_bag], default_typestore=store)
        reader.open()
    except Exception as error:  # rosbags raises several types for "not a bag"
        raise BagError(f"cannot open {input_bag} as a bag: {error}") from None
    return reader


class OutputLock:
    """An exclusive lock on an output path, so that two runs never write one output.

    ``flock`` on the file ``lock_path`` (created, with the holder's pid in it): the kernel
    releases it when the holder ends however it ends, so a lock left by a killed run is
    taken over at once. The file is removed on :meth:`release`; a run that opened it just
    before checks that the file it locked is still the one at ``lock_path``.

    Raises
    ------
    BagError
        Another process holds the lock (its pid is named), or the file cannot be created.
    """

    def __init__(self, lock_path: Path, what: str):
        import fcntl

        self.path = Path(lock_path)
        while True:
            try:
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            except OSError as error:
                raise BagError(f"cannot create the lock file {self.path}: "
                               f"{error.strerror or error}") from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                holder = os.read(fd, 32).decode(errors="replace").strip() or "?"
                os.close(fd)
                raise BagError(f"another dac_bag (pid {holder}) is writing {what}; wait for "
                               f"it to end (lock: {self.path})") from None
            try:
                same = os.fstat(fd).st_ino == os.stat(self.path).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)  # the holder removed it between our open and our lock: again
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        self._fd = fd

    def release(self) -> None:
        if self._fd is None:
            return
        try:
            self.path.unlink()
        except OSError:
            pass
        os.close(self._fd)
        self._fd = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.release()
        return False


def check_output_location(input_bag: Path, output_bag: Path, partial_dir: Path,
                           force: bool) -> None:
    """Refuse outputs that would overwrite or sit inside the input, or the other way round,
    and outputs that are symbolic links (replacing a link's target, or the link, would
    surprise one user or another)."""
    source = input_bag.resolve()
    for path in (output_bag, partial_dir):
        if path.is_symlink():
            raise BagError(f"output {path} is a symbolic link (to {os.readlink(path)}); give "
                           "the path it points to, or another output")
        target = path.resolve()
        if target == source or source in target.parents or target in source.parents:
            raise BagError(f"output {path} overlaps the input bag {input_bag}: the input is "
                           "only read, never replaced or written into; choose another --out")
    if output_bag.exists() and not force:
        raise BagError(f"output {output_bag} exists; use --force to replace it")
    if partial_dir.exists() and not force:
        raise BagError(f"{partial_dir} holds the output of an interrupted run; look at it or "
                       "remove it, or use --force to replace it")


def _recover_interrupted_output(bag: Path) -> None:
    """An interrupted run's MCAP output that cannot be opened (cut short) is made readable
    (:func:`~dac_ros.mcap_recovery.recover_bag`); the refusal that follows says so."""
    from .mcap_recovery import RecoveryError, recover_bag

    if not needs_recovery(bag):
        return
    try:
        line = recover_bag(bag).line()
    except RecoveryError as error:
        line = f"its MCAP file was cut short and cannot be recovered: {error}"
    note = bag.parent / "PARTIAL.txt"
    before = note.read_text().strip() + "\n" if note.exists() else ""
    mark_partial(bag.parent, f"{before}The next run found the MCAP file cut short: {line}")
    raise BagError(f"{bag.parent} holds the output of an interrupted run, now readable: "
                   f"{line}. Look at it or remove it, or use --force to replace it")


def process_bag(input_bag, topic: str, output_bag, *, settings: dict | None = None,
                storage: str = "sqlite3", debug_image: bool = False,
                image_markers: bool = False, force: bool = False, progress: bool = True,
                on_pair=None, threads: int = 1, camera_info_topic: str | None = None,
                imu_topic: str | None = None, gyro_config=None) -> BagSummary:
    """Run the pipeline over every consecutive pair of ``topic`` in ``input_bag``.

    Parameters
    ----------
    input_bag : str or Path
        A rosbag2 (sqlite3 or MCAP) or ROS 1 bag; only read.
    topic : str
        Its ``sensor_msgs/Image`` or ``CompressedImage`` topic.
    output_bag : str or Path
        The rosbag2 folder to write (through ``<output_bag>.partial/``).
    settings : dict, optional
        Flat pipeline settings (:data:`dac_ros.config.SETTINGS`).
    storage : {"sqlite3", "mcap"}
    debug_image : bool
        Also write the overlays on ``/dac_node/debug_image``.
    image_markers : bool
        Also write ``visualization_msgs/ImageMarker`` records on ``/dac_node/image_markers``
        (stamped like their images: open the input and output bags together in Foxglove).
    force : bool
        Replace an existing output or an interrupted run's ``.partial`` folder.
    progress : bool
        Progress on stderr: a bar on a terminal, else a line every
        :data:`PROGRESS_PERIOD` s.
    on_pair : callable, optional
        ``on_pair(result, correspondences, maps)`` after each pair (tests use it).
    camera_info_topic : str, optional
        Its ``sensor_msgs/CameraInfo`` records give the Correspondences their camera model
        and undistorted normalised coordinates, as in the node (a frame takes the record of
        its stamp, else the last before it). Default: the topic beside ``topic``
        (:func:`camera_info_topic_beside`), if the bag has it; "" for none.
    imu_topic : str, optional
        A ``sensor_msgs/Imu`` topic: each pair's rotation is integrated from its gyro
        (:class:`BagGyro`) and becomes the pair's prior, as in the node (needs camera_info);
        pairs without it are counted.
    gyro_config : GyroConfig, optional
        The IMU's time offset, rotation to the camera and longest gap
        (:func:`gyro_config_from` the ``imu.*`` settings of a parameter file).
    threads : int
        1: decode, detect and match each record in turn; 2: detect the next record in a
        worker process meanwhile (the same output; on the 2-vCPU benchmark machine it is
        slower, see README); 0: the cores available, at most 2
        (:func:`~dac_ros.pipeline.pipeline_threads`).

    Returns
    -------
    BagSummary
        Counts, skipped records by reason, and where the output is; ``partial`` when Ctrl-C,
        SIGTERM (as :class:`Interrupted`), a failing write (disk full) or an unexpected
        error ended the run early: the bag written so far is closed and marked.

    Raises
    ------
    BagError
        A missing or unreadable bag, an unknown topic, a wrong type, an output that overlaps
        the input, an existing output without ``force``, an output location that cannot be
        written; nothing is written then.
    """
    from .config import pipeline_config
    from .pipeline import pipeline_threads, warm_up

    STOP.clear()  # a stop asked of an earlier run in this process is not this one's
    input_bag, output_bag = Path(input_bag), Path(output_bag)
    partial_dir = output_bag.with_name(output_bag.name + ".partial")
    if storage not in ("sqlite3", "mcap"):
        raise BagError(f"storage must be sqlite3 or mcap, got {storage!r}")
    try:
        config = pipeline_config(settings)
    except ValueError as error:
        raise BagError(str(error)) from None
    store = typestore_with_dac_messages()
    reader = open_reader(input_bag, store)
    lock = None
    try:
        connections = open_image_topic(reader, topic)
        camera_topic = camera_info_topic_for(reader, topic, camera_info_topic)
        if imu_topic is not None:
            check_imu_topic(reader, imu_topic)
        try:
            output_bag.parent.mkdir(parents=True, exist_ok=True)
        except OSError as error:
            raise BagError(f"cannot create the output folder {output_bag.parent}: "
                           f"{error.strerror or error}") from None
        lock = OutputLock(output_bag.with_name(output_bag.name + ".lock"), str(output_bag))
        if not force:
            _recover_interrupted_output(partial_dir / output_bag.name)
        check_output_location(input_bag, output_bag, partial_dir, force)
        # The kernels compiled (or loaded) before any output exists: a Ctrl-C inside a numba
        # compilation lands in a ctypes callback, which prints a traceback and swallows it.
        warm_up(config)
        try:
            if partial_dir.exists():
                shutil.rmtree(partial_dir)
            partial_dir.mkdir(parents=True)
        except OSError as error:
            raise BagError(f"cannot create the output folder {partial_dir}: "
                           f"{error.strerror or error}") from None
        extras = {"debug_image": debug_image, "image_markers": image_markers,
                  "camera_info_topic": camera_topic or "",  # resolved: "" = none
                  "imu_topic": imu_topic, "gyro_config": gyro_config}
        summary = _convert(reader, connections, partial_dir / output_bag.name, store, config,
                           storage=storage, extras=extras, progress=progress, on_pair=on_pair,
                           threads=pipeline_threads(threads))
        if summary.partial:
            summary.output = partial_dir / output_bag.name
            held = f"the {summary.pairs} pairs processed until then"
            if storage == "mcap" and needs_recovery(summary.output):
                held = (f"{pairs_held(summary.output)} whole pairs of the {summary.pairs} "
                        "processed, in an MCAP file cut short")
            mark_partial(partial_dir, f"Stopped ({summary.stopped_by}) after {summary.frames} "
                         f"input frames; the bag {output_bag.name}/ holds {held}.")
            return summary
        move_into_place(partial_dir, output_bag)
        summary.output = output_bag
        return summary
    finally:
        reader.close()
        if lock is not None:
            lock.release()


def mark_partial(partial_dir: Path, text: str) -> None:
    """Say in ``partial_dir/PARTIAL.txt`` why the bag beside it is unfinished."""
    try:
        (partial_dir / "PARTIAL.txt").write_text(text + "\n")
    except OSError:  # the disk that failed the bag may fail this too; the name says it
        pass


def move_into_place(partial_dir: Path, output_bag: Path) -> None:
    """Replace ``output_bag`` by the finished ``partial_dir/<name>`` and remove the folder."""
    if output_bag.exists():
        shutil.rmtree(output_bag) if output_bag.is_dir() else output_bag.unlink()
    (partial_dir / output_bag.name).rename(output_bag)
    partial_dir.rmdir()


def pair_records(reader, connections, frames, summary: BagSummary, extras: dict, *,
                 start: int = 0, stop: int | None = None, keep_from: int = 0, threads: int = 1):
    """The output records of the pairs of an image topic, in order.

    Reads the topic's records ``start`` to ``stop`` (indices among its records), matches them
    with ``frames`` (a :class:`~dac_ros.ros_messages.MessageMatcher`; each frame's sequence
    number is its record index) and yields ``(timestamp, [(output key, serialized message),
    ...], pair)`` for each pair whose current frame has index ``keep_from`` or later. Records
    from ``keep_from`` on are counted into ``summary`` (frames, skipped records, resets); the
    ones before only bring the matcher to the state it has there in a run from the start
    (see :mod:`dac_ros.batch`): they are decoded and replayed without detection, except the
    last, whose features the first kept pair needs. With ``threads`` >= 2 each record is
    decoded and detected on a second thread while the pair before is matched
    (:func:`_detected_ahead`); the records are the same.
    """
    types = frames.types
    cameras = BagCameras(reader, camera_info_topic_for(reader, connections[0].topic,
                                                       extras.get("camera_info_topic")))
    summary.camera_info_topic, summary.camera_infos = cameras.topic, len(cameras)
    summary.camera_infos_refused = cameras.refused
    gyro = None
    if extras.get("imu_topic"):
        gyro = BagGyro(reader, extras["imu_topic"], extras.get("gyro_config"))
        summary.imu_topic, summary.imu_samples = gyro.topic, len(gyro)
        summary.imu_refused = gyro.refused
    messages = _deserialized(reader, connections, start, stop)
    for index, timestamp, msg, gray, detection in _detected_ahead(messages, frames, keep_from,
                                                                  threads):
        _check_stop()
        counted = index >= keep_from
        summary.frames += counted
        if isinstance(msg, Exception):
            if counted:
                summary.skip(f"undecodable record ({type(msg).__name__})")
            continue
        had_previous = frames.matcher.has_previous
        try:
            stamp = msg.header.stamp
            stamp_ns = stamp.sec * 10**9 + stamp.nanosec
            camera = cameras.for_stamp(stamp_ns)
            rotation = _gyro_rotation(gyro, frames.matcher.previous_stamp_ns, stamp_ns, camera,
                                      summary if counted else BagSummary())
            pair = frames.process(msg, sequence=index, describe=index >= keep_from - 1,
                                  cancel=STOP.is_set, gray=gray, detection=detection,
                                  camera=camera, rotation=rotation)
        except ValueError as error:
            if counted:
                summary.skip(f"bad image ({error})")
            continue
        _check_stop()  # a pair DAC left unfinished ("cancelled") is not written
        if pair is None:
            summary.resets += int(had_previous and counted)
            continue
        if not counted:
            continue
        records = [("correspondences", types.serialize(pair.correspondences)),
                   ("occlusion_maps", types.serialize(pair.occlusion_maps))]
        if extras.get("debug_image"):
            records.append(("debug_image", types.serialize(frames.overlay(pair))))
        if extras.get("image_markers"):
            records += [("image_markers", types.serialize(marker))
                        for marker in frames.markers(pair)]
        yield timestamp, records, pair


def _gyro_rotation(gyro: BagGyro | None, previous_ns: int | None, stamp_ns: int, camera,
                   summary: BagSummary):
    """The camera's rotation since the previous frame from the bag's gyro, or None (counted
    in ``summary`` with the first reason): no previous frame, no camera_info, no whole IMU
    record of the interval."""
    if gyro is None or previous_ns is None:
        return None
    if camera is None:
        why = "no camera_info, so the IMU is not used (its rotation needs the intrinsics)"
    else:
        estimate, why = gyro.buffer.rotation_between(previous_ns, stamp_ns)
        if estimate is not None:
            summary.gyro_used += 1
            return estimate.rotation
    summary.gyro_fallbacks += 1
    summary.gyro_fallback_reason = summary.gyro_fallback_reason or why
    return None


def _deserialized(reader, connections, start: int, stop: int | None):
    """``(index, timestamp, message or the exception deserializing raised)`` of the records
    ``start`` to ``stop`` of the topic."""
    for index, (connection, timestamp, rawdata) in enumerate(
            reader.messages(connections=connections)):
        if index < start:
            continue
        if stop is not None and index >= stop:
            break
        try:
            yield index, timestamp, reader.deserialize(rawdata, connection.msgtype)
        except Exception as error:
            yield index, timestamp, error


def _detected_ahead(messages, frames, keep_from: int, threads: int):
    """``messages`` with each one's decoded frame and detection
    (:meth:`~dac_ros.pipeline.FrameMatcher.detect_ahead`), made in a worker process (a thread
    here waits for it) while the caller processes the message before (``threads`` >= 2);
    with one thread, or where decoding fails (processing decodes again and reports it) or no
    detection is needed (a replayed record), ``(None, None)``."""
    if threads < 2:
        for index, timestamp, msg in messages:
            yield index, timestamp, msg, None, None
        return

    from .detection_worker import DetectionWorker

    def prepare(index, msg, after):
        if isinstance(msg, Exception) or index < keep_from - 1:
            return None, None
        try:
            gray = frames.decode(msg)
            return gray, frames.matcher.detect_ahead(gray, after=after, worker=worker)
        except Exception:  # processing does it again, and reports what fails
            return None, None

    worker = DetectionWorker()
    try:
        with ThreadPoolExecutor(1, thread_name_prefix="dac_detection") as pool:
            current = next(messages, None)
            future = pool.submit(prepare, current[0], current[2], None) if current else None
            while current is not None:
                gray, detection = future.result()
                following = next(messages, None)
                if following is not None:  # detected while the caller processes current
                    future = pool.submit(prepare, following[0], following[2], detection)
                yield (*current, gray, detection)
                current = following
    finally:
        worker.close()


#: Seconds between rewrites of an output bag's ``metadata.yaml`` while it is written.
METADATA_PERIOD = 0.5


class OutputBag:
    """A rosbag2 written pair by pair that stays openable and exact however the run ends.

    After each pair (:meth:`write_pair`) the sqlite3 storage commits (with
    ``synchronous=OFF``, as rosbag2's own sqlite3 default: no fsync, so it survives the
    process dying, not a power cut), and every :data:`METADATA_PERIOD` s ``metadata.yaml``
    is rewritten with the counts so far (a temporary file, then a rename; each rewrite costs
    about 7 ms), so a run killed by SIGKILL leaves a bag that opens with every pair written
    until then (its metadata may not count the last half second of them). A pair whose write
    fails (a full disk) is rolled back whole, records and counts, and the metadata rewritten,
    so the bag and its metadata agree. The MCAP
    storage streams chunks and has neither: a killed or cut MCAP run leaves a file without its
    summary section, which :mod:`dac_ros.mcap_recovery` rewrites from its whole records
    (``dac_bag --recover``, or the next run of the same command).

    Parameters
    ----------
    path : Path
        The bag folder to create.
    store : rosbags typestore
        With this package's messages (:func:`typestore_with_dac_messages`).
    storage : {"sqlite3", "mcap"}
    extras : dict
        Which optional outputs of :data:`OUTPUT_TOPICS` to add (``debug_image``,
        ``image_markers``); the correspondences and occlusion maps are always there.

    Raises
    ------
    BagError
        The bag cannot be created.
    """

    def __init__(self, path: Path, store, storage: str, extras: dict):
        from rosbags.rosbag2 import StoragePlugin, Writer

        plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        self.path = Path(path)
        self.writer = Writer(self.path, version=9, storage_plugin=plugin)
        try:
            self.writer.open()
            self.connections = {
                key: self.writer.add_connection(name, msgtype, typestore=store)
                for key, (name, msgtype) in OUTPUT_TOPICS.items() if extras.get(key, True)}
            self._metadata_written = 0.0
            self._database = sqlite_connection(self.writer) if storage == "sqlite3" else None
            if self._database is not None:
                self._database.commit()  # the schema; a pragma cannot change in a transaction
                self._database.execute("PRAGMA synchronous=OFF")
                self._write_metadata()
        except Exception as error:
            raise BagError(f"cannot write the output bag {path}: {error}") from None

    def write_pair(self, timestamp: int, records) -> None:
        """Write one pair's ``[(output key, serialized message), ...]`` at ``timestamp`` (ns).

        Raises
        ------
        BagError
            The write failed (a full disk, say); the pair is not in the bag, the bag still
            holds every earlier pair and can be closed.
        """
        writer = self.writer
        before = dict(writer.counts), writer.min_timestamp, writer.max_timestamp
        try:
            for key, data in records:
                writer.write(self.connections[key], timestamp, data)
            if self._database is not None:
                self._database.commit()
        except Exception as error:
            if self._database is not None:
                try:
                    self._database.rollback()
                except Exception:  # a connection the failure broke has nothing to keep
                    pass
            writer.counts, writer.min_timestamp, writer.max_timestamp = before
            if self._database is not None:
                self._write_metadata()
            raise BagError(f"write failed: {error}") from None
        if (self._database is not None
                and time.monotonic() - self._metadata_written >= METADATA_PERIOD):
            self._write_metadata()

    def _write_metadata(self) -> None:
        """``metadata.yaml`` for what is committed: rosbags' own ``close`` run on a copy of
        the writer whose storage does nothing, so the file is exactly what close writes."""
        import copy

        self._metadata_written = time.monotonic()
        snapshot = copy.copy(self.writer)
        snapshot.storage = _NoStorage(self.writer.storage.path)
        try:
            snapshot.close()
        except OSError:  # a full disk: the previous metadata.yaml stays, a pair behind
            pass

    def close(self) -> None:
        """Close the bag (its final metadata). Raises BagError if that fails; the metadata
        of the last written pair then stays."""
        try:
            self.writer.close()
        except Exception as error:
            advice = ""
            if self._database is None:  # MCAP: the summary section is missing
                advice = (f"; its MCAP file has no summary: dac_bag --recover {self.path} "
                          "makes it readable (a re-run of the same command does too)")
            raise BagError(f"closing the bag failed: {error}{advice}") from None


#: The rosbags releases whose sqlite3 writer keeps its connection as ``writer.storage.conn``
#: (not a public API; :func:`sqlite_connection` refuses to go on without it).
ROSBAGS_CHECKED = "0.10, 0.11"


def sqlite_connection(writer):
    """The ``sqlite3.Connection`` of an open rosbags sqlite3 ``Writer``, which
    :class:`OutputBag` commits after each pair. rosbags has no public API for it; if the
    attribute moves, this raises BagError instead of silently writing without commits."""
    import sqlite3

    connection = getattr(writer.storage, "conn", None)
    if not isinstance(connection, sqlite3.Connection):
        from importlib.metadata import version

        raise BagError(f"rosbags {version('rosbags')} no longer keeps its sqlite3 connection "
                       f"as writer.storage.conn (checked with rosbags {ROSBAGS_CHECKED}), so "
                       "pairs cannot be committed one by one: use --storage mcap, or rosbags "
                       "< 0.12")
    return connection


class _NoStorage:
    """Stands in for a rosbags storage in :meth:`OutputBag._write_metadata`."""

    def __init__(self, path: Path):
        self.path = path

    def close(self, version: int, metadata: str) -> None:
        pass


def _convert(reader, connections, path: Path, store, config, *, storage, extras, progress,
             on_pair, threads) -> BagSummary:
    """Read, match and write. Ctrl-C, :class:`Interrupted` or a failing write stop the loop,
    the bag is closed (so it opens) and the summary is marked partial."""
    from .ros_messages import MessageMatcher, typestore_types

    summary = BagSummary()
    types = typestore_types(store)  # rosbags' own classes: no rclpy needed to process a bag
    frames = MessageMatcher(config, types)
    started = time.monotonic()
    bar = _Progress("dac_bag", "frames", sum(c.msgcount for c in connections)) if progress else None
    try:
        bag = OutputBag(path, store, storage, extras)
    except (KeyboardInterrupt, Interrupted) as stop:  # while the bag was being created
        summary.partial = True
        summary.stopped_by = "interrupted" if isinstance(stop, KeyboardInterrupt) else str(stop)
        return summary
    try:
        for timestamp, records, pair in pair_records(reader, connections, frames, summary,
                                                     extras, threads=threads):
            try:
                bag.write_pair(timestamp, records)
            except BagError as error:
                summary.partial, summary.stopped_by = True, str(error)
                break
            summary.add_pair(pair.result.dac)
            if on_pair is not None:
                on_pair(pair.result, pair.correspondences, pair.occlusion_maps)
            if bar is not None:
                bar.update(summary.frames)
    except KeyboardInterrupt:
        summary.partial, summary.stopped_by = True, "interrupted"
    except Interrupted as signal_name:
        summary.partial, summary.stopped_by = True, f"{signal_name}"
    except Exception as error:  # not the input's fault: stop, keep what was written
        summary.partial = True
        summary.stopped_by = f"error: {type(error).__name__}: {error}"
    finally:
        try:
            bag.close()
        except BagError as error:
            summary.partial = True
            summary.stopped_by = "; ".join(filter(None, (summary.stopped_by, str(error))))
    summary.seconds = time.monotonic() - started
    if bar is not None:
        bar.end()
    return summary


def play_bag(input_bag, topic: str, *, rate: float = 1.0, loop: bool = False, start: float = 0.0,
             clock: bool = False, remap_to: str | None = None, reliable: bool = True,
             context=None, max_loops: int | None = None, wait_for_subscriber: float = 5.0) -> int:
    """Publish ``topic`` of ``input_bag`` with its recorded timing scaled by ``1 / rate``.

    Records are published as their raw CDR bytes (no re-encoding). Playback starts once a
    subscriber is matched, or after ``wait_for_subscriber`` seconds, so the first frames are
    not sent into the void.

    Parameters
    ----------
    input_bag : str or Path
    topic : str
    rate : float
        Speed factor (2 = twice as fast).
    loop : bool
        Start again at the end (``max_loops`` times at most, if given).
    start : float
        Seconds to skip from the first message of ``topic``.
    clock : bool
        Also publish ``/clock`` (rosgraph_msgs/Clock) with the log time, for nodes with
        ``use_sim_time``.
    remap_to : str, optional
        Publish there instead of the recorded topic name.
    reliable : bool
        Reliable (like rosbag2) or best-effort QoS.
    context : rclpy.context.Context, optional

    Returns
    -------
    int
        Messages published.

    Raises
    ------
    BagError
        A missing or unreadable bag, an unknown topic, ``rate <= 0``, ``start`` negative,
        infinite or past the end of the bag.
    """
    import rclpy
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import CompressedImage, Image

    if not rate > 0:
        raise BagError(f"--rate must be > 0, got {rate}")
    if not 0 <= start < float("inf"):
        raise BagError(f"--start must be a number of seconds >= 0, got {start}")
    if not 0 <= wait_for_subscriber < float("inf"):
        raise BagError(f"--wait-for-subscriber must be seconds >= 0, got {wait_for_subscriber}")
    input_bag = Path(input_bag)
    store = typestore_with_dac_messages()
    published = 0
    reader = open_reader(input_bag, store)
    try:
        connections = open_image_topic(reader, topic)
        first = next(iter(reader.messages(connections=connections)), None)
        if first is None:
            raise BagError(f"topic {topic!r} has no messages in {input_bag}")
        start_ns = first[1] + int(start * 1e9)
        if start_ns > reader.end_time:
            raise BagError(f"--start {start:g} s is past the end of {input_bag}: it spans "
                           f"{(reader.end_time - first[1]) / 1e9:.3f} s from the first "
                           f"message of {topic!r}")
        msg_type = CompressedImage if connections[0].msgtype.endswith("CompressedImage") else Image
        node = rclpy.create_node("dac_play", context=context)
        qos = QoSProfile(depth=10, durability=DurabilityPolicy.VOLATILE,
                         reliability=(ReliabilityPolicy.RELIABLE if reliable
                                      else ReliabilityPolicy.BEST_EFFORT))
        publisher = node.create_publisher(msg_type, remap_to or topic, qos)
        clock_pub = node.create_publisher(Clock, "/clock", 10) if clock else None
        deadline = time.monotonic() + wait_for_subscriber
        while publisher.get_subscription_count() == 0 and time.monotonic() < deadline:
            time.sleep(0.05)
        if publisher.get_subscription_count() == 0:
            node.get_logger().warning(f"no subscriber on {publisher.topic_name} after "
                                      f"{wait_for_subscriber:.0f} s; playing anyway")
        loops = 0
        total = sum(c.msgcount for c in connections)
        bar = _Progress("dac_play", "messages published",
                        None if loop and max_loops is None else total * (max_loops or 1))
        try:
            while True:
                wall_start = time.monotonic()
                records = reader.messages(connections=connections, start=start_ns)
                for _, timestamp, rawdata in records:
                    bar.update(published)
                    due = wall_start + (timestamp - start_ns) / 1e9 / rate
                    while (delay := due - time.monotonic()) > 0:
                        time.sleep(min(delay, 0.05))
                    if clock_pub is not None:
                        clock_msg = Clock()
                        clock_msg.clock.sec, clock_msg.clock.nanosec = divmod(timestamp, 10**9)
                        clock_pub.publish(clock_msg)
                    publisher.publish(bytes(rawdata))
                    published += 1
                loops += 1
                if published == 0:
                    raise BagError(f"nothing to play: no message of {topic!r} from --start "
                                   f"{start:g} s on")
                if not loop or (max_loops is not None and loops >= max_loops):
                    break
            bar.end()
            # Reliable subscribers get the last records before the process goes away.
            from rclpy.duration import Duration

            publisher.wait_for_all_acked(Duration(seconds=5))
            time.sleep(0.5)  # and best-effort ones, which send no acknowledgements
        finally:
            node.destroy_node()
    finally:
        reader.close()
    return published
