"""Moved to :mod:`dac_ros.bags` (``processing``, ``inputs``, ``outputs``, ``replay``,
``common``). This module re-exports the public names it had, so that imports such as
``from dac_ros.bag_tools import process_bag`` keep working.
"""

from .bags.common import (
    IMAGE_TYPES,
    OUTPUT_TOPICS,
    PROGRESS_PERIOD,
    STOP,
    BagError,
    BagSummary,
    Interrupted,
    request_stop,
)
from .bags.inputs import (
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
from .bags.outputs import (
    METADATA_PERIOD,
    ROSBAGS_CHECKED,
    OutputBag,
    OutputLock,
    check_output_location,
    mark_partial,
    move_into_place,
    sqlite_connection,
)
from .bags.processing import (
    pair_records,
    process_bag,
)
from .bags.replay import (
    play_bag,
)

__all__ = [
    "IMAGE_TYPES",
    "METADATA_PERIOD",
    "OUTPUT_TOPICS",
    "PROGRESS_PERIOD",
    "ROSBAGS_CHECKED",
    "STOP",
    "BagCameras",
    "BagError",
    "BagGyro",
    "BagSummary",
    "Interrupted",
    "OutputBag",
    "OutputLock",
    "camera_info_topic_beside",
    "camera_info_topic_for",
    "check_imu_topic",
    "check_output_location",
    "gyro_config_from",
    "mark_partial",
    "message_definition",
    "move_into_place",
    "open_image_topic",
    "open_reader",
    "pair_records",
    "play_bag",
    "process_bag",
    "request_stop",
    "sqlite_connection",
    "typestore_with_dac_messages",
]
