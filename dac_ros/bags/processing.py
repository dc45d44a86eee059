"""Offline bag processing (``dac_bag``), built on ``rosbags``; rclpy-free.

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

import os
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from pathlib import Path

from .common import (
    STOP,
    BagError,
    BagOptions,
    BagSummary,
    Interrupted,
    Progress,
    check_stop,
)
from .inputs import (
    BagCameras,
    BagGyro,
    camera_info_topic_for,
    check_imu_topic,
    open_image_topic,
    open_reader,
    typestore_with_dac_messages,
)
from .mcap_recovery import needs_recovery, pairs_held
from .outputs import (
    OutputBag,
    OutputLock,
    check_output_location,
    mark_partial,
    move_into_place,
    recover_interrupted_output,
)
from .removal import remove_output


def process_bag(
    input_bag,
    topic: str,
    output_bag,
    options: BagOptions | None = None,
    *,
    settings: dict | None = None,
    force: bool = False,
    progress: bool = True,
    on_pair=None,
) -> BagSummary:
    """Run the pipeline over every consecutive pair of ``topic`` in ``input_bag``.

    Parameters
    ----------
    input_bag : str or Path
        A rosbag2 (sqlite3 or MCAP) or ROS 1 bag; only read.
    topic : str
        Its ``sensor_msgs/Image`` or ``CompressedImage`` topic.
    output_bag : str or Path
        The rosbag2 folder to write (through ``<output_bag>.partial/``).
    options : BagOptions, optional
        The storage, the optional outputs, the camera_info and IMU topics, the threads
        (default ``BagOptions()``: sqlite3, no optional output, camera_info beside the image
        topic if there, no IMU, one thread).
    settings : dict, optional
        Flat pipeline settings (:data:`dac_ros.config.SETTINGS`).
    force : bool
        Replace an existing output or an interrupted run's ``.partial`` folder.
    progress : bool
        Progress on stderr: a bar on a terminal, else a line every
        :data:`PROGRESS_PERIOD` s.
    on_pair : callable, optional
        ``on_pair(result, correspondences, maps)`` after each pair (tests use it).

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
    from ..config import pipeline_config
    from ..kernel_cache import print_notice_if_compiling
    from ..pipeline import pipeline_threads, warm_up

    STOP.clear()  # a stop asked of an earlier run in this process is not this one's
    options = BagOptions() if options is None else options
    input_bag = Path(input_bag)
    output_bag = Path(os.path.abspath(output_bag))  # "--out .." names the folder above
    partial_dir = output_bag.with_name(output_bag.name + ".partial")
    try:
        config = pipeline_config(settings)
    except ValueError as error:
        raise BagError(str(error)) from None
    store = typestore_with_dac_messages()
    reader = open_reader(input_bag, store)
    lock = None
    try:
        connections = open_image_topic(reader, topic)
        camera_topic = camera_info_topic_for(reader, topic, options.camera_info_topic)
        if options.imu_topic is not None:
            check_imu_topic(reader, options.imu_topic)
        lock, protected = _locked_output(input_bag, output_bag, partial_dir, force)
        # The kernels compiled (or loaded) before any output exists: a Ctrl-C inside a numba
        # compilation lands in a ctypes callback, which prints a traceback and swallows it.
        print_notice_if_compiling("dac_bag")
        warm_up(config)
        _make_folder(partial_dir, exist_ok=False, protected=protected)
        resolved = replace(
            options,
            camera_info_topic=camera_topic or "",  # "" = none
            threads=pipeline_threads(options.threads),
        )
        bar = Progress("dac_bag", "frames", sum(c.msgcount for c in connections))
        summary = _convert(
            reader,
            connections,
            partial_dir / output_bag.name,
            store,
            config,
            resolved,
            bar=bar if progress else None,
            on_pair=on_pair,
        )
        _put_in_place(summary, partial_dir, output_bag, options.storage, protected)
        if progress:
            state = "PARTIAL" if summary.partial else "complete"
            bar.end(summary.frames, f"output {state}: {summary.output}")
        return summary
    finally:
        reader.close()
        if lock is not None:
            lock.release()


def _locked_output(input_bag: Path, output_bag: Path, partial_dir: Path, force: bool):
    """Lock ``output_bag``'s place (``<output_bag>.lock``) and check it may be written
    (:func:`~dac_ros.bags.outputs.check_output_location`; a ``.partial`` left by an
    interrupted run is made readable first, unless ``force``). Returns the lock and the paths
    no removal may touch.
    """
    _make_folder(output_bag.parent, exist_ok=True)
    lock_path = output_bag.with_name(output_bag.name + ".lock")
    lock = OutputLock(lock_path, str(output_bag))
    protected = (input_bag, lock_path, Path.cwd())
    try:
        if not force:
            recover_interrupted_output(partial_dir / output_bag.name)
        check_output_location(input_bag, output_bag, partial_dir, force, protected)
    except BaseException:
        lock.release()
        raise
    return lock, protected


def _put_in_place(
    summary: BagSummary, partial_dir: Path, output_bag: Path, storage: str, protected
) -> None:
    """A complete run's bag moved to ``output_bag``; a stopped one's left in ``partial_dir``
    with its ``PARTIAL.txt``. Sets ``summary.output``.
    """
    if summary.partial:
        summary.output = partial_dir / output_bag.name
        _mark_stopped(summary, partial_dir, storage)
    else:
        move_into_place(partial_dir, output_bag, protected)
        summary.output = output_bag


def _make_folder(folder: Path, *, exist_ok: bool, protected=()) -> None:
    """Create ``folder`` (without ``exist_ok``: anew, after removing an old one, which may
    not be or hold one of ``protected``: :func:`~dac_ros.bags.removal.remove_output`);
    BagError saying why if it cannot be.
    """
    try:
        if not exist_ok:
            remove_output(folder, protected)
        folder.mkdir(parents=True, exist_ok=exist_ok)
    except OSError as error:
        raise BagError(
            f"cannot create the output folder {folder}: {error.strerror or error}"
        ) from None


def _mark_stopped(summary: BagSummary, partial_dir: Path, storage: str) -> None:
    """``PARTIAL.txt`` for a run that stopped: why, after how many frames, what the bag holds
    (the whole pairs of an MCAP file cut short).
    """
    output = summary.output
    held = f"the {summary.pairs} pairs processed until then"
    if storage == "mcap" and output is not None and needs_recovery(output):
        held = (
            f"{pairs_held(output)} whole pairs of the {summary.pairs} "
            "processed, in an MCAP file cut short"
        )
    name = output.name if output is not None else "?"
    if not mark_partial(
        partial_dir,
        f"Stopped ({summary.stopped_by}) after {summary.frames} "
        f"input frames; the bag {name}/ holds {held}.",
    ):
        summary.stopped_by = f"{summary.stopped_by}; its PARTIAL.txt could not be written"


def pair_records(
    reader,
    connections,
    frames,
    summary: BagSummary,
    options: BagOptions,
    *,
    start: int = 0,
    stop: int | None = None,
    keep_from: int = 0,
    describe_from: int | None = None,
    replayed=None,
):
    """The output records of the pairs of an image topic, in order.

    Reads the topic's records ``start`` to ``stop`` (indices among its records), matches them
    with ``frames`` (a :class:`~dac_ros.ros_messages.MessageMatcher`; each frame's sequence
    number is its record index) and yields ``(timestamp, [(output key, serialized message),
    ...], pair)`` for each pair whose current frame has index ``keep_from`` or later. Records
    from ``keep_from`` on are counted into ``summary`` (frames, skipped records, resets); the
    ones before only bring the matcher to the state it has there in a run from the start
    (see :mod:`dac_ros.bags.batch`): they are decoded and replayed without detection, except the
    last, whose features the first kept pair needs; with ``describe_from``, every record from
    that index on is matched in full (a pair that depends on the frames before it: the
    tracks and the motion seen there), and ``replayed(index, pair)`` is called with each pair
    before ``keep_from`` that is not yielded. With ``options.threads`` >= 2 each record
    is decoded and detected on a second thread while the pair before is matched
    (:func:`_detected_ahead`); the records are the same. ``options.camera_info_topic`` is
    resolved as :func:`~dac_ros.bags.inputs.camera_info_topic_for` resolves it.
    """
    cameras, gyro = _sensors(reader, connections[0].topic, options, summary)
    messages = _deserialized(reader, connections, start, stop)
    describe_from = keep_from - 1 if describe_from is None else min(describe_from, keep_from - 1)
    for index, timestamp, msg, gray, detection in _detected_ahead(
        messages, frames, describe_from, options.threads
    ):
        check_stop()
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
            rotation = _gyro_rotation(
                gyro,
                frames.matcher.previous_stamp_ns,
                stamp_ns,
                camera,
                summary if counted else BagSummary(),
            )
            pair = frames.process(
                msg,
                sequence=index,
                describe=index >= describe_from,
                cancel=STOP.is_set,
                gray=gray,
                detection=detection,
                camera=camera,
                rotation=rotation,
            )
        except ValueError as error:
            if counted:
                summary.skip(f"bad image ({error})")
            continue
        check_stop()  # a pair DAC left unfinished ("cancelled") is not written
        if pair is None:
            summary.resets += int(had_previous and counted)
            continue
        if counted:
            yield timestamp, _pair_outputs(frames, pair, options), pair
        elif replayed is not None:
            replayed(index, pair)


def _sensors(reader, topic: str, options: BagOptions, summary: BagSummary):
    """The bag's camera_info records for the image ``topic`` (:class:`BagCameras`) and its
    gyro (:class:`BagGyro`, None without ``options.imu_topic``), counted into ``summary``.
    """
    cameras = BagCameras(reader, camera_info_topic_for(reader, topic, options.camera_info_topic))
    summary.camera_info_topic, summary.camera_infos = cameras.topic, len(cameras)
    summary.camera_infos_refused = cameras.refused
    gyro = None
    if options.imu_topic:
        gyro = BagGyro(reader, options.imu_topic, options.gyro_config)
        summary.imu_topic, summary.imu_samples = gyro.topic, len(gyro)
        summary.imu_refused = gyro.refused
    return cameras, gyro


def _pair_outputs(frames, pair, options: BagOptions) -> list[tuple[str, bytes]]:
    """A pair's output records, ``(key of OUTPUT_TOPICS, serialized message)``: the
    correspondences, the occlusion maps, and the optional outputs ``options`` asks for.
    """
    types = frames.types
    records = [
        ("correspondences", types.serialize(pair.correspondences)),
        ("occlusion_maps", types.serialize(pair.occlusion_maps)),
    ]
    if options.debug_image:
        records.append(("debug_image", types.serialize(frames.overlay(pair))))
    if options.image_markers:
        records += [("image_markers", types.serialize(marker)) for marker in frames.markers(pair)]
    return records


def _gyro_rotation(
    gyro: BagGyro | None, previous_ns: int | None, stamp_ns: int, camera, summary: BagSummary
):
    """The camera's rotation since the previous frame from the bag's gyro, or None (counted
    in ``summary`` with the first reason): no previous frame, no camera_info, no whole IMU
    record of the interval.
    """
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
    ``start`` to ``stop`` of the topic.
    """
    for index, (connection, timestamp, rawdata) in enumerate(
        reader.messages(connections=connections)
    ):
        if index < start:
            continue
        if stop is not None and index >= stop:
            break
        try:
            yield index, timestamp, reader.deserialize(rawdata, connection.msgtype)
        except Exception as error:
            yield index, timestamp, error


def _detected_ahead(messages, frames, describe_from: int, threads: int):
    """``messages`` with each one's decoded frame and detection
    (:meth:`~dac_ros.pipeline.FrameMatcher.detect_ahead`), made in a worker process (a thread
    here waits for it) while the caller processes the message before (``threads`` >= 2);
    with one thread, or where decoding fails (processing decodes again and reports it) or no
    detection is needed (a replayed record), ``(None, None)``.
    """
    if threads < 2:
        for index, timestamp, msg in messages:
            yield index, timestamp, msg, None, None
        return

    from ..detection_worker import DetectionWorker
    from ..ros_messages import header_stamp_ns

    def prepare(index, msg, after):
        if isinstance(msg, Exception) or index < describe_from:
            return None, None
        try:
            gray = frames.decode(msg)
            return gray, frames.matcher.detect_ahead(
                gray, after=after, worker=worker, stamp_ns=header_stamp_ns(msg)
            )
        except Exception:  # processing does it again, and reports what fails
            return None, None

    worker = DetectionWorker()
    try:
        with ThreadPoolExecutor(1, thread_name_prefix="dac_detection") as pool:
            current = next(messages, None)
            future = pool.submit(prepare, current[0], current[2], None) if current else None
            while current is not None and future is not None:
                gray, detection = future.result()
                following = next(messages, None)
                if following is not None:  # detected while the caller processes current
                    future = pool.submit(prepare, following[0], following[2], detection)
                yield (*current, gray, detection)
                current = following
    finally:
        worker.close()


def _convert(
    reader, connections, path: Path, store, config, options: BagOptions, *, bar, on_pair
) -> BagSummary:
    """Read, match and write. Ctrl-C, :class:`Interrupted` or a failing write stop the loop,
    the bag is closed (so it opens) and the summary is marked partial.
    """
    from ..ros_messages import MessageMatcher, typestore_types

    summary = BagSummary()
    types = typestore_types(store)  # rosbags' own classes: no rclpy needed to process a bag
    frames = MessageMatcher(config, types)
    started = time.monotonic()
    try:
        bag = OutputBag(path, store, options)
    except (KeyboardInterrupt, Interrupted) as stop:  # while the bag was being created
        summary.partial = True
        summary.stopped_by = "interrupted" if isinstance(stop, KeyboardInterrupt) else str(stop)
        return summary
    try:
        for timestamp, records, pair in pair_records(reader, connections, frames, summary, options):
            try:
                bag.write_pair(timestamp, records)
            except BagError as error:
                summary.partial, summary.stopped_by = True, str(error)
                break
            summary.add_pair(pair.result)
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
    return summary
