"""dac_bag throughput and peak memory against bag length, and with --out-dir --jobs 1 / 2.

    .venv/bin/python bench/bag_speed.py [--long 2000] [--short 100] [--storage sqlite3]

Writes two rosbag2 files of 640x480 mono8 frames of the moving-camera sequence (short and
long) into a temporary folder, runs ``dac_bag`` on each in its own process (the long one
also with ``--threads 2``: the next frame detected and aligned in a worker process) and
reports frames/s and that process's peak resident memory (ru_maxrss; not the worker's).
The per-frame pipeline rate measured in the same run, in this process, is printed beside it
(the upper bound for one thread). A second
table runs ``dac_ros.bags.process_bags`` (what ``dac_bag --out-dir`` runs) with one and two
processes on one long bag (cut in chunks) and on many short ones: frames/s, the speed-up,
and peak memory of the parent and of the largest worker.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def write_bag(path: Path, frames, count: int, storage: str):
    """``count`` frames at 30 Hz: the sequence forwards, backwards, forwards... (no jumps)."""
    from dac_ros.testing import write_image_bag

    cycle = (
        frames[k % len(frames)] if (k // len(frames)) % 2 == 0 else frames[-1 - k % len(frames)]
        for k in range(count)
    )
    write_image_bag(path, cycle, storage=storage, first_stamp_ns=10**9, period_ns=33_333_333)


RUNNER = """
import resource, sys, time
import cv2
cv2.setNumThreads(1)
from dac_ros.bags import BagOptions, process_bag
start = time.perf_counter()
summary = process_bag(
    sys.argv[1], "/camera/image_raw", sys.argv[2], BagOptions(threads=int(sys.argv[3])),
    progress=False,
)
elapsed = time.perf_counter() - start
print(summary.frames, summary.pairs, elapsed, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
"""


BATCH_RUNNER = """
import resource, sys, time
import cv2
cv2.setNumThreads(1)
from dac_ros.bags.batch import process_bags
start = time.perf_counter()
outcomes = process_bags([sys.argv[1]], sys.argv[2], topic="/camera/image_raw",
                        jobs=int(sys.argv[3]), progress=None)
elapsed = time.perf_counter() - start
assert all(o.status == "complete" for o in outcomes), outcomes
print(sum(o.frames for o in outcomes), elapsed,
      resource.getrusage(resource.RUSAGE_SELF).ru_maxrss,
      resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)
"""


def batch_section(frames, storage, env, long_count, short_count, shorts):
    """dac_bag --out-dir with --jobs 1 and 2: one long bag, and many short ones."""
    print(
        f"\n## --out-dir with --jobs 1 and 2 ({os.cpu_count()} cores)\n\n"
        "| input | jobs | frames | s | frames/s | speed-up | peak RSS MB, parent / worker "
        "|\n|---|---|---|---|---|---|---|"
    )
    with tempfile.TemporaryDirectory(dir=os.environ.get("TMPDIR")) as tmp:
        cases = {
            f"one bag of {long_count} frames": Path(tmp) / "long",
            f"{shorts} bags of {short_count} frames": Path(tmp) / "shorts",
        }
        write_bag(cases[f"one bag of {long_count} frames"] / "bag", frames, long_count, storage)
        for k in range(shorts):
            write_bag(Path(tmp) / "shorts" / f"bag{k}", frames[k:], short_count, storage)
        for label, source in cases.items():
            rates = {}
            for jobs in (1, 2):
                out = Path(tmp) / f"out_{source.name}_{jobs}"
                done = subprocess.run(
                    [sys.executable, "-c", BATCH_RUNNER, str(source), str(out), str(jobs)],
                    capture_output=True,
                    text=True,
                    env=env,
                    check=True,
                    cwd=tmp,
                )
                n_frames, elapsed, parent_kb, worker_kb = done.stdout.split()
                rates[jobs] = int(n_frames) / float(elapsed)
                worker = f"{int(worker_kb) / 1024:.0f}" if jobs > 1 else "-"
                print(
                    f"| {label} | {jobs} | {n_frames} | {float(elapsed):.1f} | {rates[jobs]:.1f} "
                    f"| {rates[jobs] / rates[1]:.2f} | {int(parent_kb) / 1024:.0f} / {worker} |",
                    flush=True,
                )
                subprocess.run(["rm", "-rf", str(out)], check=True)


def main(argv=None):
    parser = argparse.ArgumentParser()
    parser.add_argument("--short", type=int, default=100)
    parser.add_argument("--long", type=int, default=2000)
    parser.add_argument("--storage", choices=("sqlite3", "mcap"), default="sqlite3")
    parser.add_argument("--batch-short", type=int, default=200)
    parser.add_argument("--batch-bags", type=int, default=10)
    args = parser.parse_args(argv)
    from dac_ros.pipeline import FrameMatcher
    from dac_ros.testing import astronaut_sequence

    frames = astronaut_sequence(60, seed=6).frames
    matcher = FrameMatcher()
    matcher.process(frames[0], 0)
    times = []
    for k, frame in enumerate(frames[1:31]):
        start = time.perf_counter()
        matcher.process(frame, (k + 1) * 33_333_333)
        times.append(time.perf_counter() - start)
    pipeline_fps = 1.0 / np.median(times)
    print(
        f"pipeline alone, this process: {pipeline_fps:.1f} frames/s (median "
        f"{1000 * np.median(times):.1f} ms)\n"
    )
    print(
        f"| bag ({args.storage}) | threads | frames | pairs | s | frames/s | peak RSS MB "
        "|\n|---|---|---|---|---|---|---|"
    )
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENCV_NUM_THREADS="1")
    peaks = {}
    with tempfile.TemporaryDirectory(dir=os.environ.get("TMPDIR")) as tmp:
        for count, threads in ((args.short, 1), (args.long, 1), (args.long, 2)):
            source, out = Path(tmp) / f"in_{count}", Path(tmp) / f"out_{count}"
            if not source.exists():
                write_bag(source, frames, count, args.storage)
            done = subprocess.run(
                [sys.executable, "-c", RUNNER, str(source), str(out), str(threads)],
                capture_output=True,
                text=True,
                env=env,
                check=True,
                cwd=tmp,
            )
            n_frames, pairs, elapsed, rss_kb = done.stdout.split()
            if threads == 1:
                peaks[count] = int(rss_kb) / 1024
            print(
                f"| {count} frames | {threads} | {n_frames} | {pairs} | {float(elapsed):.1f} | "
                f"{int(n_frames) / float(elapsed):.1f} | {int(rss_kb) / 1024:.0f} |",
                flush=True,
            )
            subprocess.run(["rm", "-rf", str(out)], check=True)
    print(
        f"\npeak memory growth from {args.short} to {args.long} frames: "
        f"{peaks[args.long] - peaks[args.short]:+.0f} MB"
    )
    batch_section(frames, args.storage, env, args.long, args.batch_short, args.batch_bags)


if __name__ == "__main__":
    main()
