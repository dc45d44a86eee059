"""The ``dac_node`` and ``dac_lifecycle_node`` entry points: SIGINT and SIGTERM are recorded
from the process's first statement on, before the imports of rclpy, numba and OpenCV (about a
second), so a signal at any point of a start ends it with exit 0 and the summary line
(:func:`dac_ros.node.cli.main`), never by the default action. Nothing here imports ROS
until the handlers are installed.
"""

from __future__ import annotations

import signal
import sys


def _record_signals() -> list[str]:
    """Install handlers that append each SIGINT / SIGTERM's name to the returned list."""
    received: list[str] = []

    def record(signum, frame) -> None:
        received.append(signal.Signals(signum).name)

    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, record)
    return received


def dac_node(args: list[str] | None = None) -> int:
    """``dac_node``: :func:`dac_ros.node.cli.main` with the signals recorded from the start."""
    received = _record_signals()
    from .node.cli import main

    return main(args, received_before=received)


def dac_lifecycle_node(args: list[str] | None = None) -> int:
    """``dac_lifecycle_node``: as :func:`dac_node`, with the managed node."""
    received = _record_signals()
    from .node.cli import main

    return main(args, managed=True, received_before=received)


if __name__ == "__main__":
    sys.exit(dac_node())
