"""dac_match on two image files: JSON contents, overlay, and the exit-2 errors."""

import json
import os
import subprocess
import sys

import cv2
import numpy as np
import pytest

from dac_ros.testing import astronaut_sequence

pytestmark = pytest.mark.child

DAC_MATCH = os.path.join(os.path.dirname(sys.executable), "dac_match")


@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    seq = astronaut_sequence(2, seed=3)
    folder = tmp_path_factory.mktemp("images")
    paths = [folder / "a.png", folder / "b.png"]
    for path, frame in zip(paths, seq.frames):
        cv2.imwrite(str(path), frame)
    return seq, paths


def run(*args, cwd):
    return subprocess.run(
        [DAC_MATCH, *map(str, args)], cwd=cwd, capture_output=True, text=True, timeout=120
    )


def test_two_images_give_a_complete_json_and_overlay(pair, tmp_path):
    seq, (a, b) = pair
    params = os.path.join(sys.prefix, "share", "dac_ros", "config", "dac.yaml")
    done = run(
        a,
        b,
        "--params",
        params,
        "--json",
        tmp_path / "out.json",
        "--overlay",
        tmp_path / "out.png",
        cwd=tmp_path,
    )
    assert done.returncode == 0, done.stderr
    result = json.loads((tmp_path / "out.json").read_text())
    assert set(result) >= {
        "keypoints1",
        "keypoints2",
        "matches",
        "occluded1",
        "occluded2",
        "epochs",
        "converged",
        "timings_ms",
    }
    k1, k2 = np.array(result["keypoints1"]), np.array(result["keypoints2"])
    m = np.array(result["matches"])
    assert k1.shape[1] == 2 and 200 <= len(k1) <= 1000 and m.shape[1] == 2
    assert not set(m[:, 0]) & set(result["occluded1"])
    correct = seq.correct(0, k1[m[:, 0]], k2[m[:, 1]])
    assert correct.mean() >= 0.9 and correct.sum() >= 180
    overlay = cv2.imread(str(tmp_path / "out.png"))
    assert overlay.shape[1:] == (640, 3) and 480 + 60 <= overlay.shape[0] <= 480 + 90  # legend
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
    assert garbage.returncode == 2 and "not a PNG, JPEG, BMP, PNM or TIFF file" in garbage.stderr
    bad_params = tmp_path / "bad.yaml"
    bad_params.write_text("dac_node:\n  ros__parameters:\n    susan:\n      mode: harris\n")
    invalid = run(a, b, "--params", bad_params, "--json", tmp_path / "x.json", cwd=tmp_path)
    assert invalid.returncode == 2 and "susan.mode='harris'" in invalid.stderr
    assert not (tmp_path / "x.json").exists()


def test_12_bit_pngs_are_scaled_as_the_node_scales_them(pair, tmp_path):
    _seq, (a, b) = pair
    deep = []
    for k, path in enumerate((a, b)):
        eight = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        deep.append(tmp_path / f"deep{k}.png")
        cv2.imwrite(str(deep[-1]), eight.astype(np.uint16) << 4)  # 12-bit data in 16-bit PNG
    done = run(*deep, "--json", tmp_path / "deep.json", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    plain = run(a, b, "--json", tmp_path / "plain.json", cwd=tmp_path)
    assert plain.returncode == 0, plain.stderr
    deep_result = json.loads((tmp_path / "deep.json").read_text())
    plain_result = json.loads((tmp_path / "plain.json").read_text())
    assert len(deep_result["keypoints1"]) > 200  # IMREAD_GRAYSCALE (/256) gave 0 features
    assert deep_result["matches"] == plain_result["matches"]


def test_output_paths_and_parameter_typos_are_refused_before_any_work(pair, tmp_path):
    _, (a, b) = pair
    missing = run(a, b, "--json", tmp_path / "nowhere" / "x.json", cwd=tmp_path)
    assert missing.returncode == 2
    assert (
        f"--json {tmp_path / 'nowhere' / 'x.json'}: folder {tmp_path / 'nowhere'} does not exist"
        in missing.stderr
    )
    odd = run(a, b, "--json", tmp_path / "x.json", "--overlay", tmp_path / "x.xyz", cwd=tmp_path)
    assert odd.returncode == 2 and "OpenCV cannot write that file type" in odd.stderr
    typo = tmp_path / "typo.yaml"
    typo.write_text(
        "/**:\n  ros__parameters:\n    dac:\n      alpha_inital: 0.2\n"
        "    max_rate: 5.0\n    qos_overrides:\n      /image:\n        subscription:\n"
        "          reliability: reliable\n"
    )
    refused = run(a, b, "--params", typo, "--json", tmp_path / "x.json", cwd=tmp_path)
    assert refused.returncode == 2
    assert (
        "unknown parameter 'dac.alpha_inital' (did you mean 'dac.alpha_initial'?)" in refused.stderr
    )  # node-only settings and QoS overrides are accepted silently
    assert not (tmp_path / "x.json").exists() and "Traceback" not in refused.stderr


def test_outputs_never_overwrite_inputs_bombs_and_folders_are_refused(pair, tmp_path):
    from dac_ros.testing import png_claiming

    _, (a, b) = pair
    before = a.read_bytes(), b.read_bytes()
    link = tmp_path / "link.png"
    link.symlink_to(b)
    for option, target in (("--json", a), ("--overlay", b), ("--overlay", link)):
        extra = () if option == "--json" else ("--json", tmp_path / "x.json")
        done = run(a, b, option, target, *extra, cwd=tmp_path)
        assert done.returncode == 2, done.stderr
        assert f"{option} {target} is the input file" in done.stderr
    same = run(a, b, "--json", tmp_path / "y.png", "--overlay", tmp_path / "y.png", cwd=tmp_path)
    assert same.returncode == 2 and "--json and --overlay name the same file" in same.stderr
    assert (a.read_bytes(), b.read_bytes()) == before
    assert not (tmp_path / "x.json").exists() and not (tmp_path / "y.png").exists()
    # a PNG bomb (16000 x 16000 RGB) is refused from its header; decoding it would take seconds
    bomb = tmp_path / "bomb.png"
    bomb.write_bytes(png_claiming(16000, 16000))
    refused = run(a, bomb, "--json", tmp_path / "x.json", cwd=tmp_path)
    assert refused.returncode == 2
    assert f"cannot read {bomb}: 16000x16000 is more than image.max_pixels=8847360" in (
        refused.stderr
    )
    folder = run(a, tmp_path, "--json", tmp_path / "x.json", cwd=tmp_path)
    assert folder.returncode == 2
    assert f"cannot read {tmp_path}: it is a folder, not an image file" in folder.stderr


def test_an_overlay_alone_needs_no_json(pair, tmp_path):
    _, (a, b) = pair
    done = run(a, b, "--overlay", tmp_path / "o.png", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert cv2.imread(str(tmp_path / "o.png")).shape[1:] == (640, 3)
    assert list(tmp_path.iterdir()) == [tmp_path / "o.png"] and " matches, " in done.stdout


def test_the_overlay_of_a_small_colour_pair_keeps_its_colour_hides_nothing_and_thins(tmp_path):
    from skimage.data import astronaut

    colour = cv2.resize(cv2.cvtColor(astronaut(), cv2.COLOR_RGB2BGR), (400, 300))
    moved = cv2.warpAffine(colour, np.float32([[1, 0, 4], [0, 1, 3]]), (400, 300))
    a, b = tmp_path / "a.png", tmp_path / "b.png"
    cv2.imwrite(str(a), colour)
    cv2.imwrite(str(b), moved)

    def overlay(*options):
        out = tmp_path / f"o{len(options)}.png"
        done = run(a, b, "--overlay", out, *options, cwd=tmp_path)
        assert done.returncode == 0, done.stderr
        return cv2.imread(str(out)), done.stdout

    every, _ = overlay("--arrow-spacing", "0")
    thinned, stdout = overlay()
    matches = int(stdout.split(" matches")[0].rsplit(" ", 1)[1])
    assert matches > 150
    image, band = thinned[:300], thinned[300:]
    assert 40 <= len(band) <= 60 and band[:, 250:].max() == 0  # the legend, under the image
    untouched = np.all(image == moved, axis=2)  # pixels no arrow or mark covers
    assert untouched.mean() > 0.5
    assert (
        np.abs(image[untouched].astype(int) - image[untouched].mean(axis=1, keepdims=True)).mean()
        > 5
    )
    green = (0, 220, 0)

    def arrow_pixels(canvas):
        return int(np.all(canvas[:300] == green, axis=2).sum())

    assert arrow_pixels(thinned) < 0.8 * arrow_pixels(every)
    refused = run(a, b, "--overlay", tmp_path / "x.png", "--arrow-spacing", "-1", cwd=tmp_path)
    assert refused.returncode == 2 and "--arrow-spacing must be >= 0, got -1.0" in refused.stderr
