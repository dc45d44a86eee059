"""Soak: many frames at a set rate through DDS into dac_node, and whether anything drifts.

    .venv/bin/python bench/soak.py [--frames 3000] [--rate 30] [--qos best_effort|reliable]

dac_node runs in its own process; this process publishes 640x480 mono8 frames of the
moving-camera sequence at ``--rate`` Hz and receives the Correspondences. Printed: latency
(arrival of a result - publication of its image) p50/p95 in each fifth of the run, frames
lost in transport and dropped by the node's keep-latest slot (from its shutdown summary),
results missing, and the node's resident memory (VmRSS) after warm-up and at the end. The
OpenCV peer, ORB (node_speed.FEATURES features) + brute-force Hamming cross-check, runs on the
same frames in this process for the per-frame reference (this process keeps the memory it
frees, as dac_node does: :func:`dac_ros.heap.keep_freed_memory`).
"""

from __future__ import annotations

import argparse
import os
import re
import signal
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from node_speed import FEATURES, in_process, sequence_frames, start_node_and_publisher


def rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def soak(frames, count: int, rate: float, qos: str):
    import rclpy

    from dac_ros.ros_messages import numpy_to_imgmsg

    proc, node, pub, arrived = start_node_and_publisher(
        150 + os.getpid() % 50, "-p", f"qos_overrides./image.subscription.reliability:={qos}"
    )
    sent = {}
    messages = [numpy_to_imgmsg(f, "mono8") for f in frames]
    period = 1.0 / rate
    rss_start = None
    start = time.monotonic()
    for k in range(count):
        msg = messages[k % len(messages)]
        stamp_ns = 10**9 + k * int(1e9 / rate)
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 10**9)
        sent[stamp_ns] = time.monotonic()
        pub.publish(msg)
        if rss_start is None and arrived:
            rss_start = rss_mb(proc.pid)  # after warm-up and the first pair
        next_tick = start + (k + 1) * period
        while time.monotonic() < next_tick:
            rclpy.spin_once(node, timeout_sec=max(0.0, next_tick - time.monotonic()))
    end = time.monotonic() + 2.0
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.05)
    rss_end = rss_mb(proc.pid)
    node.destroy_node()
    rclpy.shutdown()
    proc.send_signal(signal.SIGINT)
    output, _ = proc.communicate(timeout=30)
    summary = output.split("summary:")[-1].split(";")[-1]  # the counters
    counts = {name: int(value) for value, name in re.findall(r"(\d+) (\w+(?: budget)?)", summary)}
    order = sorted(sent)
    latency = [(order.index(s), 1000 * (arrived[s] - sent[s])) for s in arrived if s in sent]
    return order, latency, counts, rss_start, rss_end, output


def main(argv=None):
    parser = argparse.ArgumentParser()
    parser.add_argument("--frames", type=int, default=3000)
    parser.add_argument("--rate", type=float, default=30.0)
    parser.add_argument("--qos", choices=("best_effort", "reliable"), default="best_effort")
    args = parser.parse_args(argv)
    from dac_ros.heap import keep_freed_memory

    keep_freed_memory()
    frames = sequence_frames()
    dac_ms, _, orb_ms = in_process(frames, {})
    order, latency, counts, rss_start, rss_end, output = soak(
        frames, args.frames, args.rate, args.qos
    )
    print(
        f"## Soak: {args.frames} frames at {args.rate:g} Hz through DDS "
        f"({args.qos} subscription), dac_node in its own process\n"
    )
    print("| fifth of the run | results | latency p50 ms | p95 ms |\n|---|---|---|---|")
    fifth = max(len(order) // 5, 1)
    for part in range(5):
        values = [ms for index, ms in latency if part * fifth <= index < (part + 1) * fifth]
        if values:
            print(
                f"| {part + 1} | {len(values)} | {np.percentile(values, 50):.1f} | "
                f"{np.percentile(values, 95):.1f} |"
            )
    print(
        f"\n- sent {len(order)}; node: {counts.get('received', '?')} received, "
        f"{counts.get('lost', '?')} lost in transport, {counts.get('dropped', '?')} dropped "
        f"(keep-latest), {counts.get('rejected', '?')} rejected, {counts.get('failed', '?')} "
        f"failed, {counts.get('pairs', '?')} pairs; results received {len(latency)}"
    )
    print(
        f"- node RSS: {rss_start:.0f} MB after the first pair, {rss_end:.0f} MB at the end "
        f"({rss_end - rss_start:+.0f} MB)"
    )
    print(
        f"- per frame in this process (same frames, one thread): dac_ros {np.median(dac_ms):.1f} "
        "ms,"
        f" OpenCV ORB({FEATURES}) + cross-check {np.median(orb_ms):.1f} ms, ratio "
        f"{np.median(dac_ms) / np.median(orb_ms):.2f}"
    )
    if "Traceback" in output:
        print("\n**dac_node printed a traceback:**\n\n" + output[-3000:])


if __name__ == "__main__":
    main()
