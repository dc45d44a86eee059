"""dac_bag against hostile names and places: outputs never take the output folder's name, its
parent's or one of the tool's own files, no removal touches the output folder, the lock or an
input, nothing is written into an input, and the summary and PARTIAL.txt are whole or absent.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from dac_ros.bags import BagError
from dac_ros.bags.batch import output_names, process_bags
from dac_ros.bags.removal import remove_output
from dac_ros.testing import astronaut_sequence, write_image_bag, write_ros1_image_bag

pytestmark = pytest.mark.bags

BIN = os.path.dirname(sys.executable)
TOPIC = "/camera/image_raw"
HOSTILE_ROS1 = ("..bag", "summary.json.bag", ".dac_bag.lock.bag", "summary.csv.bag", "ok.bag")


@pytest.fixture(scope="module")
def frames():
    return astronaut_sequence(3, seed=2).frames


def tree(folder: Path) -> dict[str, bytes | None]:
    """Every path under ``folder`` with its bytes (None for a folder)."""
    return {
        path.relative_to(folder).as_posix(): None if path.is_dir() else path.read_bytes()
        for path in sorted(folder.rglob("*"))
    }


def test_ros1_bags_named_like_the_folder_or_its_files_keep_their_whole_name(frames, tmp_path):
    inputs, out = tmp_path / "in", tmp_path / "out"
    inputs.mkdir()
    for name in HOSTILE_ROS1:
        write_ros1_image_bag(inputs / name, frames)
    out.mkdir()
    (out / "user.txt").write_text("the user's own file\n")
    before = tree(inputs)
    names = output_names(sorted(inputs.iterdir()))
    assert sorted(names) == sorted(
        [".dac_bag.lock.bag", "..bag", "ok", "summary.csv.bag", "summary.json.bag"]
    )
    for force in (False, True):  # the second run replaces every output it wrote
        outcomes = process_bags([inputs], out, topic=TOPIC, jobs=1, force=force, progress=None)
        assert [(o.status, o.pairs) for o in outcomes] == [("complete", 2)] * len(HOSTILE_ROS1)
        assert not outcomes.summary_errors
        assert (out / "user.txt").read_text() == "the user's own file\n"
        rows = json.loads((out / "summary.json").read_text())
        assert sorted(row["name"] for row in rows) == sorted(names)
        assert (out / "summary.csv").read_text().count("\n") == 1 + len(HOSTILE_ROS1)
        for name in names:
            assert (out / name / "metadata.yaml").is_file(), name
    assert not (out / ".dac_bag.lock").exists()
    assert tree(inputs) == before


def test_names_no_ros1_suffix_can_save_are_refused_before_anything_is_written(frames, tmp_path):
    for name in ("summary.json", ".dac_bag.lock"):
        write_image_bag(tmp_path / "a" / name, frames[:2], topic=TOPIC)
        with pytest.raises(BagError, match="would be named"):
            output_names([tmp_path / "a" / name])
    (tmp_path / "b").mkdir()
    for name in ("cam", "cam.partial"):
        write_image_bag(tmp_path / "b" / name, frames[:2], topic=TOPIC)
    with pytest.raises(BagError, match=r"is where the output of .* is written first"):
        process_bags([tmp_path / "b"], tmp_path / "out", topic=TOPIC, jobs=1, progress=None)
    assert not (tmp_path / "out").exists()


def test_removal_refuses_the_output_folder_its_parents_the_lock_inputs_and_foreign_folders(
    tmp_path,
):
    out = tmp_path / "out"
    (out / "bag").mkdir(parents=True)
    (out / "bag" / "metadata.yaml").write_text("rosbag2_bagfile_information: {}\n")
    (out / ".dac_bag.lock").write_text("1\n")
    (out / "mine").mkdir()
    (out / "mine" / "thesis.tex").write_text("years of work\n")
    source = tmp_path / "input"
    source.mkdir()
    protected = (out, out / ".dac_bag.lock", source)
    before = tree(tmp_path)
    for path in (out / ".", out / "..", out, tmp_path, Path(str(out) + "/"), out / ".dac_bag.lock"):
        with pytest.raises(BagError, match="refusing to remove"):
            remove_output(path, protected)
    (out / "link").symlink_to(source)
    with pytest.raises(BagError, match="refusing to remove"):
        remove_output(out / "link", protected)  # a link resolving to an input
    (out / "link").unlink()
    with pytest.raises(BagError, match="not a bag"):
        remove_output(out / "mine", protected)
    assert tree(tmp_path) == before
    remove_output(out / "bag", protected)
    remove_output(out / "absent", protected)
    assert not (out / "bag").exists() and (out / "mine" / "thesis.tex").exists()


def test_out_dir_in_or_holding_the_input_is_refused_and_nothing_is_written(frames, tmp_path):
    data = tmp_path / "data"
    bag = write_image_bag(data / "cam", frames, topic=TOPIC)
    (tmp_path / "link").symlink_to(data)
    before = tree(data)
    for out_dir in (bag, tmp_path / "link", data, bag / "inner"):
        done = subprocess.run(
            [f"{BIN}/dac_bag", str(bag), "--topic", TOPIC, "--out-dir", str(out_dir)],
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert done.returncode == 2, (out_dir, done.stdout, done.stderr)
        assert "inputs are only read" in done.stderr, done.stderr
        assert tree(data) == before, out_dir


def test_out_that_would_replace_a_folder_that_is_not_a_bag_is_refused(frames, tmp_path):
    from dac_ros.bags import process_bag

    bag = write_image_bag(tmp_path / "in" / "cam", frames, topic=TOPIC)
    work = tmp_path / "work" / "here"
    work.mkdir(parents=True)
    (work / "notes.txt").write_text("keep\n")
    before = tree(tmp_path / "work")
    cwd = os.getcwd()
    os.chdir(work)
    try:
        for out in ("..", ".", str(work)):
            with pytest.raises((BagError, ValueError)):
                process_bag(bag, TOPIC, out, force=True, progress=None)
    finally:
        os.chdir(cwd)
    assert tree(tmp_path / "work") == before


FULL_DISK = """
disk=$1; listing=$2; fill=$3; shift 3
mount -t tmpfs -o size=$DISK_KB"k" tmpfs "$disk" || exit 99
if [ "$fill" = full ]; then cat /dev/zero > "$disk/filler" 2>/dev/null; fi
"$@"; status=$?
find "$disk" -printf '%P %s\\n' > "$listing"
for name in summary.json summary.csv; do
    [ -f "$disk/out/$name" ] && cp "$disk/out/$name" "$listing.$name"
done
exit $status
"""


def on_a_small_disk(tmp_path, kilobytes: int, fill: bool, argv):
    """Run ``argv`` with ``DISK`` in it standing for a tmpfs of ``kilobytes`` (in a mount
    namespace of its own, so nothing outlives the run), filled first if ``fill``; returns the
    process and ``{path under the disk: size}`` as the run left it.
    """
    disk, listing = tmp_path / "disk", tmp_path / "listing"
    disk.mkdir()
    argv = [str(a).replace("DISK", str(disk)) for a in argv]
    done = subprocess.run(
        ["unshare", "-m", "sh", "-c", FULL_DISK, "sh", disk, listing, "full" if fill else "-"]
        + argv,
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "DISK_KB": str(kilobytes)},
    )
    if done.returncode == 99:
        pytest.skip(f"cannot mount a tmpfs here: {done.stderr.strip()}")
    sizes = {}
    for line in listing.read_text().splitlines():
        name, _, size = line.rpartition(" ")
        if name and name != "filler":
            sizes[name] = int(size)
    return done, sizes


@pytest.fixture(scope="module")
def long_bag(frames, tmp_path_factory):
    frames = astronaut_sequence(7, seed=2).frames
    ping_pong = (frames + frames[-2:0:-1]) * 5
    return write_image_bag(tmp_path_factory.mktemp("long") / "cam", ping_pong, topic=TOPIC)


def test_a_disk_full_at_the_start_gives_an_error_and_leaves_no_lock(long_bag, tmp_path):
    subprocess.run([f"{BIN}/python", "-c", "import dac_ros.pipeline as p; p.warm_up()"], check=True)
    for where in (["--out", "DISK/out"], ["--out-dir", "DISK/out"]):
        run = tmp_path / where[0].strip("-")
        run.mkdir()
        done, sizes = on_a_small_disk(
            run, 64, True, [f"{BIN}/dac_bag", long_bag, "--topic", TOPIC, *where]
        )
        assert done.returncode == 2, (done.stdout, done.stderr)
        assert "Traceback" not in done.stderr and "lock file" in done.stderr, done.stderr
        assert not any(name.endswith("lock") for name in sizes), sizes


def test_a_disk_that_fills_during_a_run_leaves_no_empty_summary_or_note(long_bag, tmp_path):
    done, sizes = on_a_small_disk(
        tmp_path,
        160,
        False,
        [
            f"{BIN}/dac_bag",
            long_bag,
            "--topic",
            TOPIC,
            "--out-dir",
            "DISK/out",
            "--storage",
            "mcap",
            "--jobs",
            "1",
        ],
    )
    assert done.returncode == 1, (done.stdout, done.stderr)
    assert "Traceback" not in done.stderr
    written = {name for name in sizes if name.endswith(("PARTIAL.txt", "summary.json", ".csv"))}
    assert all(sizes[name] > 0 for name in written), sizes
    if (tmp_path / "listing.summary.json").exists():
        (row,) = json.loads((tmp_path / "listing.summary.json").read_text())
        assert row["status"] == "partial" and row["pairs"] > 0, row
        assert row["frames"] > row["pairs"] and row["seconds"] > 0, row
        assert "summary: " in done.stdout
    else:
        assert "cannot write the summary" in done.stderr and "summary: " not in done.stdout
