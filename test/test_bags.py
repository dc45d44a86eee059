"""dac_bag and dac_play on real rosbag2 files written into tmp_path (sqlite3 and MCAP)."""

import os
import re
import subprocess
import sys
import textwrap
import time

import cv2
import numpy as np
import pytest

from dac_ros.bags import BagError, BagOptions, process_bag, typestore_with_dac_messages
from dac_ros.pipeline import FrameMatcher
from dac_ros.ros_messages import pair_to_messages
from dac_ros.testing import (
    assert_markers_match,
    assert_track_ids_consistent,
    astronaut_sequence,
    png_claiming,
    write_image_bag,
)

pytestmark = pytest.mark.bags

BIN = os.path.dirname(sys.executable)
TOPIC = "/camera/image_raw"


@pytest.fixture(scope="module")
def sequence():
    return astronaut_sequence(6, seed=5)


def write_bag(path, frames, *, extra_topic=True, **options):
    """The test bag: frames on TOPIC, and a /notes String topic beside them."""
    return write_image_bag(
        path, frames, topic=TOPIC, notes_topic="/notes" if extra_topic else None, **options
    )


def read_output(path):
    from rosbags.highlevel import AnyReader

    store = typestore_with_dac_messages()
    out = {}
    with AnyReader([path], default_typestore=store) as reader:
        for connection, timestamp, raw in reader.messages():
            out.setdefault(connection.topic, []).append(
                (timestamp, reader.deserialize(raw, connection.msgtype))
            )
    return out


def direct_messages(frames, stamps):
    from builtin_interfaces.msg import Time
    from std_msgs.msg import Header

    matcher, out = FrameMatcher(), []
    for frame, stamp in zip(frames, stamps):
        header = Header(stamp=Time(sec=stamp // 10**9, nanosec=stamp % 10**9), frame_id="cam")
        result = matcher.process(frame, stamp)
        if result is not None:
            out.append(pair_to_messages(result, header))
    return out


FIELDS = (
    "previous_x",
    "previous_y",
    "current_x",
    "current_y",
    "match_previous",
    "match_current",
    "match_distance",
    "epochs",
    "converged",
    "previous_sequence",
    "current_sequence",
    "reset_before",
    "image_width",
    "image_height",
    "previous_track_ids",
    "current_track_ids",
    "current_track_lengths",
)
MAP_FIELDS = ("previous_state", "current_state", "previous_winner", "current_winner")


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_dac_bag_output_equals_the_pipeline_run_directly(sequence, tmp_path, storage):
    source = write_bag(tmp_path / "in", sequence.frames, storage=storage)
    before = sorted((p.name, p.stat().st_size, p.stat().st_mtime_ns) for p in source.iterdir())
    summary = process_bag(
        source,
        TOPIC,
        tmp_path / "out",
        BagOptions(storage=storage, debug_image=True),
        progress=False,
    )
    assert (summary.frames, summary.pairs, summary.skipped, summary.partial) == (6, 5, {}, False)
    assert (
        sorted((p.name, p.stat().st_size, p.stat().st_mtime_ns) for p in source.iterdir()) == before
    )
    out = read_output(tmp_path / "out")
    assert set(out) == {"/correspondences", "/occlusion_maps", "/dac_node/debug_image"}
    stamps = [5_000_000_000 + t * 100_000_000 for t in range(6)]
    expected = direct_messages(sequence.frames, stamps)
    assert len(out["/correspondences"]) == len(expected) == 5
    for k, ((t_corr, corr), (t_maps, maps), (want_corr, want_maps)) in enumerate(
        zip(out["/correspondences"], out["/occlusion_maps"], expected)
    ):
        assert t_corr == t_maps == stamps[k + 1]  # stamped with the source image's time
        assert (corr.header.stamp.sec, corr.header.stamp.nanosec) == divmod(stamps[k + 1], 10**9)
        assert corr.header.frame_id == "cam"
        assert (corr.previous_stamp.sec, corr.previous_stamp.nanosec) == divmod(stamps[k], 10**9)
        for name in FIELDS:
            np.testing.assert_array_equal(
                np.asarray(getattr(corr, name)), np.asarray(getattr(want_corr, name)), err_msg=name
            )
        for name in MAP_FIELDS:
            np.testing.assert_array_equal(
                np.asarray(getattr(maps, name)), np.asarray(getattr(want_maps, name)), err_msg=name
            )
    overlay = out["/dac_node/debug_image"][0][1]
    assert (overlay.encoding, overlay.height, overlay.width) == ("bgr8", 480, 640)


def test_corrupt_record_is_skipped_and_reported(sequence, tmp_path):
    source = write_bag(tmp_path / "in", sequence.frames, corrupt_index=2)
    summary = process_bag(source, TOPIC, tmp_path / "out", progress=False)
    assert summary.frames == 6 and summary.skipped_records == 1
    assert "undecodable record" in next(iter(summary.skipped))
    assert summary.pairs == 4  # frames 0-1, then 1-3 (2 is gone), 3-4, 4-5
    assert "1 skipped records: 1 x undecodable record" in summary.text()


def test_interruption_leaves_a_marked_partial_bag_that_opens(sequence, tmp_path):
    source = write_bag(tmp_path / "in", sequence.frames)
    seen = []

    def interrupt_after_two(result, corr, maps):
        seen.append(corr)
        if len(seen) == 2:
            raise KeyboardInterrupt

    summary = process_bag(
        source, TOPIC, tmp_path / "out", progress=False, on_pair=interrupt_after_two
    )
    assert summary.partial and not (tmp_path / "out").exists()
    assert summary.output == tmp_path / "out.partial" / "out"
    assert "Stopped (interrupted)" in (tmp_path / "out.partial" / "PARTIAL.txt").read_text()
    out = read_output(summary.output)
    assert len(out["/correspondences"]) == 2 and len(out["/occlusion_maps"]) == 2


def test_errors_name_the_problem(sequence, tmp_path):
    source = write_bag(tmp_path / "in", sequence.frames[:2])
    with pytest.raises(BagError, match="does not exist"):
        process_bag(tmp_path / "missing", TOPIC, tmp_path / "out")
    with pytest.raises(
        BagError, match=r"topic '/cam' is not in the bag; image topics: /camera/image_raw"
    ):
        process_bag(source, "/cam", tmp_path / "out")
    with pytest.raises(BagError, match="has type std_msgs/msg/String, expected"):
        process_bag(source, "/notes", tmp_path / "out")
    (tmp_path / "out").mkdir()
    with pytest.raises(BagError, match="exists; use --force"):
        process_bag(source, TOPIC, tmp_path / "out")
    assert process_bag(source, TOPIC, tmp_path / "out", force=True, progress=False).pairs == 1
    with pytest.raises(BagError, match="storage must be sqlite3 or mcap, got 'zip'"):
        process_bag(source, TOPIC, tmp_path / "zip", BagOptions(storage="zip"))
    with pytest.raises(BagError, match="threads must be >= 0, got -1"):
        BagOptions(threads=-1)
    done = subprocess.run(
        [
            os.path.join(BIN, "dac_bag"),
            str(source),
            "--topic",
            "/nope",
            "--out",
            str(tmp_path / "x"),
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 2 and "image topics: /camera/image_raw" in done.stderr
    assert not (tmp_path / "x").exists() and not (tmp_path / "x.partial").exists()


def test_dac_bag_command_line(sequence, tmp_path):
    source = write_bag(tmp_path / "in", sequence.frames[:3], storage="mcap")
    params = os.path.join(sys.prefix, "share", "dac_ros", "config", "dac.yaml")
    done = subprocess.run(
        [
            os.path.join(BIN, "dac_bag"),
            str(source),
            "--topic",
            TOPIC,
            "--out",
            str(tmp_path / "out"),
            "--params",
            params,
            "--storage",
            "mcap",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    assert "3 frames, 2 pairs" in done.stdout and "output complete" in done.stdout
    assert len(read_output(tmp_path / "out")["/correspondences"]) == 2


def replay_target(ros_context, spin_until, **parameters):
    """A DacNode on ``/image`` (reliable, as a bag replay into a matcher should be: nothing
    is lost in transport) and a node collecting its Correspondences, connected:
    (node, collector, the list it fills).
    """
    import rclpy
    from rclpy.parameter import Parameter

    from dac_ros.msg import Correspondences
    from dac_ros.node import DacNode

    overrides = {
        "stats_period": 0.0,
        "qos_overrides./image.subscription.reliability": "reliable",
        **parameters,
    }
    node = DacNode(
        context=ros_context,
        parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()],
    )
    collector = rclpy.create_node("collector", context=ros_context)
    received: list = []
    collector.create_subscription(Correspondences, "correspondences", received.append, 50)
    assert spin_until([node, collector], lambda: collector.count_publishers("correspondences") > 0)
    return node, collector, received


def played_into(nodes, spin_until, bag, *options, rate="0.5") -> str:
    """``dac_play bag options --rate rate`` in a child process, ``nodes`` spun until it has
    ended (it starts publishing once it is up); its output, after an exit code 0.
    """
    play = subprocess.Popen(
        [os.path.join(BIN, "dac_play"), str(bag), *options, "--rate", rate],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    deadline = time.monotonic() + 120
    while play.poll() is None and time.monotonic() < deadline:
        spin_until(nodes, lambda: False, timeout=0.1)
    output = play.communicate(timeout=10)[0]
    assert play.returncode == 0, output
    return output


@pytest.mark.multiprocess
def test_dac_play_drives_the_node_with_one_result_per_pair(
    ros_context, spin_until, sequence, tmp_path
):

    frames = sequence.frames + sequence.frames[::-1][1:]  # 11 frames at 10 Hz, played at 5 Hz
    source = write_bag(tmp_path / "in", frames, period_ns=100_000_000, extra_topic=False)
    node, collector, received = replay_target(ros_context, spin_until)
    try:
        output = played_into(
            [node, collector], spin_until, source, "--topic", TOPIC, "--remap-to", "/image"
        )
        assert "published 11 messages" in output
        stats = node.stats
        assert spin_until(
            [node, collector],
            lambda: (
                stats.received == 11
                and stats.processed + stats.dropped == 11
                and len(received) == stats.processed - 1
            ),
            timeout=60,
        )
        assert stats.lost == 0 and stats.rejected == 0 and stats.resets == 0
        # One result per processed pair, in order. On a busy machine the keep-latest slot may
        # drop a frame (counted); then a result spans the gap, still between consecutive
        # processed frames.
        assert [m.current_sequence for m in received] == list(range(1, stats.processed))
        assert all(m.previous_sequence == m.current_sequence - 1 for m in received)
    finally:
        node.stop()
        node.destroy_node()
        collector.destroy_node()


@pytest.mark.multiprocess
def test_dac_play_of_the_sample_bag_brings_camera_info_and_the_gyro_to_the_node(
    ros_context, spin_until, tmp_path
):
    """The sample bag replayed with its companions: every pair carries the calibration's
    model and normalised keypoints, and the gyro predicts every pair after the first frame.
    """
    made = subprocess.run(
        [os.path.join(BIN, "dac_sample_bag"), str(tmp_path / "sample"), "--frames", "6"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert made.returncode == 0, made.stderr
    assert "6 frames on /camera/image_raw, 6 on /camera/camera_info" in made.stdout
    node, collector, received = replay_target(ros_context, spin_until, **{"imu.enabled": True})
    try:
        output = played_into(
            [node, collector],
            spin_until,
            tmp_path / "sample",
            *("--topic", TOPIC, "--remap-to", "/image", "--clock"),
            rate="0.25",
        )
        # 6 frames at 10 Hz and the gyro at 200 Hz from 0.1 s before to 0.1 s after them
        assert "(/camera/camera_info 6, /camera/image_raw 6, /imu 140)" in output, output
        stats = node.stats
        assert spin_until(
            [node, collector],
            lambda: stats.received == 6 and len(received) == stats.processed - 1,
            timeout=60,
        )
        assert stats.processed >= 3 and stats.lost == 0 and stats.rejected == 0
        assert stats.gyro["used"] == len(received) and stats.gyro["refused"] == 0
        for message in received:
            assert message.camera_model == "plumb_bob"
            assert len(message.current_normalized_x) == len(message.current_x) > 100
            assert len(message.previous_normalized_y) == len(message.previous_y) > 100
    finally:
        node.stop()
        node.destroy_node()
        collector.destroy_node()


def test_dac_play_picks_topics_as_asked_and_says_what_it_cannot(sequence, tmp_path):
    from dac_ros.bags.cli import dac_play_main
    from dac_ros.bags.inputs import open_reader
    from dac_ros.bags.replay import connections_to_play, published_names

    k = [500.0, 0, 319.5, 0, 500.0, 239.5, 0, 0, 1]
    source = write_bag(
        tmp_path / "in",
        sequence.frames[:3],
        camera_info={"k": k, "d": [], "distortion_model": "plumb_bob"},
        imu=(np.array([5_000_000_000, 5_050_000_000]), np.zeros((2, 3))),
    )
    reader = open_reader(source, typestore_with_dac_messages())
    try:

        def topics(named, companions=True):
            chosen, _ = connections_to_play(reader, named, companions)
            return sorted({c.topic for c in chosen})

        everything = ["/camera/camera_info", TOPIC, "/imu", "/notes"]
        assert topics(None) == everything
        assert topics([TOPIC]) == ["/camera/camera_info", TOPIC, "/imu"]
        assert topics([TOPIC], companions=False) == [TOPIC]
        assert topics(["/notes"]) == ["/imu", "/notes"]
        with pytest.raises(BagError, match="topic '/nope' is not in the bag; its topics: /cam"):
            topics(["/nope"])
        chosen, _ = connections_to_play(reader, [TOPIC], True)
        assert published_names(chosen, "/image", {"/imu": "/gyro"}) == {
            TOPIC: "/image",
            "/camera/camera_info": "/camera_info",
            "/imu": "/gyro",
        }
        with pytest.raises(BagError, match="--remap names /other, which is not played"):
            published_names(chosen, None, {"/other": "/x"})
        with pytest.raises(BagError, match="--remap-to needs exactly one image topic played"):
            published_names([c for c in chosen if c.topic == "/imu"], "/image", {})
    finally:
        reader.close()
    assert dac_play_main([str(source), "--remap", "/imu"]) == 2


@pytest.mark.parametrize("signame", ["SIGTERM", "SIGINT"])
def test_dac_play_stops_at_a_signal_between_messages(
    ros_context, spin_until, sequence, tmp_path, signame
):
    import signal

    import rclpy
    from sensor_msgs.msg import Image

    source = write_bag(tmp_path / "in", sequence.frames[:3], extra_topic=False)
    collector = rclpy.create_node("play_collector", context=ros_context)
    received = []
    collector.create_subscription(Image, TOPIC, received.append, 10)
    # 33 ms between records at rate 1e-4: the second one is due after 330 s
    # As from a terminal: a test run started in the background (nohup, `&` in a script)
    # inherits SIGINT ignored, which Python and dac_play rightly keep.
    play = subprocess.Popen(
        [os.path.join(BIN, "dac_play"), str(source), "--topic", TOPIC, "--rate", "1e-4"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    try:
        assert spin_until([collector], lambda: len(received) == 1, timeout=60)
        play.send_signal(getattr(signal, signame))
        _stdout, stderr = play.communicate(timeout=60)  # not after the 330 s
    finally:
        play.kill()
        collector.destroy_node()
    assert play.returncode == 130, stderr
    assert f"dac_play: stopped by {signame}" in stderr and "Traceback" not in stderr
    for start, shown in (("inf", "inf"), ("-100", "-100.0"), ("nan", "nan")):
        refused = subprocess.run(
            [os.path.join(BIN, "dac_play"), str(source), "--topic", TOPIC, "--start", start],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert refused.returncode == 2 and "Traceback" not in refused.stderr
        assert f"--start must be a number of seconds >= 0, got {shown}" in refused.stderr


def test_dac_play_start_loop_rate_and_clock(ros_context, spin_until, sequence, tmp_path):
    import threading

    import rclpy
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import Image

    from dac_ros.bags import PlayOptions, play_bag

    source = write_bag(tmp_path / "in", sequence.frames, period_ns=50_000_000, extra_topic=False)
    collector = rclpy.create_node("play_collector", context=ros_context)
    images, clocks = [], []
    collector.create_subscription(Image, "/replayed", images.append, 50)
    collector.create_subscription(Clock, "/clock", clocks.append, 50)
    result = {}
    # 6 frames 50 ms apart; --start 0.1 s skips the first two; two loops at rate 2.
    player = threading.Thread(
        target=lambda: result.setdefault(
            "count",
            play_bag(
                source,
                TOPIC,
                PlayOptions(
                    rate=2.0, loop=True, max_loops=2, start=0.1, clock=True, remap_to="/replayed"
                ),
                context=ros_context,
            ),
        )
    )
    player.start()
    assert spin_until([collector], lambda: not player.is_alive() and len(images) >= 8, timeout=20)
    collector.destroy_node()
    assert result["count"] == 8 and len(images) == 8
    stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in images]
    assert stamps[:4] == [5_000_000_000 + k * 50_000_000 for k in (2, 3, 4, 5)] == stamps[4:]
    assert [c.clock.sec * 10**9 + c.clock.nanosec for c in clocks] == stamps


def write_compressed_bag(path, frames, replace=None, period_ns=100_000_000):
    """A bag of sensor_msgs/CompressedImage PNG frames; ``replace`` maps an index to the
    data to store instead (bad frames).
    """
    from rosbags.rosbag2 import Writer

    store = typestore_with_dac_messages()
    Compressed = store.types["sensor_msgs/msg/CompressedImage"]
    Header = store.types["std_msgs/msg/Header"]
    Time = store.types["builtin_interfaces/msg/Time"]
    with Writer(path, version=9) as writer:
        connection = writer.add_connection(TOPIC, Compressed.__msgtype__, typestore=store)
        for t, frame in enumerate(frames):
            stamp = 5_000_000_000 + t * period_ns
            data = (replace or {}).get(t, cv2.imencode(".png", frame)[1].tobytes())
            msg = Compressed(
                header=Header(
                    stamp=Time(sec=stamp // 10**9, nanosec=stamp % 10**9), frame_id="cam"
                ),
                format="png",
                data=np.frombuffer(data, np.uint8),
            )
            writer.write(connection, stamp, store.serialize_cdr(msg, Compressed.__msgtype__))
    return path


def tree_state(folder):
    return sorted(
        (str(p.relative_to(folder)), p.stat().st_size, p.stat().st_mtime_ns)
        for p in folder.rglob("*")
    )


def test_an_output_that_overlaps_the_input_is_refused_and_the_input_survives(sequence, tmp_path):
    source = write_bag(tmp_path / "in", sequence.frames[:2])
    before = tree_state(source)
    for out in (source, source / "sub", tmp_path):  # the input, inside it, around it
        with pytest.raises(BagError, match="overlaps the input bag"):
            process_bag(source, TOPIC, out, force=True, progress=False)
    done = subprocess.run(
        [
            os.path.join(BIN, "dac_bag"),
            str(source),
            "--topic",
            TOPIC,
            "--out",
            str(source),
            "--force",
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 2 and "overlaps the input bag" in done.stderr
    assert tree_state(source) == before


def test_bombs_and_broken_compressed_frames_are_skipped_grouped_and_the_run_completes(
    sequence, tmp_path
):
    bad = {
        1: png_claiming(40000, 40000),
        2: png_claiming(20000, 20000),
        4: b"garbage",
        5: png_claiming(30000, 100000),
    }
    source = write_compressed_bag(
        tmp_path / "in", sequence.frames + sequence.frames[:2], replace=bad
    )
    summary = process_bag(source, TOPIC, tmp_path / "out", progress=False)
    assert (summary.frames, summary.skipped_records, summary.partial) == (8, 4, False)
    assert summary.pairs == 3  # 0-3, 3-6, 6-7
    counts = sorted(count for count, _ in summary.skipped.values())
    assert counts == [1, 3]  # three oversized frames are one line, the garbage another
    text = summary.text()
    assert "4 skipped records: 3 x bad image (png image (format='png') is 40000x40000" in text
    assert "(and similar)" in text and "neither PNG nor JPEG" in text
    assert len(read_output(tmp_path / "out")["/correspondences"]) == 3


def test_sigterm_closes_the_bag_and_marks_it_partial(sequence, tmp_path):
    import signal

    from dac_ros.bags.cli import install_sigterm_handler

    source = write_bag(tmp_path / "in", sequence.frames)
    previous = install_sigterm_handler()
    try:
        seen = []

        def terminate_after_two(result, corr, maps):
            seen.append(corr)
            if len(seen) == 2:
                os.kill(os.getpid(), signal.SIGTERM)  # a real signal, as docker stop sends

        summary = process_bag(
            source, TOPIC, tmp_path / "out", progress=False, on_pair=terminate_after_two
        )
    finally:
        signal.signal(signal.SIGTERM, previous)
    assert summary.partial and summary.stopped_by == "SIGTERM"
    assert "Stopped (SIGTERM)" in (tmp_path / "out.partial" / "PARTIAL.txt").read_text()
    out = read_output(tmp_path / "out.partial" / "out")
    assert len(out["/correspondences"]) == len(out["/occlusion_maps"]) == summary.pairs >= 2


def test_a_full_disk_stops_the_run_with_a_readable_partial_bag(sequence, tmp_path):
    # RLIMIT_FSIZE makes the kernel refuse writes past 120 kB, as a full disk does.
    source = write_bag(tmp_path / "in", sequence.frames * 3)
    done = subprocess.run(
        [
            sys.executable,
            "-c",
            LIMITED_DAC_BAG,
            str(source),
            "--topic",
            TOPIC,
            "--out",
            str(tmp_path / "out"),
        ],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    assert done.returncode == 1, done.stdout + done.stderr
    assert "stopped early (write failed" in done.stderr and "output PARTIAL" in done.stdout
    assert (tmp_path / "out.partial" / "PARTIAL.txt").exists() and not (tmp_path / "out").exists()
    pairs = int(done.stdout.split(" pairs")[0].split(", ")[-1])
    out = read_output(tmp_path / "out.partial" / "out")
    assert 1 <= len(out["/correspondences"]) == pairs < 17
    assert metadata_count(tmp_path / "out.partial" / "out") == 2 * pairs  # as many as it holds


LIMITED_DAC_BAG = textwrap.dedent("""
    import resource, signal, sys
    import dac_ros.msg
    from dac_ros.bags.cli import dac_bag_main
    from dac_ros.pipeline import warm_up
    warm_up()  # numba's on-disk cache is written before the limit, not under it
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (120_000, 120_000))
    sys.exit(dac_bag_main(sys.argv[1:]))
""")


def bag_counts(bag):
    """(messages metadata.yaml counts, messages the bag holds)."""
    from rosbags.highlevel import AnyReader

    with AnyReader([bag], default_typestore=typestore_with_dac_messages()) as reader:
        return reader.message_count, sum(1 for _ in reader.messages())


def counted_in_metadata(bag):
    """The message count of a bag's metadata.yaml, read without opening the bag (which a
    running writer may be changing).
    """
    from ruamel.yaml import YAML

    text = (bag / "metadata.yaml").read_text()
    return YAML(typ="safe").load(text)["rosbag2_bagfile_information"]["message_count"]


def metadata_count(bag):
    """The message count metadata.yaml gives, after checking it against the rows it holds."""
    counted, held = bag_counts(bag)
    assert counted == held
    return held


def test_a_full_disk_with_out_dir_marks_each_bag_and_goes_on(sequence, tmp_path):
    import json

    for name in ("a", "b", "c"):
        write_bag(tmp_path / "in" / name, sequence.frames * 3)
    done = subprocess.run(
        [
            sys.executable,
            "-c",
            LIMITED_DAC_BAG,
            str(tmp_path / "in"),
            "--topic",
            TOPIC,
            "--out-dir",
            str(tmp_path / "out"),
            "--jobs",
            "1",
        ],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
    )
    assert done.returncode == 1, done.stdout + done.stderr
    assert "Traceback" not in done.stderr
    rows = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert [row["status"] for row in rows] == ["partial"] * 3  # every bag was started
    for row in rows:
        assert row["error"].startswith("write failed") and 1 <= row["pairs"] < 17
        partial = tmp_path / "out" / (os.path.basename(row["output"]) + ".partial")
        assert "Stopped (write failed" in (partial / "PARTIAL.txt").read_text()
        assert metadata_count(partial / os.path.basename(row["output"])) == 2 * row["pairs"]


def test_a_sigkilled_run_leaves_a_partial_bag_that_opens(sequence, tmp_path):
    import signal

    source = write_bag(tmp_path / "in", sequence.frames * 20)
    run = subprocess.Popen(
        [
            os.path.join(BIN, "dac_bag"),
            str(source),
            "--topic",
            TOPIC,
            "--out",
            str(tmp_path / "out"),
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    bag = tmp_path / "out.partial" / "out"
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not (bag / "metadata.yaml").exists():
            time.sleep(0.05)
        while time.monotonic() < deadline and counted_in_metadata(bag) < 6:  # three pairs
            time.sleep(0.05)
    finally:
        run.kill()
        run.wait(timeout=30)
    assert run.returncode == -signal.SIGKILL
    counted, held = bag_counts(bag)  # it opens
    # whole pairs only; the metadata, rewritten every half second, may not count the last
    # pairs (their records are read all the same)
    assert 6 <= counted <= held < 2 * 119 and held % 2 == 0 and counted % 2 == 0


def test_an_interrupted_runs_output_is_kept_unless_force(sequence, tmp_path):
    source = write_bag(tmp_path / "in", sequence.frames[:3])

    def interrupt(result, corr, maps):
        raise KeyboardInterrupt

    assert process_bag(source, TOPIC, tmp_path / "out", progress=False, on_pair=interrupt).partial
    with pytest.raises(BagError, match="holds the output of an interrupted run"):
        process_bag(source, TOPIC, tmp_path / "out", progress=False)
    assert (tmp_path / "out.partial" / "PARTIAL.txt").exists()
    summary = process_bag(source, TOPIC, tmp_path / "out", progress=False, force=True)
    assert summary.pairs == 2 and not (tmp_path / "out.partial").exists()


def test_occluded_counts_both_frames_and_a_slow_camera_is_not_a_time_jump(sequence, tmp_path):
    # 0.2 Hz: intervals of 5.0024 s (a fixed 5 s limit lost 2 of 5 pairs to resets)
    source = write_bag(tmp_path / "in", sequence.frames, period_ns=5_002_400_000)
    totals = []
    summary = process_bag(
        source,
        TOPIC,
        tmp_path / "out",
        progress=False,
        on_pair=lambda r, c, m: totals.append(int(r.not_visible1.sum() + r.not_visible2.sum())),
    )
    assert (summary.pairs, summary.resets) == (5, 0)
    assert summary.occluded == sum(totals) > 0


def test_not_a_bag_unwritable_output_unknown_keys_and_start_past_the_end(sequence, tmp_path):
    source = write_bag(tmp_path / "in", sequence.frames[:2])
    folder = tmp_path / "photos"
    folder.mkdir()
    (folder / "a.txt").write_text("not a bag")
    no_metadata = write_bag(tmp_path / "nometa", sequence.frames[:2])
    (no_metadata / "metadata.yaml").unlink()
    a_file = tmp_path / "file"
    a_file.write_text("")
    typo = tmp_path / "typo.yaml"
    typo.write_text("/**:\n  ros__parameters:\n    susan:\n      max_feature: 300\n")

    def dac_bag(*args):
        return subprocess.run(
            [os.path.join(BIN, "dac_bag"), *map(str, args)],
            capture_output=True,
            text=True,
            timeout=60,
        )

    for bag in (folder, no_metadata):
        done = dac_bag(bag, "--topic", TOPIC, "--out", tmp_path / "o")
        assert done.returncode == 2 and f"cannot open {bag} as a bag" in done.stderr
        assert "Traceback" not in done.stderr
        played = subprocess.run(
            [os.path.join(BIN, "dac_play"), str(bag), "--topic", TOPIC],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert played.returncode == 2 and f"cannot open {bag} as a bag" in played.stderr
    done = dac_bag(source, "--topic", TOPIC, "--out", a_file / "out")
    assert done.returncode == 2 and "cannot create the output folder" in done.stderr
    done = dac_bag(source, "--topic", TOPIC, "--out", tmp_path / "o", "--params", typo)
    assert done.returncode == 2
    assert (
        "unknown parameter 'susan.max_feature' (did you mean 'susan.max_features'?)" in done.stderr
    )
    played = subprocess.run(
        [
            os.path.join(BIN, "dac_play"),
            str(source),
            "--topic",
            TOPIC,
            "--start",
            "30",
            "--wait-for-subscriber",
            "0",
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert played.returncode == 2 and "--start 30 s is past the end" in played.stderr


def test_dac_bag_needs_no_rclpy_and_equals_the_rclpy_built_messages(sequence, tmp_path):
    # Block every rclpy-side module: importing one raises ImportError in the child.
    script = textwrap.dedent("""
        import sys
        for name in ("rclpy", "rclpy.serialization", "dac_ros.msg", "std_msgs", "std_msgs.msg",
                     "sensor_msgs", "sensor_msgs.msg", "builtin_interfaces",
                     "builtin_interfaces.msg", "visualization_msgs", "visualization_msgs.msg",
                     "geometry_msgs", "geometry_msgs.msg"):
            sys.modules[name] = None
        from dac_ros.bags import BagOptions, process_bag
        summary = process_bag(sys.argv[1], sys.argv[2], sys.argv[3],
                              BagOptions(debug_image=True, image_markers=True), progress=False)
        print("PAIRS", summary.pairs)
    """)
    source = write_bag(tmp_path / "in", sequence.frames[:4])
    done = subprocess.run(
        [sys.executable, "-c", script, str(source), TOPIC, str(tmp_path / "out")],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    assert done.returncode == 0 and "PAIRS 3" in done.stdout, done.stderr
    out = read_output(tmp_path / "out")
    expected = direct_messages(
        sequence.frames[:4], [5_000_000_000 + t * 100_000_000 for t in range(4)]
    )
    for (_, corr), (want, _) in zip(out["/correspondences"], expected):
        for name in FIELDS:
            np.testing.assert_array_equal(
                np.asarray(getattr(corr, name)), np.asarray(getattr(want, name)), err_msg=name
            )
    overlay = out["/dac_node/debug_image"][0][1]
    assert (overlay.encoding, overlay.step, len(overlay.data)) == ("bgr8", 640 * 3, 640 * 480 * 3)


def test_dac_bag_image_markers_read_back_with_plain_rosbags(sequence, tmp_path):
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    source = write_bag(tmp_path / "in", sequence.frames[:3], storage="mcap")
    process_bag(
        source,
        TOPIC,
        tmp_path / "out",
        BagOptions(storage="mcap", image_markers=True),
        progress=False,
    )
    # No dac_ros type store: the bag's own definitions and rosbags' standard types suffice.
    records = {}
    standard = get_typestore(Stores.ROS2_KILTED)
    with AnyReader([tmp_path / "out"], default_typestore=standard) as reader:
        for connection, _, raw in reader.messages():
            message = reader.deserialize(raw, connection.msgtype)
            records.setdefault(connection.topic, []).append(message)
    markers = records["/dac_node/image_markers"]
    assert len(markers) == 3 * 2
    for k in range(2):
        assert_markers_match(
            markers[3 * k : 3 * k + 3],
            records["/correspondences"][k],
            records["/occlusion_maps"][k],
        )


def test_dac_bag_track_ids_continue_across_messages_and_restart_after_a_reset(sequence, tmp_path):
    """Track ids read back from a real bag: inherited on every match, unique, continuous from
    message to message, new after the reset that a frame of another size causes.
    """
    frames = [*sequence.frames[:3], sequence.frames[3][:240, :320].copy(), *sequence.frames[4:]]
    source = write_bag(tmp_path / "in", frames)
    summary = process_bag(source, TOPIC, tmp_path / "out", progress=False)
    assert summary.pairs == 3
    corrs = [msg for _, msg in read_output(tmp_path / "out")["/correspondences"]]
    assert [c.current_sequence for c in corrs] == [1, 2, 5]
    assert [c.reset_before for c in corrs] == [False, False, True]
    assert_track_ids_consistent(corrs)
    assert max(np.asarray(corrs[1].current_track_lengths)) == 3
    assert not set(corrs[2].previous_track_ids) & set(corrs[1].current_track_ids)


@pytest.mark.parametrize("budget", [200, 300])
def test_dac_bag_on_1080p_frames_with_small_budgets(sequence, tmp_path, budget):
    """Issue 21: dac_bag on 1920x1080 frames with max_features 200 or 300 died with SIGSEGV
    and left OUT.partial/ without PARTIAL.txt or metadata.yaml.
    """
    frames = [cv2.resize(frame, (1920, 1080)) for frame in sequence.frames[:4]]
    source = write_bag(tmp_path / "in", frames)
    summary = process_bag(
        source, TOPIC, tmp_path / "out", progress=False, settings={"susan.max_features": budget}
    )
    assert not summary.partial and (tmp_path / "out" / "metadata.yaml").exists()
    out = read_output(tmp_path / "out")
    pairs = [message for _, message in out["/correspondences"]]
    assert len(pairs) == 3
    assert all(budget // 4 <= len(c.match_previous) <= budget for c in pairs)


def run_dac_bag(*args, timeout=120):
    return subprocess.run(
        [os.path.join(BIN, "dac_bag"), *map(str, args)],
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def test_a_symlinked_output_is_refused_and_link_and_target_survive(sequence, tmp_path):
    source = write_bag(tmp_path / "in", sequence.frames[:3])
    target = tmp_path / "target"
    target.mkdir()
    (target / "keep.txt").write_text("mine")
    link = tmp_path / "link"
    link.symlink_to(target)
    done = run_dac_bag(source, "--topic", TOPIC, "--out", link, "--force")
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert f"output {link} is a symbolic link (to {target})" in done.stderr
    assert link.is_symlink() and (target / "keep.txt").read_text() == "mine"
    assert not (tmp_path / "link.partial").exists()


def test_a_second_run_on_one_output_is_refused_while_the_first_writes(sequence, tmp_path):
    from dac_ros.bags.batch import LOCK_NAME

    source = write_bag(tmp_path / "in", sequence.frames * 20)
    out = tmp_path / "out"
    first = subprocess.Popen(
        [os.path.join(BIN, "dac_bag"), str(source), "--topic", TOPIC, "--out", str(out), "--force"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 120
        while not (out.with_name("out.partial") / "out" / "metadata.yaml").exists():
            assert first.poll() is None and time.monotonic() < deadline, first.communicate()
            time.sleep(0.02)
        second = run_dac_bag(source, "--topic", TOPIC, "--out", out, "--force")
        _stdout, stderr = first.communicate(timeout=300)
    finally:
        first.kill()
    assert second.returncode == 2 and "Traceback" not in second.stderr
    assert f"another dac_bag (pid {first.pid}) is writing {out}" in second.stderr
    assert first.returncode == 0, stderr
    assert metadata_count(out) == 2 * 119 and not out.with_name("out.partial").exists()
    assert not out.with_name("out.lock").exists()
    # a lock file left by a killed run is not held by anyone: the next run takes it over
    out.with_name("out.lock").write_text("12345\n")
    again = run_dac_bag(source, "--topic", TOPIC, "--out", tmp_path / "out", "--force")
    assert again.returncode == 0, again.stderr
    # an output folder being written by another run is refused as a whole
    from dac_ros.bags import OutputLock

    folder = tmp_path / "many"
    folder.mkdir()
    with OutputLock(folder / LOCK_NAME, str(folder)):
        refused = run_dac_bag(source, "--topic", TOPIC, "--out-dir", folder)
    assert refused.returncode == 2
    assert f"another dac_bag (pid {os.getpid()}) is writing {folder}" in refused.stderr
    assert sorted(p.name for p in folder.iterdir()) == []


def test_progress_lines_when_stderr_is_not_a_terminal(sequence, tmp_path, monkeypatch, capsys):
    from dac_ros.bags import common

    source = write_bag(tmp_path / "in", sequence.frames)
    monkeypatch.setattr(common, "PROGRESS_PERIOD", 0.0)  # a line at every pair
    process_bag(source, TOPIC, tmp_path / "out", progress=True)
    *lines, last = capsys.readouterr().err.splitlines()
    assert [line.split(",")[0] for line in lines] == [f"dac_bag: {k}/6 frames" for k in range(2, 7)]
    assert all(", ETA " in line for line in lines)
    final = r"dac_bag: 6 frames in [\d.]+ s \([\d.]+ frames/s\); output complete: "
    assert re.fullmatch(final + re.escape(str(tmp_path / "out")), last), last
    monkeypatch.setattr(common, "PROGRESS_PERIOD", 1e9)  # at most a line per period, and the last
    process_bag(source, TOPIC, tmp_path / "again", progress=True)
    (last,) = capsys.readouterr().err.splitlines()
    assert re.fullmatch(final + re.escape(str(tmp_path / "again")), last), last


def test_an_interrupt_while_the_output_bag_is_created_still_marks_it_partial(
    sequence, tmp_path, monkeypatch
):
    from dac_ros.bags import OutputBag

    source = write_bag(tmp_path / "in", sequence.frames[:3])
    first = OutputBag._write_metadata

    def interrupted(self):  # Ctrl-C lands inside OutputBag.__init__ (a race seen in a test)
        first(self)
        raise KeyboardInterrupt

    monkeypatch.setattr(OutputBag, "_write_metadata", interrupted)
    summary = process_bag(source, TOPIC, tmp_path / "out", progress=False)
    assert summary.partial and summary.stopped_by == "interrupted" and summary.pairs == 0
    assert "Stopped (interrupted)" in (tmp_path / "out.partial" / "PARTIAL.txt").read_text()


def test_a_stop_request_ends_the_run_even_if_its_exception_was_swallowed(sequence, tmp_path):
    """The signal handlers also set dac_ros.bags.STOP; a KeyboardInterrupt that Python dropped
    (raised while a finaliser ran, say) still ends the run at the next record.
    """
    from dac_ros.bags import request_stop

    source = write_bag(tmp_path / "in", sequence.frames)

    seen = []

    def stop_quietly(result, corr, maps):
        seen.append(corr)
        if len(seen) == 2:
            request_stop("SIGTERM")  # as the handler does, without its exception

    summary = process_bag(source, TOPIC, tmp_path / "out", progress=False, on_pair=stop_quietly)
    assert summary.partial and summary.stopped_by == "SIGTERM" and summary.pairs == 2
    assert process_bag(source, TOPIC, tmp_path / "next", progress=False).pairs == 5  # cleared


def test_camera_info_beside_the_image_topic_gives_the_normalised_coordinates(
    sequence, tmp_path, capsys
):
    """dac_bag reads sensor_msgs/CameraInfo beside the image topic (or --camera-info-topic)
    as the node does: each Correspondences then has the camera model and the undistorted
    normalised keypoints of that calibration; '' turns it off; a topic the bag lacks is an
    error naming the bag's CameraInfo topics.
    """
    from dac_ros.bags.cli import dac_bag_main
    from dac_ros.camera import CameraModel

    calibration = {
        "k": [500.0, 0.0, 320.0, 0.0, 505.0, 240.0, 0.0, 0.0, 1.0],
        "d": [-0.2, 0.05, 0.001, -0.002, 0.0],
        "distortion_model": "plumb_bob",
    }
    bag = write_bag(tmp_path / "calibrated", sequence.frames, camera_info=calibration)
    summary = process_bag(bag, TOPIC, tmp_path / "out", progress=False)
    assert f"camera_info: {len(sequence.frames)} from /camera/camera_info" in summary.text()
    model = CameraModel(
        np.reshape(calibration["k"], (3, 3)), np.array(calibration["d"]), "plumb_bob"
    )
    messages = [m for _, m in read_output(tmp_path / "out")["/correspondences"]]
    assert len(messages) == len(sequence.frames) - 1
    for msg in messages:
        assert msg.camera_model == "plumb_bob"
        for side in ("previous", "current"):
            pixels = np.column_stack([getattr(msg, f"{side}_x"), getattr(msg, f"{side}_y")])
            normalised = np.column_stack(
                [getattr(msg, f"{side}_normalized_x"), getattr(msg, f"{side}_normalized_y")]
            )
            assert len(normalised) == len(pixels) > 100
            np.testing.assert_allclose(normalised, model.normalise(pixels), atol=1e-6)
    # without it: the same matches, no model
    process_bag(bag, TOPIC, tmp_path / "plain", BagOptions(camera_info_topic=""), progress=False)
    plain = [m for _, m in read_output(tmp_path / "plain")["/correspondences"]]
    assert [m.camera_model for m in plain] == [""] * len(messages)
    assert all(len(m.current_normalized_x) == 0 for m in plain)
    assert [list(m.match_current) for m in plain] == [list(m.match_current) for m in messages]
    # the batch path reads it the same way
    from dac_ros.bags.batch import process_bags

    process_bags([bag], tmp_path / "dir", topic=TOPIC, jobs=1, progress=None)
    batch = [m for _, m in read_output(tmp_path / "dir" / "calibrated")["/correspondences"]]
    assert [list(m.current_normalized_x) for m in batch] == [
        list(m.current_normalized_x) for m in messages
    ]
    # a topic the bag does not have
    assert (
        dac_bag_main(
            [
                str(bag),
                "--topic",
                TOPIC,
                "--out",
                str(tmp_path / "x"),
                "--camera-info-topic",
                "/other/camera_info",
            ]
        )
        == 2
    )
    error = capsys.readouterr().err
    assert "camera_info topic '/other/camera_info' is not in the bag" in error
    assert "CameraInfo topics: /camera/camera_info" in error
