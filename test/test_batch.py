"""dac_bag over many bags (dac_ros.bags.batch): parallel runs equal one-process runs record for
record, a corrupt bag does not stop the others, interrupted runs resume.
"""

import dataclasses
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from dac_ros.bags import BagError, BagOptions, typestore_with_dac_messages
from dac_ros.bags.batch import WARM_UP_FRAMES, find_bags, process_bags
from dac_ros.testing import astronaut_sequence, write_image_bag

pytestmark = pytest.mark.bags

BIN = os.path.dirname(sys.executable)
TOPIC = "/camera/image_raw"
CHUNK = 20
LONG = WARM_UP_FRAMES + 3 * CHUNK + 7  # four chunks, the later ones with a full warm-up


def ping_pong(frames, count, offset=0):
    """Count frames of the sequence played forwards, backwards, forwards... (no jumps)."""
    n = len(frames)
    for k in range(offset, offset + count):
        cycle, position = divmod(k, n - 1)
        yield frames[position] if cycle % 2 == 0 else frames[n - 1 - position]


@pytest.fixture(scope="module")
def bag_folder(tmp_path_factory):
    """Three short bags and a long one, in one folder (the long one in a subfolder)."""
    root = tmp_path_factory.mktemp("bags")
    frames = astronaut_sequence(7, seed=2).frames
    for k, name in enumerate(("a", "b", "c")):
        write_image_bag(root / name, ping_pong(frames, 12, offset=3 * k), topic=TOPIC)
    write_image_bag(root / "sub" / "long", ping_pong(frames, LONG), topic=TOPIC)
    return root


def comparable(value):
    """A message as nested tuples (arrays as bytes), its measured processing time left out."""
    if dataclasses.is_dataclass(value):
        return tuple(
            (f.name, comparable(getattr(value, f.name)))
            for f in dataclasses.fields(value)
            if f.name != "processing_time_ms"
        )
    if isinstance(value, np.ndarray):
        return (value.dtype.str, value.shape, value.tobytes())
    if isinstance(value, (list, tuple)):
        return tuple(comparable(v) for v in value)
    return value


def records(bag):
    from rosbags.highlevel import AnyReader

    with AnyReader([bag], default_typestore=typestore_with_dac_messages()) as reader:
        return [
            (c.topic, t, comparable(reader.deserialize(raw, c.msgtype)))
            for c, t, raw in reader.messages()
        ]


def assert_same_outputs(first, second, names):
    for name in names:
        a, b = records(first / name), records(second / name)
        assert len(a) == len(b) and a == b, name


def test_find_bags_searches_folders_and_names_what_is_not_a_bag(bag_folder, tmp_path):
    found = find_bags([bag_folder])
    assert [p.relative_to(bag_folder).as_posix() for p in found] == ["a", "b", "c", "sub/long"]
    assert find_bags([bag_folder / "a"]) == [bag_folder / "a"]
    (tmp_path / "empty").mkdir()
    with pytest.raises(BagError, match="no bags in"):
        find_bags([tmp_path / "empty"])
    with pytest.raises(BagError, match="not a bag or a folder"):
        find_bags([tmp_path / "missing"])


#: Settings under which a pair depends only on its two frames (and the frame intervals):
#: bags are then cut into chunks.
PAIRWISE = {
    "prior.mode": "coarse",
    "pipeline.rescue_alignment": False,
}


def test_two_processes_with_chunks_equal_one_process_record_for_record(bag_folder, tmp_path):
    one = process_bags([bag_folder], tmp_path / "one", PAIRWISE, topic=TOPIC, jobs=1, progress=None)
    with ProcessPoolExecutor(2) as pool:  # a user's executor, with the long bag in 4 chunks
        two = process_bags(
            [bag_folder],
            tmp_path / "two",
            PAIRWISE,
            topic=TOPIC,
            executor=pool,
            chunk_frames=CHUNK,
            progress=None,
        )
    assert [o.status for o in one] == [o.status for o in two] == ["complete"] * 4
    assert [(o.frames, o.pairs) for o in two] == [(12, 11)] * 3 + [(LONG, LONG - 1)]
    assert_same_outputs(tmp_path / "one", tmp_path / "two", ["a", "b", "c", "sub/long"])
    long = records(tmp_path / "two" / "sub" / "long")
    sequences = [m for topic, _, m in long if topic == "/correspondences"]
    assert [dict(m)["current_sequence"] for m in sequences] == list(range(1, LONG))
    summary = json.loads((tmp_path / "two" / "summary.json").read_text())
    assert [row["status"] for row in summary] == ["complete"] * 4
    assert (tmp_path / "two" / "summary.csv").read_text().splitlines()[0].startswith("input,")


def test_a_corrupt_bag_is_reported_and_the_others_complete(bag_folder, tmp_path):
    inputs = tmp_path / "in"
    shutil.copytree(bag_folder / "a", inputs / "a")
    shutil.copytree(bag_folder / "b", inputs / "broken")
    for db in (inputs / "broken").glob("*.db3"):
        db.write_bytes(b"this is not sqlite" * 100)
    shutil.copytree(bag_folder / "c", inputs / "c")
    done = subprocess.run(
        [
            f"{BIN}/dac_bag",
            str(inputs),
            "--topic",
            TOPIC,
            "--out-dir",
            str(tmp_path / "out"),
            "--jobs",
            "2",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 1, done.stderr
    summary = {
        Path(row["input"]).name: row
        for row in json.loads((tmp_path / "out" / "summary.json").read_text())
    }
    assert summary["a"]["status"] == summary["c"]["status"] == "complete"
    assert summary["broken"]["status"] == "failed"
    assert "cannot open" in summary["broken"]["error"] and "broken" in done.stdout
    assert not (tmp_path / "out" / "broken").exists()
    # a progress line per bag, with that bag's own frames/s
    (line,) = [line for line in done.stderr.splitlines() if " a: " in line]
    row = summary["a"]
    assert f"a: complete, {row['frames']} frames, {row['pairs']} pairs in " in line
    assert f" ({row['frames'] / row['seconds']:.1f} frames/s)" in line
    assert_same_outputs(tmp_path / "out", tmp_path / "out", ["a"])  # it opens


@pytest.mark.parametrize("signame", ["SIGINT", "SIGTERM"])
def test_an_interrupted_run_resumes_where_it_stopped(bag_folder, tmp_path, signame):
    inputs = tmp_path / "in"
    shutil.copytree(bag_folder / "a", inputs / "1_a")
    shutil.copytree(bag_folder / "sub" / "long", inputs / "2_long")
    shutil.copytree(bag_folder / "b", inputs / "3_b")
    out = tmp_path / "out"
    command = [
        f"{BIN}/dac_bag",
        str(inputs),
        "--topic",
        TOPIC,
        "--out-dir",
        str(out),
        "--jobs",
        "1",
    ]
    # As from a terminal: a test run started in the background (nohup, `&` in a script)
    # inherits SIGINT ignored, which Python and dac_bag rightly keep.
    run = subprocess.Popen(
        command,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    try:
        while not (out / "1_a").exists():  # the first bag is complete
            assert run.poll() is None, run.communicate()
            time.sleep(0.02)
        run.send_signal(getattr(signal, signame))
        _stdout, stderr = run.communicate(timeout=120)
    finally:
        run.kill()
    assert run.returncode == 130, stderr
    assert "re-run goes on from there" in stderr
    before = {
        Path(row["input"]).name: row["status"]
        for row in json.loads((out / "summary.json").read_text())
    }
    # the signal may come while the first bag is being moved into place or before the
    # second has begun: the summary says which, and the files agree with it
    assert before["1_a"] == "complete" and (out / "1_a").is_dir()
    assert before["2_long"] in ("partial", "not started") and not (out / "2_long").exists()
    assert (out / "2_long.partial" / "PARTIAL.txt").is_file() == (before["2_long"] == "partial")

    again = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr
    after = {
        Path(row["input"]).name: row["status"]
        for row in json.loads((out / "summary.json").read_text())
    }
    assert after == {"1_a": "skipped", "2_long": "complete", "3_b": "complete"}
    process_bags([inputs], tmp_path / "clean", topic=TOPIC, jobs=1, progress=None)
    assert_same_outputs(out, tmp_path / "clean", ["1_a", "2_long", "3_b"])


def test_force_redoes_complete_bags_and_bad_arguments_exit_2(bag_folder, tmp_path):
    first = process_bags([bag_folder / "a"], tmp_path / "out", topic=TOPIC, jobs=1, progress=None)
    again = process_bags([bag_folder / "a"], tmp_path / "out", topic=TOPIC, jobs=1, progress=None)
    forced = process_bags(
        [bag_folder / "a"], tmp_path / "out", topic=TOPIC, jobs=1, force=True, progress=None
    )
    assert [first[0].status, again[0].status, forced[0].status] == [
        "complete",
        "skipped",
        "complete",
    ]
    for args, message in (
        (
            [str(bag_folder / "a"), str(bag_folder / "b"), "--out", str(tmp_path / "x")],
            "--out takes one input bag",
        ),
        (
            [str(bag_folder / "a"), "--out-dir", str(tmp_path / "y"), "--jobs", "0"],
            "--jobs must be >= 1",
        ),
        ([str(tmp_path / "nothing"), "--out-dir", str(tmp_path / "z")], "not a bag"),
    ):
        done = subprocess.run(
            [f"{BIN}/dac_bag", *args, "--topic", TOPIC], capture_output=True, text=True, timeout=120
        )
        assert done.returncode == 2 and message in done.stderr, done.stderr


def test_a_dask_cluster_executor_gives_the_same_outputs(bag_folder, tmp_path):
    import distributed  # the [dask] extra, part of [test]: make test runs this

    with (
        distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True) as cluster,
        distributed.Client(cluster) as client,
    ):
        process_bags(
            [bag_folder / "a"],
            tmp_path / "dask",
            topic=TOPIC,
            executor=client.get_executor(),
            progress=None,
        )
    process_bags([bag_folder / "a"], tmp_path / "one", topic=TOPIC, jobs=1, progress=None)
    assert_same_outputs(tmp_path / "dask", tmp_path / "one", ["a"])


@pytest.mark.parametrize(
    "settings",
    [
        {},
        {"prior.mode": "cold", "pipeline.rescue_alignment": True},
        {"prior.mode": "stream", "pipeline.rescue_alignment": False},
    ],
    ids=["defaults", "alignment-rescue", "stream-prior"],
)
def test_with_history_whole_bags_equal_the_one_process_run(bag_folder, tmp_path, settings):
    """The stream prior (the previous pair's motion) and the track rescue (the tracks seen so
    far) make a pair depend on all frames before it: with whole_bags the long bag is one unit
    even with two processes, and the outputs equal a one-process run's record for record.
    """
    from dac_ros.bags.batch import BagOutcome, _plan

    long = bag_folder / "sub" / "long"
    plan = (long, tmp_path / "x" / "long", BagOutcome(str(long), ""), TOPIC, settings)
    units = _plan(*plan, BagOptions(), False, None)
    assert [(u.warm_up, u.start, u.stop) for u in units] == [(0, 0, LONG)]
    one = process_bags([long], tmp_path / "one", settings, topic=TOPIC, jobs=1, progress=None)
    two = process_bags(
        [long], tmp_path / "two", settings, topic=TOPIC, jobs=2, whole_bags=True, progress=None
    )
    assert [o.status for o in one] == [o.status for o in two] == ["complete"]
    assert_same_outputs(tmp_path / "one", tmp_path / "two", ["long"])


def contract_breaks(messages) -> int:
    """Track ids seen again after a gap (one id, two tracks) and lengths that do not count on
    by one from the message before.
    """
    last: dict = {}
    breaks = 0
    for index, msg in enumerate(messages):
        for track, length in zip(msg["current_track_ids"], msg["current_track_lengths"]):
            if track in last:
                seen_at, seen_length = last[track]
                breaks += seen_at != index - 1 or seen_length + 1 != length
            last[track] = (index, length)
    return breaks


def test_with_history_a_cut_bag_replays_its_warm_up_and_joins_the_tracks(bag_folder, tmp_path):
    """With the defaults two processes cut the long bag: each later chunk matches the
    HISTORY_WARM_UP_FRAMES records before it in full, so its pairs are as good as a whole
    run's (correct matches against the truth within 1 %), and its tracks join the previous
    chunk's at the boundary: most ids go on, none is used by two tracks, lengths count on.
    """
    from dac_ros.bags.batch import HISTORY_WARM_UP_FRAMES, BagOutcome, _plan

    long = bag_folder / "sub" / "long"
    units = _plan(
        long,
        tmp_path / "x" / "long",
        BagOutcome(str(long), ""),
        TOPIC,
        {},
        BagOptions(),
        False,
        CHUNK,
    )
    assert [(u.warm_up, u.start, u.replay_history) for u in units] == [
        (max(0, start - HISTORY_WARM_UP_FRAMES), start, start > 0)
        for start in range(0, LONG, CHUNK)
    ]
    one = process_bags([long], tmp_path / "one", topic=TOPIC, jobs=1, progress=None)
    two = process_bags(
        [long], tmp_path / "two", topic=TOPIC, jobs=2, chunk_frames=CHUNK, progress=None
    )
    assert [o.status for o in one] == [o.status for o in two] == ["complete"]
    assert [(o.frames, o.pairs) for o in two] == [(LONG, LONG - 1)]
    whole, cut = (
        [
            dict(m)
            for topic, _, m in records(tmp_path / name / "long")
            if topic == "/correspondences"
        ]
        for name in ("one", "two")
    )
    assert [m["current_sequence"] for m in cut] == list(range(1, LONG))
    assert whole[: CHUNK - 1] == cut[: CHUNK - 1]  # the first chunk is the whole run's start
    frames = astronaut_sequence(7, seed=2)
    positions = list(ping_pong(range(7), LONG))

    def correct(messages):
        total = 0
        for m in messages:
            xy1 = np.column_stack(
                [np.frombuffer(m[k][2], m[k][0]) for k in ("previous_x", "previous_y")]
            )
            xy2 = np.column_stack(
                [np.frombuffer(m[k][2], m[k][0]) for k in ("current_x", "current_y")]
            )
            i = np.frombuffer(m["match_previous"][2], m["match_previous"][0])
            j = np.frombuffer(m["match_current"][2], m["match_current"][0])
            a, b = positions[m["previous_sequence"]], positions[m["current_sequence"]]
            if b == a + 1:
                total += int(frames.correct(a, xy1[i], xy2[j]).sum())
            else:
                total += int(frames.correct(b, xy2[j], xy1[i]).sum())
        return total

    assert correct(cut) >= 0.99 * correct(whole)
    ids = [
        {
            key: np.frombuffer(m[key][2], m[key][0])
            for key in ("previous_track_ids", "current_track_ids", "current_track_lengths")
        }
        for m in cut
    ]
    assert contract_breaks(ids) == 0
    for start in range(CHUNK, LONG, CHUNK):  # message start - 1 ends at record start
        went_on = np.isin(ids[start - 1]["current_track_ids"], ids[start - 2]["current_track_ids"])
        assert went_on.mean() >= 0.5, (start, went_on.mean())


def test_output_names_mirror_the_input_layout_and_never_collide(tmp_path):
    from dac_ros.bags.batch import output_names

    assert output_names([tmp_path / "x" / "cam"]) == ["cam"]
    dup = [tmp_path / "dup" / part / "cam" for part in ("p/q/r", "s/q/r", "a", "b")]
    assert output_names(dup) == ["p/q/r/cam", "s/q/r/cam", "a/cam", "b/cam"]
    # a pure function of the paths: the same bag gets the same name in any order
    assert output_names(dup[::-1]) == ["b/cam", "a/cam", "s/q/r/cam", "p/q/r/cam"]
    rng = np.random.default_rng(4)
    for _ in range(300):  # random trees of short, repeating folder names
        bags = {
            tmp_path.joinpath(*rng.choice(["a", "b", "cam"], int(rng.integers(1, 5))))
            for _ in range(int(rng.integers(1, 8)))
        }
        bags = sorted(b for b in bags if not any(o in b.parents for o in bags))
        names = output_names(bags)
        assert len(set(names)) == len(bags)
        assert all(Path(name).name == bag.name for name, bag in zip(names, bags))
    ros1 = tmp_path / "r"
    (ros1 / "run").mkdir(parents=True)
    (ros1 / "run.bag").write_bytes(b"")
    with pytest.raises(BagError, match="would both be written to run"):
        output_names([ros1 / "run", ros1 / "run.bag"])
    with pytest.raises(BagError, match="would lie inside the output of"):
        output_names([tmp_path / "x", tmp_path / "x" / "inner"])


def test_bags_of_one_name_get_distinct_outputs_and_table_rows(tmp_path):
    from dac_ros.bags.batch import summary_table

    frames = astronaut_sequence(3, seed=2).frames
    layout = ("p/q/r/cam", "s/q/r/cam", "a/cam", "b/cam")
    for k, name in enumerate(layout):
        write_image_bag(tmp_path / "dup" / name, frames[k % 2 :][:2], topic=TOPIC)
    outcomes = process_bags(
        [tmp_path / "dup"], tmp_path / "out", topic=TOPIC, jobs=1, progress=None
    )
    assert sorted(o.name for o in outcomes) == sorted(layout)
    assert all(o.status == "complete" and o.pairs == 1 for o in outcomes)
    for outcome in outcomes:
        assert Path(outcome.output) == tmp_path / "out" / outcome.name
        assert Path(outcome.input).relative_to(tmp_path / "dup").as_posix() == outcome.name
        assert len(records(Path(outcome.output))) == 2
    rows = summary_table(outcomes).splitlines()[1:]
    assert sorted(row.split()[0] for row in rows) == sorted(layout)
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert sorted(row["name"] for row in summary) == sorted(layout)


def _alive(pid: int) -> bool:
    """Whether process pid runs (a zombie, waiting for a reaper, does not)."""
    try:
        with open(f"/proc/{pid}/stat") as stat:
            return stat.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_workers_die_with_a_sigkilled_parent(bag_folder, tmp_path):
    run = subprocess.Popen(
        [
            f"{BIN}/dac_bag",
            str(bag_folder),
            "--topic",
            TOPIC,
            "--out-dir",
            str(tmp_path / "out"),
            "--jobs",
            "2",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    children = f"/proc/{run.pid}/task/{run.pid}/children"
    workers = []
    try:
        deadline = time.monotonic() + 120
        while len(workers) < 2 and time.monotonic() < deadline:
            assert run.poll() is None
            with open(children) as listing:
                workers = [int(pid) for pid in listing.read().split()]
            time.sleep(0.02)
        assert len(workers) >= 2
    finally:
        run.kill()
        run.wait(timeout=30)
    deadline = time.monotonic() + 60
    while any(map(_alive, workers)) and time.monotonic() < deadline:
        time.sleep(0.05)
    orphans = [pid for pid in workers if _alive(pid)]
    for pid in orphans:
        os.kill(pid, signal.SIGKILL)
    assert not orphans


def test_parallel_run_is_quiet_and_counts_each_bags_own_seconds(bag_folder, tmp_path):
    one = process_bags([bag_folder], tmp_path / "one", topic=TOPIC, jobs=1, progress=None)
    done = subprocess.run(
        [
            f"{BIN}/dac_bag",
            str(bag_folder),
            "--topic",
            TOPIC,
            "--out-dir",
            str(tmp_path / "two"),
            "--jobs",
            "2",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0 and "Traceback" not in done.stderr, done.stderr
    two = json.loads((tmp_path / "two" / "summary.json").read_text())
    # a bag's seconds are its own work, not the parent's wait for it: never near 0 because
    # its units ran beside another bag's (one-sided, so a busy machine cannot fail it)
    for serial, parallel in zip(one, two):
        assert parallel["seconds"] > 0.2 * serial.seconds, (serial, parallel)


def test_one_thread_and_detection_ahead_write_the_same_bags(bag_folder, tmp_path, capsys):
    """dac_bag --threads 1 and 2 (the next frame detected in a worker process) write equal
    records, for one bag and for a folder of bags on one process, and through the resets of
    a frame of another size (its detection ahead no longer fits the threshold window).
    """
    from dac_ros.bags.cli import dac_bag_main

    frames = astronaut_sequence(7, seed=2).frames
    with_bad = tmp_path / "with_bad"
    broken = list(ping_pong(frames, 14))
    broken[5] = np.ascontiguousarray(broken[5][:, :200])  # other size: resets before and after
    write_image_bag(with_bad, broken, topic=TOPIC)
    for threads in (1, 2):
        out = tmp_path / f"one_{threads}"
        assert (
            dac_bag_main(
                [
                    str(bag_folder / "sub" / "long"),
                    "--topic",
                    TOPIC,
                    "--out",
                    str(out),
                    "--threads",
                    str(threads),
                ]
            )
            == 0
        )
        for bags, folder in (([bag_folder], "dir"), ([with_bad], "bad")):
            outcomes = process_bags(
                bags,
                tmp_path / f"{folder}_{threads}",
                topic=TOPIC,
                options=BagOptions(threads=threads),
                jobs=1,
                progress=None,
            )
            assert {o.status for o in outcomes} == {"complete"}
    assert records(tmp_path / "one_1") == records(tmp_path / "one_2")
    assert len(records(tmp_path / "one_1")) == 2 * (LONG - 1)
    assert_same_outputs(tmp_path / "dir_1", tmp_path / "dir_2", ["a", "b", "c", "sub/long"])
    assert_same_outputs(tmp_path / "bad_1", tmp_path / "bad_2", ["with_bad"])
    summary = json.loads((tmp_path / "bad_2" / "summary.json").read_text())
    assert summary[0]["pairs"] == 14 - 1 - 2
    with pytest.raises(SystemExit) as refused:
        dac_bag_main(
            [str(with_bad), "--topic", TOPIC, "--out", str(tmp_path / "x"), "--threads", "-1"]
        )
    assert refused.value.code == 2 and "--threads must be >= 0" in capsys.readouterr().err


def test_progress_lines_give_each_bags_own_rate_and_none_for_a_failure():
    import io
    from types import SimpleNamespace

    from dac_ros.bags.batch import BagOutcome, _BatchProgress

    def units(*sizes):
        return [SimpleNamespace(start=0, stop=size) for size in sizes]

    plans = [(0, units(40)), (1, units(30)), (2, units(200, 100))]
    stream = io.StringIO()
    line = _BatchProgress(plans, stream)
    outcomes = [
        BagOutcome("in/a", "out/a", "a", "complete", 40, 39, seconds=1.5),
        BagOutcome("in/b", "out/b", "b", "failed", 0, 0, error="cannot read it"),
        BagOutcome("in/c", "out/c", "c", "complete", 300, 299, seconds=10.0),
    ]
    for (_, planned), outcome in zip(plans, outcomes, strict=True):
        line.bag_done(outcome, planned)
    a, b, c = stream.getvalue().splitlines()
    assert a.startswith("dac_bag: [1/3] a: complete, 40 frames, 39 pairs in 1.5 s (26.7 frames/s)")
    assert "; ETA " in a
    assert b.startswith("dac_bag: [2/3] b: failed (cannot read it); ETA ") and "frames/s" not in b
    assert c == "dac_bag: [3/3] c: complete, 300 frames, 299 pairs in 10.0 s (30.0 frames/s)"


def _dask(*args: str, log: Path) -> subprocess.Popen:
    """A ``dask`` command (scheduler or worker) in its own process, its output in ``log``."""
    with open(log, "w") as out:
        return subprocess.Popen([f"{BIN}/dask", *args], stdout=out, stderr=subprocess.STDOUT)


def test_dac_bag_on_a_dask_scheduler_survives_a_killed_worker(bag_folder, tmp_path):
    """dac_bag --scheduler against a real Dask scheduler and two workers, each its own process
    on localhost: one worker is killed (SIGKILL) while it runs a unit, the scheduler runs that
    unit again on the other, and every output is complete and equals a one-process run's.
    """
    import distributed

    address_file = tmp_path / "scheduler.json"
    common = ["--no-dashboard"]
    processes = [
        _dask(
            "scheduler",
            "--host",
            "127.0.0.1",
            "--port",
            "0",
            "--scheduler-file",
            str(address_file),
            *common,
            log=tmp_path / "scheduler.log",
        )
    ]
    try:
        deadline = time.monotonic() + 120
        while not address_file.exists() and time.monotonic() < deadline:
            assert processes[0].poll() is None, (tmp_path / "scheduler.log").read_text()
            time.sleep(0.05)
        for k in range(2):
            processes.append(
                _dask(
                    "worker",
                    "--scheduler-file",
                    str(address_file),
                    "--nthreads",
                    "1",
                    "--no-nanny",
                    *common,
                    log=tmp_path / f"worker{k}.log",
                )
            )
        with distributed.Client(scheduler_file=str(address_file), timeout=60) as client:
            client.wait_for_workers(2, timeout=120)
            pids = client.run(os.getpid)  # {worker address: pid}
            run = subprocess.Popen(
                [
                    f"{BIN}/dac_bag",
                    str(bag_folder),
                    "--topic",
                    TOPIC,
                    "--out-dir",
                    str(tmp_path / "dask"),
                    "--scheduler",
                    client.scheduler.address,
                ],
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
            )
            killed = None
            while killed is None and run.poll() is None:
                busy = [worker for worker, keys in client.processing().items() if keys]
                if busy:
                    killed = busy[0]
                    os.kill(pids[killed], signal.SIGKILL)
                time.sleep(0.01)
            stdout, stderr = run.communicate(timeout=600)
            assert killed is not None, "no unit ran on a worker"
            assert run.returncode == 0, stderr
            assert killed not in client.scheduler_info()["workers"]
    finally:
        for process in processes:
            process.kill()
            process.wait(timeout=30)
    summary = json.loads((tmp_path / "dask" / "summary.json").read_text())
    assert [row["status"] for row in summary] == ["complete"] * 4, stdout
    process_bags([bag_folder], tmp_path / "one", topic=TOPIC, jobs=1, progress=None)
    assert_same_outputs(tmp_path / "dask", tmp_path / "one", ["a", "b", "c", "sub/long"])


def test_dac_bag_scheduler_errors_name_the_problem(bag_folder, tmp_path):
    for args, message in (
        (["--out", str(tmp_path / "x"), "--scheduler", "tcp://127.0.0.1:1"], "needs --out-dir"),
        (
            ["--out-dir", str(tmp_path / "y"), "--scheduler", "tcp://127.0.0.1:1", "--jobs", "2"],
            "exclude each other",
        ),
    ):
        done = subprocess.run(
            [f"{BIN}/dac_bag", str(bag_folder / "a"), "--topic", TOPIC, *args],
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert done.returncode == 2 and message in done.stderr, done.stderr


def test_joined_tracks_keep_the_ids_of_mutual_nearest_features_and_start_the_others():
    """A replayed chunk's tracks at the boundary frame (record 9): the feature within 2 px
    of one of the previous chunk's takes its id and length; the one 5 px away and the one two
    of them are nearest to start there, past the ids born in that frame.
    """
    from dac_ros.bags.units import Tracks, joined_tracks
    from dac_ros.pipeline import TRACK_ID_STRIDE

    stride = np.uint64(TRACK_ID_STRIDE)
    u8, u4 = np.uint64, np.uint32
    previous = Tracks(
        9,
        np.zeros(0, u8),
        np.array([3 * stride + 1, 5 * stride + 2, 9 * stride + 3], u8),
        np.array([7, 5, 1], u4),
        np.array([[10.0, 10.0], [50.0, 50.0], [100.0, 100.0]]),
    )
    own_ids = np.array([8 * stride + 1, 9 * stride + 2, 6 * stride + 3, 9 * stride + 4], u8)
    own = Tracks(
        9,
        np.zeros(0, u8),
        own_ids,
        np.array([2, 1, 4, 1], u4),
        np.array([[11.5, 10.0], [55.0, 50.0], [100.2, 99.9], [100.9, 100.0]]),
    )
    later = Tracks(
        10,
        own_ids,
        np.array([own_ids[0], own_ids[2], 10 * stride + 3], u8),
        np.array([3, 5, 1], u4),
        np.zeros((3, 2)),
    )
    records = [(0, [], 0, 0, later)]
    ((_, _, _, _, joined),) = joined_tracks(records, previous, own, store=None)
    first_new = 9 * stride + np.uint64(3)
    assert joined.previous_ids.tolist() == [
        3 * stride + 1,
        first_new + np.uint64(2),
        9 * stride + 3,
        first_new + np.uint64(4),
    ]
    assert joined.ids.tolist() == [3 * stride + 1, 9 * stride + 3, 10 * stride + 3]
    assert joined.lengths.tolist() == [8, 2, 1]
    assert joined_tracks(records, previous, None, store=None) is records
