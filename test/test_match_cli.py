"""dac_match on two image files: JSON contents, overlay, and the exit-2 errors."""

import json
import os
import subprocess
import sys

import cv2
import numpy as np
import pytest

from dac_ros.synthetic_sequence import make_sequence

DAC_MATCH = os.path.join(os.path.dirname(sys.executable), "dac_match")


@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    from skimage.data import astronaut

    seq = make_sequence(cv2.cvtColor(astronaut(), cv2.COLOR_RGB2GRAY), 2, seed=3)
    folder = tmp_path_factory.mktemp("images")
    paths = [folder / "a.png", folder / "b.png"]
    for path, frame in zip(paths, seq.frames):
        cv2.imwrite(str(path), frame)
    return seq, paths


def run(*args, cwd):
    return subprocess.run([DAC_MATCH, *map(str, args)], cwd=cwd, capture_output=True, text=True,
                          timeout=120)


def test_two_images_give_a_complete_json_and_overlay(pair, tmp_path):
    seq, (a, b) = pair
    params = os.path.join(sys.prefix, "share", "dac_ros", "config", "dac.yaml")
    done = run(a, b, "--params", params, "--json", tmp_path / "out.json",
               "--overlay", tmp_path / "out.png", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    result = json.loads((tmp_path / "out.json").read_text())
    assert set(result) >= {"keypoints1", "keypoints2", "matches", "occluded1", "occluded2",
                           "epochs", "converged", "timings_ms"}
    k1, k2 = np.array(result["keypoints1"]), np.array(result["keypoints2"])
    m = np.array(result["matches"])
    assert k1.shape[1] == 2 and 200 <= len(k1) <= 500 and m.shape[1] == 2
    assert not set(m[:, 0]) & set(result["occluded1"])
    correct = seq.correct(0, k1[m[:, 0]], k2[m[:, 1]])
    assert correct.mean() >= 0.9 and correct.sum() >= 180
    overlay = cv2.imread(str(tmp_path / "out.png"))
    assert overlay.shape == (480, 640, 3)
    assert f"{len(m)} matches" in done.stdout


def test_missing_file_and_size_mismatch_exit_2(pair, tmp_path):
    _, (a, b) = pair
    missing = run(a, tmp_path / "nope.png", "--json", tmp_path / "x.json", cwd=tmp_path)
    assert missing.returncode == 2 and "nope.png: no such file" in missing.stderr
    small = tmp_path / "small.png"
    cv2.imwrite(str(small), np.zeros((100, 120), np.uint8))
    mismatch = run(a, small, "--json", tmp_path / "x.json", cwd=tmp_path)
    assert mismatch.returncode == 2
    assert "images differ in size" in mismatch.stderr and "120x100" in mismatch.stderr
    text = tmp_path / "text.png"
    text.write_text("not an image")
    garbage = run(a, text, "--json", tmp_path / "x.json", cwd=tmp_path)
    assert garbage.returncode == 2 and "not an image OpenCV can decode" in garbage.stderr
    bad_params = tmp_path / "bad.yaml"
    bad_params.write_text("dac_node:\n  ros__parameters:\n    susan:\n      mode: harris\n")
    invalid = run(a, b, "--params", bad_params, "--json", tmp_path / "x.json", cwd=tmp_path)
    assert invalid.returncode == 2 and "susan.mode='harris'" in invalid.stderr
    assert not (tmp_path / "x.json").exists()
