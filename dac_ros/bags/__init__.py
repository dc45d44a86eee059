"""Bags: offline processing (``dac_bag``), many bags at once, replay (``dac_play``), recovery.

* :mod:`~dac_ros.bags.processing`: :func:`process_bag`, one bag through the pipeline into a
  result bag (rclpy-free, built on rosbags).
* :mod:`~dac_ros.bags.batch`: :func:`process_bags`, many bags on any executor, resumable.
* :mod:`~dac_ros.bags.replay`: :func:`play_bag`, a bag's images onto a topic (rclpy).
* :mod:`~dac_ros.bags.mcap_recovery`: an interrupted MCAP output made whole.
* :mod:`~dac_ros.bags.inputs`, :mod:`~dac_ros.bags.outputs`, :mod:`~dac_ros.bags.removal`,
  :mod:`~dac_ros.bags.common`:
  what they share (opening a bag, writing one, the summary and the errors).
* :mod:`~dac_ros.bags.cli`: the ``dac_bag`` and ``dac_play`` command lines.

The names below are the package's API.
"""

from .batch import BagOutcome, find_bags, output_names, process_bags, summary_table
from .common import (
    IMAGE_TYPES,
    OUTPUT_TOPICS,
    STOP,
    BagError,
    BagOptions,
    BagSummary,
    Interrupted,
    request_stop,
)
from .inputs import (
    BagCameras,
    BagGyro,
    camera_info_topic_beside,
    camera_info_topic_for,
    check_imu_topic,
    gyro_config_from,
    message_definition,
    open_image_topic,
    open_reader,
    typestore_with_dac_messages,
)
from .mcap_recovery import Recovery, RecoveryError, needs_recovery, recover_bag, scan_mcap
from .outputs import (
    ROSBAGS_CHECKED,
    OutputBag,
    OutputLock,
    check_output_location,
    mark_partial,
    move_into_place,
    sqlite_connection,
)
from .processing import pair_records, process_bag
from .replay import PlayOptions, play_bag

__all__ = [
    "IMAGE_TYPES",
    "OUTPUT_TOPICS",
    "ROSBAGS_CHECKED",
    "STOP",
    "BagCameras",
    "BagError",
    "BagGyro",
    "BagOptions",
    "BagOutcome",
    "BagSummary",
    "Interrupted",
    "OutputBag",
    "OutputLock",
    "PlayOptions",
    "Recovery",
    "RecoveryError",
    "camera_info_topic_beside",
    "camera_info_topic_for",
    "check_imu_topic",
    "check_output_location",
    "find_bags",
    "gyro_config_from",
    "mark_partial",
    "message_definition",
    "move_into_place",
    "needs_recovery",
    "open_image_topic",
    "open_reader",
    "output_names",
    "pair_records",
    "play_bag",
    "process_bag",
    "process_bags",
    "recover_bag",
    "request_stop",
    "scan_mcap",
    "sqlite_connection",
    "summary_table",
    "typestore_with_dac_messages",
]
