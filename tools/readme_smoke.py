#!/usr/bin/env python3
"""README smoke test: every shell command of README.md, in order, on a fresh clone.

    python3 tools/readme_smoke.py [--with-make-test] [--skip-pip-install] [--keep]

The commands are read from the README's ```sh blocks, so the README stays true by
construction. Each must exit 0 and print no traceback. What the README's commands need and
do not make themselves is made first in the clone: ``a.png`` and ``b.png`` (two photos for
``dac_match``), from the package's synthetic camera sequence. Adapted, and said so:
- ``make test`` runs only with ``--with-make-test`` (it is the test suite itself);
- ``ros2 run`` lines are skipped: the pip path has no ``ros2`` (a colcon workspace has);
- ``dac_node`` runs in the background while the next block talks to it, then gets Ctrl-C
  and must exit 0. A node started with the IMU on also gets a listener on
  ``/correspondences`` meanwhile: every pair must carry the camera model and normalised
  keypoints (the bag's camera_info reached the node), and the node's summary must count
  pairs the gyro predicted (its IMU did);
- the pip install block runs in a venv of its own (``--skip-pip-install`` skips it).
Exit code 0 when every command passed; each failure is printed with its output's tail.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def sh_blocks(readme: str) -> list[list[str]]:
    """The command lines of each ```sh block, comments and blank lines left out."""
    blocks = re.findall(r"^```sh\n(.*?)^```", readme, flags=re.S | re.M)
    return [
        [
            line.split("  #")[0].strip()
            for line in block.splitlines()
            if line.strip() and not line.lstrip().startswith("#")
        ]
        for block in blocks
    ]


def adapt(command: str) -> str:
    """A README line as it can run here: optional ``[...]`` parts dropped."""
    return re.sub(r"\s*\[[^\]]*\]", "", command)


def make_inputs(clone: Path, python: str) -> None:
    """a.png and b.png in the clone, as the README's dac_match example names them."""
    script = (
        "import cv2, sys\n"
        "from pathlib import Path\n"
        "from dac_ros.testing import astronaut_sequence\n"
        "root = Path(sys.argv[1])\n"
        "frames = astronaut_sequence(2, seed=1).frames\n"
        "cv2.imwrite(str(root / 'a.png'), frames[0]); cv2.imwrite(str(root / 'b.png'), frames[1])\n"
    )
    subprocess.run([python, "-c", script, str(clone)], check=True, cwd=clone)


#: Listens on /correspondences until SIGINT, then prints per message (camera_model, keypoints,
#: normalised keypoints) as JSON; prints "ready" once the node's publisher is matched.
COLLECTOR = """
import json, signal, rclpy
from rclpy.signals import SignalHandlerOptions
from dac_ros.msg import Correspondences
rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
node = rclpy.create_node("readme_smoke_listener")
seen, stop = [], []
sub = node.create_subscription(
    Correspondences, "/correspondences",
    lambda m: seen.append((m.camera_model, len(m.current_x), len(m.current_normalized_x))), 50)
signal.signal(signal.SIGINT, lambda *_: stop.append(1))
ready = False
while not stop:
    rclpy.spin_once(node, timeout_sec=0.1)
    if not ready and sub.get_publisher_count() > 0:
        print("ready", flush=True)
        ready = True
print(json.dumps(seen), flush=True)
"""


def check_sensors_reached_the_node(listener_output: str, node_output: str) -> tuple[bool, str]:
    """Whether every pair heard carried the camera model and normalised keypoints, and the
    node's summary counts pairs predicted by the gyro.
    """
    try:
        seen = json.loads(listener_output.strip().splitlines()[-1])
    except (IndexError, ValueError):
        return False, "the listener printed no list of pairs"
    gyro = re.search(r"gyro: (\d+) pairs predicted", node_output)
    ok = (
        len(seen) >= 5
        and all(model == "plumb_bob" and n == normalised > 0 for model, n, normalised in seen)
        and gyro is not None
        and int(gyro.group(1)) >= 1
    )
    said = f"{len(seen)} pairs heard, camera models {sorted({m for m, _, _ in seen})}, "
    said += f"normalised keypoints in {sum(n == k > 0 for _, k, n in seen)}; "
    said += gyro.group(0) if gyro else "no gyro count in the node's summary"
    return ok, said


def run(command: str, cwd: Path, env: dict, timeout: float = 1800) -> tuple[bool, str]:
    done = subprocess.run(
        ["bash", "-c", command], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout
    )
    output = done.stdout + done.stderr
    return done.returncode == 0 and "Traceback" not in output, output


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--with-make-test", action="store_true")
    parser.add_argument("--skip-pip-install", action="store_true")
    parser.add_argument("--keep", action="store_true", help="keep the clone")
    args = parser.parse_args(argv)
    work = Path(tempfile.mkdtemp(prefix="dac_ros_readme."))
    clone = work / "clone"
    subprocess.run(["git", "clone", "-q", str(REPO), str(clone)], check=True)
    venv_bin = clone / ".venv" / "bin"
    env = dict(os.environ, ROS_DOMAIN_ID=os.environ.get("ROS_DOMAIN_ID", "87"))
    env.pop("VIRTUAL_ENV", None)
    failures, passed = [], 0
    node = listener = None

    def report(command, ok, output):
        nonlocal passed
        print(f"{'ok  ' if ok else 'FAIL'} {command}", flush=True)
        if ok:
            passed += 1
        else:
            failures.append(command)
            print("     " + "\n     ".join(output.strip().splitlines()[-15:]), flush=True)

    try:
        blocks = sh_blocks((clone / "README.md").read_text())
        for block in blocks:
            if block[0].startswith("python3 -m venv"):
                if args.skip_pip_install:
                    print("skip the pip install block (--skip-pip-install)")
                    continue
                script = " && ".join(
                    [
                        "cd " + str(work),
                        "cp -r clone pip_clone",
                        "cd pip_clone",
                        *block,
                        "dac_node --help > /dev/null",
                    ]
                )
                report("(pip install block, in a venv of its own)", *run(script, work, env))
                continue
            for line in block:
                command = adapt(line)
                if command.startswith("ros2 "):
                    print(f"skip {command} (no ros2 on the pip path)")
                    continue
                if command == "make test" and not args.with_make_test:
                    print("skip make test (--with-make-test runs it)")
                    continue
                if command.startswith("make "):
                    report(command, *run(command, clone, env))
                    if command == "make demo" or command == "make test":
                        make_inputs(clone, str(venv_bin / "python"))
                    continue
                path_env = dict(env, PATH=f"{venv_bin}:{env['PATH']}")
                if command.startswith("dac_node") and "--help" not in command:
                    node = subprocess.Popen(
                        ["bash", "-c", "exec " + command],
                        cwd=clone,
                        env=path_env,
                        stdout=subprocess.PIPE,
                        stderr=subprocess.STDOUT,
                        text=True,
                    )
                    deadline = time.monotonic() + 120
                    lines = []
                    while time.monotonic() < deadline and node.poll() is None:
                        lines.append(node.stdout.readline())
                        if "listening on" in lines[-1]:
                            break
                    if node.poll() is not None or "listening on" not in lines[-1]:
                        report(command, False, "".join(lines) + node.stdout.read())
                        node = None
                    elif "imu.enabled:=true" in command:
                        listener = subprocess.Popen(
                            [str(venv_bin / "python"), "-P", "-c", COLLECTOR],  # -P: no source dir
                            cwd=clone,
                            env=path_env,
                            stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT,
                            text=True,
                        )
                        first = listener.stdout.readline()  # "ready", or why not
                        if first.strip() != "ready":
                            report("listener on /correspondences", False, first)
                    continue
                report(command, *run(command, clone, path_env))
            if node is not None and not any(line.startswith("dac_node") for line in block):
                node.send_signal(signal.SIGINT)  # after the block that used it
                output, _ = node.communicate(timeout=60)
                report(
                    "dac_node (Ctrl-C after the next block)",
                    node.returncode == 0 and "Traceback" not in output,
                    output,
                )
                node = None
                if listener is not None:
                    listener.send_signal(signal.SIGINT)
                    heard, _ = listener.communicate(timeout=60)
                    ok, said = check_sensors_reached_the_node(heard, output)
                    report(f"camera_info and IMU reached the node ({said})", ok, heard + output)
                    listener = None
        if not (clone / ".venv").exists():
            failures.append("make demo did not set up .venv")
    finally:
        for process in (node, listener):
            if process is not None:
                process.kill()
        if args.keep:
            print(f"clone kept in {clone}")
        else:
            shutil.rmtree(work, ignore_errors=True)
    print(f"{passed} commands passed, {len(failures)} failed")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
