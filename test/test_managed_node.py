"""dac_lifecycle_node's lifecycle and dac_node's /diagnostics, checked over DDS by a separate
process that knows only the ROS message types (test/ros_checks/check_managed_node.py).
"""

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from dac_ros.diagnostics import DROP_WARN

pytestmark = pytest.mark.dds

CHECKER = Path(__file__).parent / "ros_checks" / "check_managed_node.py"
NAMESPACE = "/managed_test"
NODE = f"{NAMESPACE}/dac_node"


def run_check(
    scenario: str, executable: str, parameters: dict, tmp_path, process_output, exits=False
):
    """Start the node process, run the checker against it, stop the node with SIGINT (or,
    ``exits``, check that it ended by itself with exit code 0); (what the checker saw, the
    node's output).
    """
    node_exe = os.path.join(os.path.dirname(sys.executable), executable)
    arguments = [
        node_exe,
        "--ros-args",
        "-r",
        f"__ns:={NAMESPACE}",
        "-p",
        f"qos_overrides.{NAMESPACE}/image.subscription.reliability:=reliable",
    ]
    for name, value in parameters.items():
        arguments += ["-p", f"{name}:={value}"]
    node = subprocess.Popen(
        arguments, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )
    output = process_output(node)
    try:
        checker = subprocess.run(
            [sys.executable, str(CHECKER), scenario, NODE],
            capture_output=True,
            text=True,
            timeout=600,
            cwd=tmp_path,
        )
    finally:
        if not exits:
            node.send_signal(signal.SIGINT)
        text = output.finish(timeout=60)
    assert checker.returncode == 0, checker.stderr + "\n--- node:\n" + text
    if exits:
        assert node.returncode == 0, text
    seen = json.loads(checker.stdout.strip().splitlines()[-1])
    assert seen["modules_of_dac_ros"] == [], "the checker must know the ROS types only"
    return seen, text


def test_lifecycle_transitions_over_dds(tmp_path, process_output):
    seen, text = run_check(
        "lifecycle",
        "dac_lifecycle_node",
        {"diagnostics_period": 0.2, "stats_period": 0.0},
        tmp_path,
        process_output,
        exits=True,
    )
    assert seen["states"] == [
        "unconfigured",
        "unconfigured",  # activate before configure: refused, said in words
        "inactive",
        "active",
        "inactive",
        "active",
        "inactive",
        "unconfigured",
    ], seen["states"]
    assert not seen["activate_unconfigured"]
    assert (
        "cannot activate a node that is unconfigured (configure it first); from "
        "unconfigured: configure, shutdown" in text
    )
    assert "No transition matching" not in text
    assert "shut down: finalized, exiting" in text
    assert all(
        seen[key]
        for key in (
            "configure",
            "activate_first",
            "deactivate_first",
            "activate_second",
            "deactivate_second",
            "cleanup",
            "shutdown",
        )
    )
    assert seen["subscribers_while_inactive"] == 0
    assert seen["inactive_status"]["level"] == 0
    # Pairs: frames 1-4 against their predecessors, then 8 and 9; frame 7, the first after
    # the gap, is matched with nothing (5 and 6 went out while inactive: never received).
    stamps = [tuple(m["stamp"]) for m in seen["markers"]]
    expected = [(100 + k // 10, (k % 10) * 100_000_000) for k in (1, 2, 3, 4, 8, 9)]
    assert stamps == expected, seen["markers"]
    for marker in seen["markers"]:  # each a pair of consecutive frames: 3 px to the left
        assert marker["matches"] >= 50 and abs(marker["dx"] + 3) < 0.5, marker
        assert abs(marker["dy"]) < 0.5, marker
    assert "unconfigured; waiting for lifecycle transitions" in text
    assert "deactivated (unsubscribed, matcher reset)" in text
    assert "Traceback" not in text


def test_diagnostics_over_dds_silent_running_rejected_and_overloaded(tmp_path, process_output):
    seen, text = run_check(
        "diagnostics",
        "dac_node",
        {"diagnostics_period": 0.2, "no_image_warning": 1.0, "stats_period": 0.0},
        tmp_path,
        process_output,
    )
    silent = seen["silent"]
    assert silent["name"] == "dac_node: feature matching"
    assert silent["hardware_id"] == f"{NAMESPACE}/image"
    assert silent["level"] == 2 and silent["message"].startswith("no image for ")
    running = seen["running"]
    assert running["level"] == 0, running
    assert int(running["values"]["pairs (since start)"]) >= 1
    assert float(running["values"]["latency p50 (ms)"]) > 0
    assert running["values"]["input topic"] == f"{NAMESPACE}/image"
    rejected = seen["rejected"]
    assert rejected["level"] == 1 and "1 frame rejected (undecodable)" in rejected["message"]
    assert rejected["values"]["rejected (since start)"] == "1"
    overload = seen["overload"]
    assert overload["level"] == 1 and "% of the frames dropped or lost" in overload["message"]
    # Dropped by the node's keep-latest slot, or lost in transport (the publisher's history
    # overwritten first): which of the two, and how many by the first WARN (the status is
    # read at the first diagnostics tick past the threshold), depend on the machine's load;
    # the WARN's own figures must agree with its level: more than DROP_WARN of the window.
    values = overload["values"]
    assert int(values["dropped (since start)"]) + int(values["lost (since start)"]) >= 1
    assert float(values["dropped or lost (window, %)"]) > 100 * DROP_WARN
    assert "Traceback" not in text


def test_a_configure_refused_late_leaves_nothing_listening(ros_context, capfd):
    """The live view listened on after a refused configure (an IMU quaternion that is not
    unit length was read after it started), so every later configure failed with "Address
    already in use" from the node's own server.
    """
    import socket

    from rclpy.lifecycle import TransitionCallbackReturn
    from rclpy.parameter import Parameter

    from dac_ros.node import DacLifecycleNode

    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]

    def lifecycle_node(**imu):
        settings = {"stats_period": 0.0, "live_view.enabled": True, "live_view.port": port}
        return DacLifecycleNode(
            context=ros_context,
            namespace="late_refusal",
            parameter_overrides=[Parameter(k, value=v) for k, v in {**settings, **imu}.items()],
        )

    node = lifecycle_node(**{"imu.enabled": True, "imu.camera_from_imu.x": 0.5})
    try:
        for _ in range(2):
            assert node.trigger_configure() == TransitionCallbackReturn.FAILURE
            assert getattr(node, "live_view", None) is None
            with socket.socket() as free:  # nothing of the node's listens there
                free.bind(("127.0.0.1", port))
    finally:
        node.stop(summary=False)
        node.destroy_node()
    log = capfd.readouterr().err
    assert log.count("camera_from_imu must be a unit quaternion") == 2, log
    assert "Address already in use" not in log
    node = lifecycle_node()  # the port is the node's again
    try:
        assert node.trigger_configure() == TransitionCallbackReturn.SUCCESS
        assert node.live_view is not None and node.live_view.url.endswith(f":{port}")
    finally:
        node.stop(summary=False)
        node.destroy_node()
