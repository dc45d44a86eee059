"""MCAP outputs cut short (a full disk, SIGKILL) made readable: dac_bag --recover, the next
run, and the scanner on every kind of cut.
"""

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from dac_ros.bags import BagOptions, process_bag, typestore_with_dac_messages
from dac_ros.bags.mcap_recovery import (
    RecoveryError,
    needs_recovery,
    pairs_held,
    recover_bag,
    scan_mcap,
    whole_pairs,
)
from dac_ros.testing import astronaut_sequence, write_image_bag

pytestmark = pytest.mark.bags

BIN = os.path.dirname(sys.executable)
TOPIC = "/camera/image_raw"
PAIRS = 71

# RLIMIT_FSIZE makes the kernel refuse writes past the limit, as a full disk does.
LIMITED_DAC_BAG = textwrap.dedent("""
    import resource, signal, sys
    import dac_ros.msg
    from dac_ros.bags.cli import dac_bag_main
    from dac_ros.pipeline import warm_up
    warm_up()  # numba's on-disk cache is written before the limit, not under it
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    limit = int(sys.argv.pop(1))
    resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    sys.exit(dac_bag_main(sys.argv[1:]))
""")


@pytest.fixture(scope="module")
def frames():
    return astronaut_sequence(6, seed=5).frames


@pytest.fixture(scope="module")
def complete_run(frames, tmp_path_factory):
    """A bag of 72 frames and the MCAP output (about 4 MB) of an uninterrupted run over it."""
    folder = tmp_path_factory.mktemp("complete")
    source = write_image_bag(folder / "in", frames * 12, topic=TOPIC)
    summary = process_bag(source, TOPIC, folder / "out", BagOptions(storage="mcap"), progress=False)
    assert summary.pairs == PAIRS and not summary.partial
    return source, folder / "out"


def records(bag):
    """[(topic, timestamp, CDR bytes)] of a bag, in order, with ``processing_time_ms`` set to
    0 (the only field that differs between two runs).
    """
    import dataclasses

    from rosbags.highlevel import AnyReader

    store = typestore_with_dac_messages()
    out = []
    with AnyReader([bag], default_typestore=store) as reader:
        for connection, timestamp, raw in reader.messages():
            msg = store.deserialize_cdr(raw, connection.msgtype)
            if hasattr(msg, "processing_time_ms"):
                msg = dataclasses.replace(msg, processing_time_ms=0.0)
            out.append(
                (connection.topic, timestamp, bytes(store.serialize_cdr(msg, connection.msgtype)))
            )
    return out


def assert_prefix_of_whole_pairs(recovered, complete):
    """The recovered records are the first whole pairs of the complete run, byte for byte."""
    assert recovered == complete[: len(recovered)]
    topics = [topic for topic, _, _ in recovered]
    assert topics.count("/correspondences") == topics.count("/occlusion_maps") >= 1
    assert len({t for _, t, _ in recovered}) * 2 == len(recovered)


def run_limited(source, out, limit, *extra):
    return subprocess.run(
        [
            sys.executable,
            "-c",
            LIMITED_DAC_BAG,
            str(limit),
            str(source),
            "--topic",
            TOPIC,
            "--out",
            str(out),
            "--storage",
            "mcap",
            *extra,
        ],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=out.parent,
    )


def test_a_full_disk_leaves_an_mcap_that_dac_bag_recover_makes_readable(complete_run, tmp_path):
    source, complete = complete_run
    done = run_limited(source, tmp_path / "out", 400_000)
    assert done.returncode == 1, done.stdout + done.stderr
    bag = tmp_path / "out.partial" / "out"
    assert needs_recovery(bag)  # cut short: rosbags cannot open it
    note = (tmp_path / "out.partial" / "PARTIAL.txt").read_text()
    held = pairs_held(bag)
    processed = int(note.split(" processed, in an MCAP file cut short")[0].split()[-1])
    assert f"holds {held} whole pairs of the {processed} processed" in note
    assert 1 <= held <= processed < PAIRS
    assert f"dac_bag --recover {bag}" in done.stderr
    size = (bag / "out.mcap").stat().st_size
    recovered = subprocess.run(
        [os.path.join(BIN, "dac_bag"), "--recover", str(bag)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert recovered.returncode == 0, recovered.stderr
    assert (
        f"{bag}: recovered {2 * held} messages ({held} pairs) from an MCAP file cut at byte"
    ) in recovered.stdout
    assert f"of {size}" in recovered.stdout
    assert not needs_recovery(bag) and sorted(os.listdir(tmp_path / "out.partial")) == [
        "PARTIAL.txt",
        "out",
    ]
    got = records(bag)
    assert len(got) == 2 * held and held >= 5
    assert_prefix_of_whole_pairs(got, records(complete))
    again = subprocess.run(
        [os.path.join(BIN, "dac_bag"), "--recover", str(bag)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert again.returncode == 0 and "opens as it is; nothing to recover" in again.stdout


def test_the_next_run_recovers_a_cut_mcap_before_refusing_to_replace_it(complete_run, tmp_path):
    source, complete = complete_run
    assert run_limited(source, tmp_path / "out", 300_000).returncode == 1
    bag = tmp_path / "out.partial" / "out"
    assert needs_recovery(bag)
    again = subprocess.run(
        [
            os.path.join(BIN, "dac_bag"),
            str(source),
            "--topic",
            TOPIC,
            "--out",
            str(tmp_path / "out"),
            "--storage",
            "mcap",
        ],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
    )
    assert again.returncode == 2
    assert "holds the output of an interrupted run, now readable" in again.stderr
    assert (
        "The next run found the MCAP file cut short"
        in (tmp_path / "out.partial" / "PARTIAL.txt").read_text()
    )
    assert_prefix_of_whole_pairs(records(bag), records(complete))


def test_a_sigkilled_mcap_run_is_recovered_to_the_pairs_it_wrote(complete_run, tmp_path):
    source, complete = complete_run
    run = subprocess.Popen(
        [
            os.path.join(BIN, "dac_bag"),
            str(source),
            "--topic",
            TOPIC,
            "--out",
            str(tmp_path / "out"),
            "--storage",
            "mcap",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    file = tmp_path / "out.partial" / "out" / "out.mcap"
    try:  # the first chunk is on disk (rosbags writes chunks of about 1 MiB), a quarter of it
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline and not (
            file.exists() and file.stat().st_size > 1_000_000
        ):
            time.sleep(0.02)
    finally:
        run.kill()
        run.wait(timeout=30)
    assert run.returncode == -signal.SIGKILL
    bag = file.parent
    assert needs_recovery(bag)
    recovery = recover_bag(bag)
    assert recovery.pairs >= 10
    assert_prefix_of_whole_pairs(records(bag), records(complete))


def test_scan_of_every_cut_gives_whole_records_in_order(complete_run, tmp_path):
    _, complete = complete_run
    data = (complete / "out.mcap").read_bytes()
    full = scan_mcap(complete / "out.mcap")
    assert full.complete and full.cut_at is None and len(full.messages) == 2 * PAIRS
    cuts = sorted({*range(0, 200), *range(0, len(data), max(1, len(data) // 300)), len(data) - 1})
    counts = []
    for cut in cuts:
        path = tmp_path / "cut.mcap"
        path.write_bytes(data[:cut])
        try:
            scan = scan_mcap(path)
        except RecoveryError:
            counts.append(-1)
            continue
        assert scan.messages == full.messages[: len(scan.messages)]
        kept, dropped = whole_pairs(scan.messages, scan.channels)
        assert len(kept) % 2 == 0 and dropped in (0, 1)
        counts.append(len(scan.messages))
    assert counts[0] == -1  # no magic
    assert counts == sorted(counts)  # a longer file never gives fewer records
    assert counts[-1] == 2 * PAIRS  # the summary cut off: every message is still there


def test_recover_refuses_what_is_not_a_cut_mcap_bag(complete_run, tmp_path, frames):
    _, complete = complete_run
    with pytest.raises(RecoveryError, match="opens as it is"):
        recover_bag(complete)
    sqlite = write_image_bag(tmp_path / "sqlite", frames[:2], topic=TOPIC)
    with pytest.raises(RecoveryError, match="not a rosbag2 folder with one MCAP file"):
        recover_bag(sqlite)
    junk = tmp_path / "junk"
    junk.mkdir()
    (junk / "junk.mcap").write_bytes(b"not an mcap file at all")
    with pytest.raises(RecoveryError, match="not an MCAP file"):
        recover_bag(junk)
    done = subprocess.run(
        [os.path.join(BIN, "dac_bag"), "--recover", str(junk), str(complete)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 1
    assert f"dac_bag: cannot recover {junk}: " in done.stderr
    assert f"{complete}: opens as it is; nothing to recover" in done.stdout
    assert Path(junk / "junk.mcap").read_bytes() == b"not an mcap file at all"  # untouched
