"""The three places dac_ros reads another package's private attribute (no public API exists),
pinned: each is checked here on the installed versions, and each helper fails loudly, naming
the attribute, when it is gone.
"""

import sqlite3

import pytest
import rclpy
from rclpy.parameter import Parameter

from dac_ros.bags import BagError, sqlite_connection
from dac_ros.node import start_up_overrides

pytestmark = pytest.mark.dds


def test_rclpy_keeps_start_up_overrides_where_dac_node_reads_them(ros_context):
    node = rclpy.create_node(
        "overrides_probe",
        context=ros_context,
        parameter_overrides=[Parameter("susan.max_features", value=300)],
    )
    try:
        overrides = start_up_overrides(node)
        assert isinstance(overrides, dict)
        assert overrides["susan.max_features"].value == 300
    finally:
        node.destroy_node()


def test_rosbags_keeps_its_sqlite_connection_where_output_bags_commit(tmp_path):
    from rosbags.rosbag2 import StoragePlugin, Writer

    writer = Writer(tmp_path / "bag", version=9, storage_plugin=StoragePlugin.SQLITE3)
    writer.open()
    try:
        assert isinstance(sqlite_connection(writer), sqlite3.Connection)
    finally:
        writer.close()


def test_the_helpers_fail_loudly_when_the_attributes_move():
    class Moved:
        storage = object()

    with pytest.raises(BagError, match=r"writer\.storage\.conn \(checked with rosbags"):
        sqlite_connection(Moved())
    with pytest.raises(RuntimeError, match=r"Node\._parameter_overrides \(checked with rclpy"):
        start_up_overrides(object())


def test_rclpy_lifecycle_transitions_go_through_the_method_dac_lifecycle_node_checks_first():
    from rclpy.lifecycle import LifecycleNodeMixin

    from dac_ros.node.lifecycle import RCLPY_CHANGE_STATE, DacLifecycleNode

    assert callable(getattr(LifecycleNodeMixin, RCLPY_CHANGE_STATE))
    assert RCLPY_CHANGE_STATE in DacLifecycleNode.__dict__  # the check in front of it
