"""``dac_node``: SUSAN + DAC on consecutive frames of an image topic, as a ROS 2 node.

The package's modules: :mod:`.dac_node` (the node), :mod:`.lifecycle` (its managed variant),
:mod:`.sensors` (camera_info and IMU), :mod:`.runtime` (the mailbox, hand-off, counters and
signal handling), :mod:`.parameters` (the parameters' descriptors and checks), :mod:`.cli`
(the command lines). The names below stay importable
from ``dac_ros.node``; the console scripts are :mod:`dac_ros.node_entry`'s, which record
signals before importing this package.
"""

from .cli import lifecycle_main, main
from .dac_node import DacNode
from .lifecycle import DacLifecycleNode
from .parameters import RCLPY_CHECKED, start_up_overrides
from .runtime import FrameStats, Handoff, LatestSlot, ShutdownSignals

__all__ = [
    "RCLPY_CHECKED",
    "DacLifecycleNode",
    "DacNode",
    "FrameStats",
    "Handoff",
    "LatestSlot",
    "ShutdownSignals",
    "lifecycle_main",
    "main",
    "start_up_overrides",
]
