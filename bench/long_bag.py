"""One long bag on every core: ``dac_bag --out-dir --jobs 2`` against ``--jobs 1``, and what
cutting the bag into chunks changes in its output.

    .venv/bin/python bench/long_bag.py [--frames 600] [--runs 3]

With the defaults a pair depends on every frame before it (the stream prior, the track
rescue's tracks), so a chunk matches its :data:`~dac_ros.bags.batch.HISTORY_WARM_UP_FRAMES`
warm-up records in full before its first output pair, and its tracks join the previous
chunk's through the boundary frame (:func:`~dac_ros.bags.units.joined_tracks`). The stream's
features carry where their tracks were placed before, so a chunk's features differ from a
whole run's by up to a few px: the pairs after a boundary are not record for record those of
``--jobs 1``. This measures by how much, on the moving-camera sequence played forwards and
backwards (exact ground truth, 640 x 480): correct matches at 3 px and P@3, pairs identical to
the whole run's, track ids continued into each boundary pair against the whole run's
continued tracks there, and ids that break the message contract (an id used by two tracks,
a length that does not count on).
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from bag_speed import write_bag

TOPIC = "/camera/image_raw"


def correspondences(bag: Path) -> list:
    from rosbags.highlevel import AnyReader

    from dac_ros.bags import typestore_with_dac_messages

    with AnyReader([bag], default_typestore=typestore_with_dac_messages()) as reader:
        return [
            reader.deserialize(raw, c.msgtype)
            for c, _, raw in reader.messages()
            if c.msgtype.endswith("Correspondences")
        ]


def correct_count(sequence, n_frames: int, msg) -> int:
    """Correct matches at 3 px of one message of the forwards-backwards bag."""

    def position(record):
        cycle, offset = divmod(record, n_frames)
        return offset if cycle % 2 == 0 else n_frames - 1 - offset

    p1 = np.column_stack([msg.previous_x, msg.previous_y])[msg.match_previous]
    p2 = np.column_stack([msg.current_x, msg.current_y])[msg.match_current]
    first, second = position(msg.previous_sequence), position(msg.current_sequence)
    if first == second:  # the turn of the ping-pong repeats a frame
        return int((np.linalg.norm(p1 - p2, axis=1) <= 3.0).sum())
    if second == first + 1:
        return int(sequence.correct(first, p1, p2).sum())
    return int(sequence.correct(second, p2, p1).sum())


def contract_breaks(messages) -> int:
    """Ids seen again after a gap (two tracks, one id) and lengths that do not count on."""
    last: dict = {}
    breaks = 0
    for index, msg in enumerate(messages):
        for track, length in zip(msg.current_track_ids, msg.current_track_lengths, strict=True):
            if track in last:
                seen_at, seen_length = last[track]
                breaks += seen_at != index - 1 or seen_length + 1 != length
            last[track] = (index, length)
    return breaks


def continued(messages, index: int) -> int:
    """Tracks of message ``index``'s current frame that the message before had."""
    return int(
        np.isin(messages[index].current_track_ids, messages[index - 1].current_track_ids).sum()
    )


def main(argv=None) -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--frames", type=int, default=600)
    parser.add_argument("--runs", type=int, default=3)
    args = parser.parse_args(argv)
    import cv2

    from dac_ros.bags.batch import HISTORY_CHUNK_FRAMES, HISTORY_WARM_UP_FRAMES, process_bags
    from dac_ros.testing import astronaut_sequence

    cv2.setNumThreads(1)
    sequence = astronaut_sequence(60, seed=6)
    n_frames = len(sequence.frames)
    print(
        f"# One bag of {args.frames} frames (640x480, the moving-camera sequence forwards and "
        f"backwards), {os.cpu_count()} cores; chunks of {HISTORY_CHUNK_FRAMES} records, "
        f"{HISTORY_WARM_UP_FRAMES} matched before each\n"
    )
    print("| run | --jobs 1 s | --jobs 2 s | speed-up |\n|---|---|---|---|")
    with tempfile.TemporaryDirectory(dir=os.environ.get("TMPDIR")) as tmp:
        bag = Path(tmp) / "in" / "long"
        write_bag(bag, sequence.frames, args.frames, "sqlite3")
        speedups = []
        for run in range(args.runs):
            seconds = {}
            for jobs in (1, 2):
                out = Path(tmp) / f"out{jobs}"
                shutil.rmtree(out, ignore_errors=True)
                start = time.perf_counter()
                outcomes = process_bags([bag], out, topic=TOPIC, jobs=jobs, progress=None)
                seconds[jobs] = time.perf_counter() - start
                assert [o.status for o in outcomes] == ["complete"], outcomes
            speedups.append(seconds[1] / seconds[2])
            print(
                f"| {run + 1} | {seconds[1]:.1f} | {seconds[2]:.1f} | {speedups[-1]:.2f} |",
                flush=True,
            )
        print(f"\nmedian speed-up {np.median(speedups):.2f}\n")
        whole, cut = (
            correspondences(Path(tmp) / "out1" / "long"),
            correspondences(Path(tmp) / "out2" / "long"),
        )
    assert len(whole) == len(cut)
    print("| output | pairs | correct@3 per pair | P@3 | contract breaks |\n|---|---|---|---|---|")
    for label, messages in (("--jobs 1 (whole)", whole), ("--jobs 2 (cut)", cut)):
        correct = sum(correct_count(sequence, n_frames, m) for m in messages)
        matched = sum(len(m.match_previous) for m in messages)
        print(
            f"| {label} | {len(messages)} | {correct / len(messages):.1f} | "
            f"{correct / max(matched, 1):.4f} | {contract_breaks(messages)} |"
        )
    same = sum(
        np.array_equal(a.match_previous, b.match_previous)
        and np.array_equal(a.match_current, b.match_current)
        and np.array_equal(a.previous_x, b.previous_x)
        and np.array_equal(a.current_x, b.current_x)
        for a, b in zip(whole, cut, strict=True)
    )
    print(f"\npairs identical to the whole run's: {same} of {len(whole)}")
    boundaries = range(HISTORY_CHUNK_FRAMES, args.frames, HISTORY_CHUNK_FRAMES)
    print("\n| boundary record | tracks continued into it, cut | whole run |\n|---|---|---|")
    for record in boundaries:
        index = next(i for i, m in enumerate(cut) if m.current_sequence == record)
        print(f"| {record} | {continued(cut, index)} | {continued(whole, index)} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
