"""``dac_node`` / ``dac_lifecycle_node`` command lines: ROS arguments, the usage text, the
parameter-file check, the spin loop with orderly shutdown.
"""

from __future__ import annotations

import sys

import rclpy
import rclpy.logging
import rclpy.utilities
from rclpy._rclpy_pybind11 import RCLInvalidROSArgsError
from rclpy.exceptions import ParameterException
from rclpy.executors import SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions

from ..config import SETTINGS
from ..heap import keep_freed_memory
from ..kernel_cache import uncached_kernels
from ..live_view import LiveViewUnavailable
from .dac_node import DacNode
from .lifecycle import DacLifecycleNode
from .parameters import check_params_file_applies, params_files
from .runtime import SPIN_PERIOD, FrameStats, ShutdownSignals, abandon_compiling, kernels_ready


def _usage(program: str = "dac_node") -> str:
    lines = [
        f"usage: {program} [--ros-args -r image:=TOPIC --params-file FILE -p NAME:=VALUE ...]",
        "",
        "SUSAN + DAC feature matching on consecutive frames of an image topic.",
        "Subscribes image (sensor_msgs/Image; with -p image_transport:=compressed,",
        "<image>/compressed), the camera_info beside it if published, and with",
        "-p imu.enabled:=true imu (sensor_msgs/Imu, the gyro); publishes correspondences,",
        "occlusion_maps, ~/debug_image (and /compressed), ~/image_markers and its status on",
        "/diagnostics; service ~/reset. Parameters: docs/parameters.md; a bag to try it on:",
        "dac_sample_bag.",
    ]
    if program == "dac_lifecycle_node":
        lines.append(
            "A managed node: starts unconfigured; configure, then activate it through "
            "~/change_state."
        )
    lines += [
        "",
        "parameters (default):",
    ]
    for s in SETTINGS:
        lines.append(f"  {s.name} ({s.default!r}): {s.description}")
    return "\n".join(lines)


def lifecycle_main(args=None) -> int:
    """``dac_lifecycle_node``: :func:`main` with the managed node (:class:`DacLifecycleNode`),
    which starts unconfigured and waits for its lifecycle transitions.
    """
    return main(args, managed=True)


def _answered_arguments(program: str, argv: list[str]) -> int | None:
    """The exit code when the command line itself is the answer: 0 after ``--help``, 2 for
    ROS arguments rclpy refuses (a missing or malformed ``--params-file``, ...) or arguments
    outside ``--ros-args``, each said on stdout or stderr; None to go on.
    """
    try:
        user_args = rclpy.utilities.remove_ros_args(argv)[1:]
    except RCLInvalidROSArgsError as error:
        reason = str(error).split(", at /")[0].replace("\n", " ").strip()
        print(f"{program}: error: {reason}", file=sys.stderr)
        return 2
    if any(a in ("-h", "--help") for a in user_args):
        print(_usage(program))
        return 0
    if user_args:
        print(
            f"{program}: error: unrecognised arguments {user_args} (ROS arguments go after "
            f"--ros-args; see {program} --help)",
            file=sys.stderr,
        )
        return 2
    return None


def main(args=None, managed: bool = False, received_before: list[str] | None = None) -> int:
    """``dac_node`` / ``ros2 run dac_ros dac_node``: exit code 0 after a signal, 2 for a bad
    argument or start-up parameter. ``managed``: the lifecycle node instead.
    ``received_before``: the signals that came before this was called (the entry points of
    :mod:`dac_ros.node_entry` record them from the process's start): the start ends at once.
    """
    program = "dac_lifecycle_node" if managed else "dac_node"
    argv = list(sys.argv if args is None else args)
    done = _answered_arguments(program, argv)
    if done is not None:
        return done
    keep_freed_memory()
    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    # a signal from here on (or one recorded before) ends the start-up in order
    signals = ShutdownSignals(received_before[0] if received_before else None)
    node = executor = None
    started = False
    try:
        if signals.received is not None:
            rclpy.logging.get_logger(program).info(
                f"summary: stopped by {signals.received} while starting; {FrameStats().summary()}"
            )
            return 0
        node = DacLifecycleNode() if managed else DacNode(announce=False, start=False)
        for path in params_files(argv):
            check_params_file_applies(
                path, node.get_fully_qualified_name(), node.parameter_overrides_given
            )
        config = None if managed else node.pipeline_settings()  # a bad parameter: exit 2 now
        if not kernels_ready(node.get_logger(), config, lambda: signals.received is not None):
            doing = (
                "compiling the matcher's kernels (the next start compiles the rest)"
                if uncached_kernels()
                else "loading the matcher's kernels"
            )
            node.get_logger().info(
                f"summary: stopped by {signals.received} while {doing}; {FrameStats().summary()}"
            )
            node.destroy_node()
            rclpy.try_shutdown()
            abandon_compiling()
        if not managed:
            node.start()
        started = True
        if managed:
            node.get_logger().info(
                f"unconfigured; waiting for lifecycle transitions on "
                f"{node.get_fully_qualified_name()}/change_state (configure, then activate)"
            )
        else:
            node.announce()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        # A managed node that was shut down is finalized: nothing can bring it back.
        while signals.received is None and not getattr(node, "finalized", False):
            executor.spin_once(timeout_sec=SPIN_PERIOD)
    except LiveViewUnavailable as error:
        print(f"{program}: error: {error}", file=sys.stderr)
        return 2
    except (ValueError, ParameterException) as error:  # bad start-up parameter
        print(f"{program}: error: invalid parameter: {error}", file=sys.stderr)
        return 2
    finally:
        if node is not None:
            node.stop(summary=started)
            node.destroy_node()
        if executor is not None:
            executor.shutdown()
        rclpy.try_shutdown()
    return 0
