"""End-to-end speed of the node's work per frame, and latency/drops through DDS.

    .venv/bin/python bench/node_speed.py [--seconds 8] [--set NAME=VALUE ...]

``--set`` changes a setting in both parts (a node setting such as ``queue_depth``: the node's
part; e.g. the previous defaults:
``--set prior.mode=cold --set pipeline.rescue_alignment=false``). The run ends with its figures in
one paragraph.

1. In process, one thread, 640x480 mono8 frames of the moving-camera sequence: Image message
   -> gray -> SUSAN + attributes + DAC -> Correspondences + OcclusionMaps, median per frame,
   beside OpenCV ORB (as many features as susan.max_features) + brute-force Hamming
   cross-check matching on the same frames.
   Then the same frames with threads:=2's pipeline (each frame detected in a worker process
   while the pair before is matched): ms per frame over the sequence. The process keeps
   the memory it frees, as dac_node does (:func:`dac_ros.heap.keep_freed_memory`; both
   pipelines run under it).
2. dac_node in its own process, threads:=1 and threads:=2: frames published at 30 Hz and at
   60 Hz for a few seconds; latency = arrival of the Correspondences message - publication of
   its image (p50/p95), and frames dropped by the node's keep-latest policy (from its
   shutdown summary).
"""

from __future__ import annotations

import argparse
import os
import re
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import cv2
import numpy as np

#: Features per frame of both pipelines: the node's default susan.max_features.
FEATURES = 1000


def sequence_frames(n=40):
    from dac_ros.testing import astronaut_sequence

    return astronaut_sequence(n, seed=4).frames


def in_process(frames, settings):
    from dac_ros.config import pipeline_config
    from dac_ros.image_codec import imgmsg_to_gray
    from dac_ros.pipeline import warm_up
    from dac_ros.ros_messages import MessageMatcher, numpy_to_imgmsg

    cv2.setNumThreads(1)
    messages = [numpy_to_imgmsg(f, "mono8") for f in frames]
    for k, msg in enumerate(messages):
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(10**9 + k * 33_333_333, 10**9)
    warm_up()
    frame_path = MessageMatcher(pipeline_config(settings))  # the node's: decode, match, messages
    dac_ms, stages = [], []
    for msg in messages:
        start = time.perf_counter()
        pair = frame_path.process(msg)
        if pair is not None:
            dac_ms.append(1000 * (time.perf_counter() - start))
            stages.append({**pair.result.timings_ms, "epochs": pair.result.dac.epochs})
    orb = cv2.ORB_create(FEATURES)
    bf = cv2.BFMatcher(cv2.NORM_HAMMING, crossCheck=True)
    orb_ms = []
    previous_desc = None
    for msg in messages:
        start = time.perf_counter()
        gray = imgmsg_to_gray(msg)
        _, desc = orb.detectAndCompute(gray, None)
        if previous_desc is not None:
            bf.match(previous_desc, desc)
            orb_ms.append(1000 * (time.perf_counter() - start))
        previous_desc = desc
    return np.array(dac_ms), stages, np.array(orb_ms)


def in_process_two_threads(frames, settings, repeat=3):
    """The same frames with each one decoded here and detected in a worker process while the
    pair before is matched (what dac_node and dac_bag do with threads:=2): wall-clock ms per
    frame over the sequence (the throughput), best of ``repeat`` runs, and each pair's latency
    from the start of its frame's detection to its messages (median ms).
    """
    from concurrent.futures import ThreadPoolExecutor

    from dac_ros.config import pipeline_config
    from dac_ros.detection_worker import DetectionWorker
    from dac_ros.ros_messages import MessageMatcher, numpy_to_imgmsg

    messages = [numpy_to_imgmsg(f, "mono8") for f in frames]
    for k, msg in enumerate(messages):
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(10**9 + k * 33_333_333, 10**9)
    per_frame, latencies, used = [], [], 0
    worker = DetectionWorker()
    for _ in range(repeat):
        frame_path = MessageMatcher(pipeline_config(settings))

        def prepare(msg, after):
            started = time.perf_counter()
            gray = frame_path.decode(msg)
            stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
            detection = frame_path.matcher.detect_ahead(
                gray, after=after, worker=worker, stamp_ns=stamp
            )
            return started, gray, detection

        with ThreadPoolExecutor(1) as pool:
            start = time.perf_counter()
            future = pool.submit(prepare, messages[0], None)
            for k, msg in enumerate(messages):
                started, gray, detection = future.result()
                if k + 1 < len(messages):
                    future = pool.submit(prepare, messages[k + 1], detection)
                if frame_path.process(msg, gray=gray, detection=detection) is not None:
                    latencies.append(1000 * (time.perf_counter() - started))
            per_frame.append(1000 * (time.perf_counter() - start) / len(messages))
        used = frame_path.matcher.detections_used
    worker.close()
    return min(per_frame), float(np.median(latencies)), used


def start_node_and_publisher(domain_id: int, *node_args: str):
    """dac_node in its own process (``--ros-args`` ``node_args``) and, here, a reliable
    ``image`` publisher with a ``correspondences`` subscription that records the arrival
    time of each result by its image stamp (ns). Returns (proc, node, publisher, arrived).
    """
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import Image

    from dac_ros.msg import Correspondences

    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    os.environ.update(env)
    node_exe = Path(sys.executable).with_name("dac_node")
    proc = subprocess.Popen(
        [str(node_exe), "--ros-args", "-p", "stats_period:=0.0", *node_args],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    rclpy.init()
    node = rclpy.create_node("bench_publisher")
    pub = node.create_publisher(
        Image, "image", QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)
    )
    arrived = {}
    node.create_subscription(
        Correspondences,
        "correspondences",
        lambda m: arrived.setdefault(
            m.header.stamp.sec * 10**9 + m.header.stamp.nanosec, time.monotonic()
        ),
        10,
    )
    deadline = time.monotonic() + 60
    while (
        pub.get_subscription_count() == 0 or node.count_publishers("correspondences") == 0
    ) and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
    return proc, node, pub, arrived


def through_dds(frames, rate, seconds, node_args=()):
    import rclpy

    from dac_ros.ros_messages import numpy_to_imgmsg

    proc, node, pub, arrived = start_node_and_publisher(180 + int(rate) % 40, *node_args)
    sent = {}
    messages = [numpy_to_imgmsg(f, "mono8") for f in frames]
    period = 1.0 / rate
    start = time.monotonic()
    k = 0
    while time.monotonic() - start < seconds:
        msg = messages[k % len(messages)]
        stamp_ns = 10**9 + k * int(1e9 / rate)
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 10**9)
        sent[stamp_ns] = time.monotonic()
        pub.publish(msg)
        k += 1
        next_tick = start + k * period
        while time.monotonic() < next_tick:
            rclpy.spin_once(node, timeout_sec=max(0.0, next_tick - time.monotonic()))
    end = time.monotonic() + 2.0
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.05)
    node.destroy_node()
    rclpy.shutdown()
    proc.send_signal(signal.SIGINT)
    output, _ = proc.communicate(timeout=20)
    latencies = [1000 * (arrived[s] - sent[s]) for s in arrived if s in sent]
    summary = output.split("summary:")[-1]  # the counters
    dropped = re.search(r"(\d+) dropped", summary)
    pairs = re.search(r"processed, (\d+) pairs", summary)
    return (
        k,
        len(arrived),
        np.array(latencies),
        int(dropped.group(1)) if dropped else None,
        int(pairs.group(1)) if pairs else None,
    )


def main(argv=None):
    parser = argparse.ArgumentParser()
    parser.add_argument("--seconds", type=float, default=8.0)
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="a setting for both parts (repeatable)",
    )
    args = parser.parse_args(argv)
    import yaml

    settings = {
        name: yaml.safe_load(value) for name, value in (item.split("=", 1) for item in args.set)
    }
    node_args = [arg for name, value in settings.items() for arg in ("-p", f"{name}:={value}")]
    if settings:
        print(f"settings: {settings}\n")
    from dac_ros.settings import SETTINGS

    node_only = {s.name for s in SETTINGS if s.scope == "node"}
    settings = {name: value for name, value in settings.items() if name not in node_only}
    from dac_ros.heap import keep_freed_memory

    kept = keep_freed_memory()
    frames = sequence_frames()
    dac_ms, stages, orb_ms = in_process(frames, settings)
    print(f"## Per frame, in process, one thread (640x480 mono8, up to {FEATURES} features)\n")
    print(f"malloc keeps freed memory, as in dac_node (dac_ros.heap): {kept}\n")
    print("| pipeline | median ms | p95 ms |\n|---|---|---|")
    print(
        f"| dac_ros: Image -> SUSAN + attributes + DAC -> messages | {np.median(dac_ms):.1f} | "
        f"{np.percentile(dac_ms, 95):.1f} |"
    )
    print(
        f"| OpenCV ORB({FEATURES}) + BF Hamming cross-check | {np.median(orb_ms):.1f} | "
        f"{np.percentile(orb_ms, 95):.1f} |"
    )
    print(f"\nratio dac_ros / ORB: {np.median(dac_ms) / np.median(orb_ms):.2f}")
    for key in ("detect", "attributes", "match"):
        print(f"- {key}: median {np.median([s[key] for s in stages]):.1f} ms")
    print(f"- DAC epochs: median {np.median([s['epochs'] for s in stages]):.0f}")
    two_ms, two_latency, used = in_process_two_threads(frames, settings)
    print(
        f"\nthreads:=2 (each frame detected in a worker process while the pair before is "
        f"matched; {used} of {len(frames)} detections used): {two_ms:.1f} ms per "
        f"frame over the sequence ({1000 / two_ms:.0f} frames/s; one thread: "
        f"{np.median(dac_ms):.1f} ms), latency of a pair from its detection's start "
        f"{two_latency:.1f} ms median."
    )
    print("\n## Through DDS, dac_node in its own process\n")
    print(
        "| input rate | threads | frames sent | pairs published by node | results received "
        "| latency p50 ms | p95 ms | dropped by node |\n|---|---|---|---|---|---|---|---|"
    )
    dds = {}
    for rate in (30.0, 60.0):
        for threads in (1, 2):
            sent, received, latency, dropped, pairs = through_dds(
                frames, rate, args.seconds, [*node_args, "-p", f"threads:={threads}"]
            )
            dds[rate, threads] = (sent, pairs, np.percentile(latency, 50), dropped)
            print(
                f"| {rate:.0f} Hz | {threads} | {sent} | {pairs} | {received} | "
                f"{np.percentile(latency, 50):.1f} | {np.percentile(latency, 95):.1f} | "
                f"{dropped} |",
                flush=True,
            )
    print("\n" + in_words(dac_ms, stages, orb_ms, dds, settings), end="")


def in_words(dac_ms, stages, orb_ms, dds, settings) -> str:
    """The run's figures in one paragraph."""
    stage = {key: np.median([s[key] for s in stages]) for key in ("detect", "match", "epochs")}
    sent, pairs, p50, _ = dds[30.0, 1]
    sent60, pairs60, p50_60, _ = dds[60.0, 1]
    where = f" with {settings}" if settings else ""
    text = (
        f"Per 640x480 frame in the node's way, one detection per frame (`bench/node_speed.py`"
        f"{where}, up to {FEATURES} features): {np.median(dac_ms):.1f} ms median (detect "
        f"{stage['detect']:.1f} with the track rescue, DAC {stage['match']:.1f} in "
        f"{stage['epochs']:.0f} epochs) against ORB({FEATURES}) + cross-check's "
        f"{np.median(orb_ms):.1f} ms (ratio {np.median(dac_ms) / np.median(orb_ms):.2f}). "
        f"Through DDS, `dac_node` in its own process (defaults), at 30 Hz it published "
        f"{pairs} of {sent} frames (latency p50 {p50:.0f} ms), at 60 Hz {pairs60} of {sent60} (p50 "
        f"{p50_60:.0f} ms; on this 2-core machine runs spread by up to 20 %). `make demo` "
        f"reports the time per frame of its own input, one pair at a time with drawing: not "
        f"this figure."
    )
    return textwrap.fill(text, width=96, break_on_hyphens=False) + "\n"


if __name__ == "__main__":
    main()
