"""Shared test set-up: an own ROS domain per test run, localhost-only discovery, rclpy helpers."""

import importlib.util
import os
import threading
import time

import pytest
from hypothesis import HealthCheck, settings

# Property-based tests (test_fuzz_core.py) are deterministic: derandomised, no example
# database, no per-example deadline (a busy machine must not fail them). "kernel-checks" is
# for the child runs without the JIT or with bounds checking, where each example is slower.
for _name, _examples in (("dac_ros", 60), ("kernel-checks", 12)):
    settings.register_profile(
        _name,
        derandomize=True,
        database=None,
        deadline=None,
        max_examples=_examples,
        print_blob=True,
        suppress_health_check=[HealthCheck.too_slow],
    )
settings.load_profile(os.environ.get("DAC_ROS_HYPOTHESIS_PROFILE", "dac_ros"))

# Must be set before rclpy is initialised anywhere in this process (and inherited by the
# processes the tests start): parallel test runs on one machine never hear each other.
os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 100))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")

#: Test modules that import ROS 2 where they start; without rclpy (make test-core's venv)
#: they are not collected, and the tests marked ``ros`` are deselected.
ROS_TEST_MODULES = [
    "test_gyro_node.py",
    "test_live_view.py",
    "test_managed_node.py",
    "test_node.py",
    "test_private_apis.py",
]
if importlib.util.find_spec("rclpy") is None:
    collect_ignore = ROS_TEST_MODULES


@pytest.fixture
def ros_context():
    """A private, initialised rclpy context, shut down after the test."""
    import rclpy
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context)
    yield context
    if context.ok():
        rclpy.shutdown(context=context)


@pytest.fixture
def spin_until(ros_context):
    """``spin_until(executor_nodes, predicate, timeout)``: spin until predicate() is true."""
    from rclpy.executors import SingleThreadedExecutor

    executors = []

    def spin(nodes, predicate, timeout=10.0):
        executor = SingleThreadedExecutor(context=ros_context)
        executors.append(executor)
        for node in nodes:
            executor.add_node(node)
        deadline = time.monotonic() + timeout
        while not predicate() and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        for node in nodes:
            executor.remove_node(node)
        return predicate()

    yield spin
    for executor in executors:
        executor.shutdown()


class ProcessOutput:
    """Collects a child process's merged stdout/stderr lines on a thread, so a test can wait
    for a line (a condition) while it spins its own nodes.
    """

    def __init__(self, proc):
        self.proc = proc
        self.lines = []
        self._changed = threading.Condition()
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self):
        for line in self.proc.stdout:
            with self._changed:
                self.lines.append(line)
                self._changed.notify_all()
        with self._changed:
            self._changed.notify_all()

    def wait_for(self, text: str, timeout: float = 60.0) -> bool:
        """Block until a line contains ``text`` (True) or the output ends or times out."""
        with self._changed:
            return self._changed.wait_for(
                lambda: self.has(text) or not self._thread.is_alive(), timeout
            ) and self.has(text)

    def has(self, text: str) -> bool:
        return any(text in line for line in list(self.lines))

    def text(self) -> str:
        return "".join(self.lines)

    def finish(self, timeout: float = 30.0) -> str:
        """Wait for the process to end and its output to be read; all of it."""
        self.proc.wait(timeout=timeout)
        self._thread.join(timeout=timeout)
        return self.text()


@pytest.fixture
def process_output():
    """The :class:`ProcessOutput` class (conftest is not importable under importlib mode)."""
    return ProcessOutput
