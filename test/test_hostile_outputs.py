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
from dac_ros.bags.outputs import remove_output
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
