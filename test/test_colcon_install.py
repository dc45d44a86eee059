"""The colcon install path: `colcon build` (plain and --symlink-install) with the pip venv as
underlay.
"""

import os
import shutil
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

PACKAGE_ROOT = Path(__file__).resolve().parents[1]
SOURCES = ["package.xml", "CMakeLists.txt", "setup.py", "msg", "dac_ros", "config", "scripts"]

ROUND_TRIP = textwrap.dedent("""
    import sys, time
    import dac_ros, dac_ros.msg
    assert dac_ros.__file__.startswith(sys.argv[1]), dac_ros.__file__
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from dac_ros.msg import OcclusionMaps
    rclpy.init()
    node = rclpy.create_node("colcon_round_trip")
    got = []
    node.create_subscription(OcclusionMaps, "colcon_maps", got.append, 10)
    pub = node.create_publisher(OcclusionMaps, "colcon_maps", 10)
    sent = OcclusionMaps(previous_state=[0, 1, 2], previous_winner=[-1, 4, 7])
    deadline = time.monotonic() + 20
    while not got and time.monotonic() < deadline:
        pub.publish(sent)
        rclpy.spin_once(node, timeout_sec=0.1)
    assert got and got[0] == sent, got
    print("ROUND_TRIP_OK")
""")


# `colcon test` runs this suite; there the colcon tests would build the workspace from inside
# its own test run.
pytestmark = pytest.mark.skipif(
    bool(os.environ.get("DAC_ROS_INSIDE_COLCON_TEST")), reason="inside colcon test"
)


def colcon_build(workspace: Path, *extra: str, testing: bool = False) -> Path:
    src = workspace / "src" / "dac_ros"
    src.mkdir(parents=True)
    for name in SOURCES + (["test", "pytest.ini"] if testing else []):
        path = PACKAGE_ROOT / name
        if path.is_dir():
            shutil.copytree(path, src / name, ignore=shutil.ignore_patterns("__pycache__", "msg"))
        elif path.exists():
            shutil.copy2(path, src / name)
    shutil.copytree(PACKAGE_ROOT / "msg", src / "msg", dirs_exist_ok=True)
    env = dict(os.environ, AMENT_PREFIX_PATH=sys.prefix, CMAKE_PREFIX_PATH=sys.prefix)
    colcon = Path(sys.executable).with_name("colcon")
    result = subprocess.run(
        [
            str(colcon),
            "build",
            "--event-handlers",
            "console_cohesion-",
            "--cmake-args",
            f"-DBUILD_TESTING={'ON' if testing else 'OFF'}",
            f"-DPython3_EXECUTABLE={sys.executable}",
            *extra,
        ],
        cwd=workspace,
        env=env,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert result.returncode == 0, result.stdout[-4000:] + result.stderr[-4000:]
    return workspace / "install" / "dac_ros"


@pytest.mark.colcon
@pytest.mark.slow
@pytest.mark.parametrize("symlink", [False, True], ids=["plain", "symlink-install"])
def test_colcon_build_installs_messages_python_package_and_entry_points(
    tmp_path, symlink, process_output
):
    prefix = colcon_build(tmp_path, *(["--symlink-install"] if symlink else []))
    site = (
        prefix
        / "lib"
        / f"python{sys.version_info.major}.{sys.version_info.minor}"
        / "site-packages"
    )
    assert (site / "dac_ros" / "msg" / "_correspondences.py").exists()
    assert (site / "dac_ros" / "image_codec.py").exists()
    init = (site / "dac_ros" / "__init__.py").read_text()
    assert "__version__" in init, "our __init__.py must win over the generator's empty one"
    assert (prefix / "share" / "dac_ros" / "package.xml").exists()
    assert (prefix / "share" / "ament_index" / "resource_index" / "packages" / "dac_ros").exists()
    for script in sorted((PACKAGE_ROOT / "scripts").glob("dac_*")):
        installed = prefix / "lib" / "dac_ros" / script.name
        assert installed.exists() and os.access(installed, os.X_OK), installed

    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(site), env.get("PYTHONPATH", "")])
    env["LD_LIBRARY_PATH"] = os.pathsep.join([str(prefix / "lib"), env.get("LD_LIBRARY_PATH", "")])
    env["AMENT_PREFIX_PATH"] = os.pathsep.join([str(prefix), sys.prefix])
    result = subprocess.run(
        [sys.executable, "-c", ROUND_TRIP, str(site)],
        env=env,
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert "ROUND_TRIP_OK" in result.stdout, result.stdout + result.stderr
    # the install step (DAC_ROS_WARM_UP, on by default) filled the kernels' cache
    cached = subprocess.run(
        [sys.executable, "-c", "from dac_ros.kernel_cache import *; print(uncached_kernels())"],
        env=env,
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert cached.stdout.strip() == "[]", cached.stdout + cached.stderr
    # What `ros2 run dac_ros dac_match` would start: the installed entry script, with the
    # workspace's Python package (not the venv's) on the path.
    script = prefix / "lib" / "dac_ros" / "dac_match"
    run = subprocess.run(
        [sys.executable, str(script), "--help"],
        env=env,
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert run.returncode == 0 and "usage: dac_match" in run.stdout, run.stderr
    node = subprocess.Popen(
        [
            sys.executable,
            str(prefix / "lib" / "dac_ros" / "dac_node"),
            "--ros-args",
            "-r",
            "image:=/colcon/image_raw",
            "--params-file",
            str(prefix / "share" / "dac_ros" / "config" / "dac.yaml"),
        ],
        env=env,
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    output = process_output(node)
    try:
        assert output.wait_for("listening on /colcon/image_raw", timeout=120), output.text()
    finally:
        node.send_signal(signal.SIGINT)
    text = output.finish()
    assert node.returncode == 0, text
    assert "compiling" not in text, text  # the install step compiled the kernels


@pytest.mark.colcon
@pytest.mark.slow
def test_colcon_test_runs_the_pytest_suite(tmp_path):
    colcon_build(tmp_path, testing=True)
    colcon = Path(sys.executable).with_name("colcon")
    # The README's colcon set-up with the pip venv as the only ROS; a fast part of the suite.
    env = dict(
        os.environ,
        AMENT_PREFIX_PATH=sys.prefix,
        CMAKE_PREFIX_PATH=sys.prefix,
        PYTEST_ADDOPTS="-k test_image_codec -p no:cacheprovider",
    )
    done = subprocess.run(
        [
            str(colcon),
            "test",
            "--packages-select",
            "dac_ros",
            "--event-handlers",
            "console_cohesion-",
        ],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    report = subprocess.run(
        [str(colcon), "test-result", "--all", "--verbose"],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert report.returncode == 0, report.stdout + report.stderr
    summary = report.stdout.strip().splitlines()[-1]
    tests = int(summary.split("Summary: ")[1].split(" tests")[0])
    assert tests > 100 and "0 errors, 0 failures" in summary, report.stdout
