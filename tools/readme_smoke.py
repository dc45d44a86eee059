#!/usr/bin/env python3
"""README smoke test: every shell command of README.md, in order, on a fresh clone.

    python3 tools/readme_smoke.py [--with-make-test] [--skip-pip-install] [--keep]

The commands are read from the README's ```sh blocks, so the README stays true by
construction. Each must exit 0 and print no traceback. What the README's commands need is
made first in the clone: ``a.png``/``b.png`` and the bags ``recording/`` and
``recordings/``, from the package's synthetic camera sequence. Adapted, and said so:
- ``make test`` runs only with ``--with-make-test`` (it is the test suite itself);
- ``ros2 run`` lines are skipped: the pip path has no ``ros2`` (a colcon workspace has);
- optional arguments in ``[...]`` are left out, and ``more.bag`` (a ROS 1 bag the README only
  names) is dropped;
- ``dac_node`` runs in the background while the next block (``dac_param``) talks to it, then
  gets Ctrl-C and must exit 0;
- the pip install block runs in a venv of its own (``--skip-pip-install`` skips it).
Exit code 0 when every command passed; each failure is printed with its output's tail.
"""

from __future__ import annotations

import argparse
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
    """A README line as it can run here: optional ``[...]`` parts and ``more.bag`` dropped."""
    command = re.sub(r"\s*\[[^\]]*\]", "", command)
    return command.replace(" more.bag", "")


def make_inputs(clone: Path, python: str) -> None:
    """a.png, b.png, recording/ and recordings/{one,two}/ in the clone, as the README names."""
    script = (
        "import cv2, sys\n"
        "from pathlib import Path\n"
        "from dac_ros.testing import astronaut_sequence, write_image_bag\n"
        "root = Path(sys.argv[1])\n"
        "frames = astronaut_sequence(8, seed=1).frames\n"
        "cv2.imwrite(str(root / 'a.png'), frames[0]); cv2.imwrite(str(root / 'b.png'), frames[1])\n"
        "write_image_bag(root / 'recording', frames, topic='/camera/image_raw')\n"
        "for name in ('one', 'two'):\n"
        "    write_image_bag(root / 'recordings' / name, frames[:4], topic='/camera/image_raw')\n"
    )
    subprocess.run([python, "-c", script, str(clone)], check=True, cwd=clone)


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
    node = None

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
        if not (clone / ".venv").exists():
            failures.append("make demo did not set up .venv")
    finally:
        if node is not None:
            node.kill()
        if args.keep:
            print(f"clone kept in {clone}")
        else:
            shutil.rmtree(work, ignore_errors=True)
    print(f"{passed} commands passed, {len(failures)} failed")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
