"""The documented import paths and the console entry points: the node's package
(``dac_ros/node/``), the bag tools' (``dac_ros/bags/``) and the kernels' (``dac_ros/kernels/``).
"""

from importlib.metadata import entry_points

import pytest


@pytest.mark.ros
def test_the_node_names_import_from_dac_ros_node():
    from dac_ros.node import (  # noqa: F401
        DacLifecycleNode,
        DacNode,
        FrameStats,
        Handoff,
        LatestSlot,
        ShutdownSignals,
        lifecycle_main,
        main,
    )
    from dac_ros.node.dac_node import DacNode as Same

    assert Same is DacNode and issubclass(DacLifecycleNode, DacNode)


@pytest.mark.ros
def test_every_console_script_resolves_to_a_callable():
    scripts = {
        e.name: e for e in entry_points(group="console_scripts") if e.value.startswith("dac_ros.")
    }
    assert set(scripts) == {
        "dac_node",
        "dac_lifecycle_node",
        "dac_match",
        "dac_bag",
        "dac_play",
        "dac_param",
        "dac_sample_bag",
        "dac_warm_up",
    }
    for script in scripts.values():
        assert callable(script.load()), script


def test_the_core_modules_keep_their_names_after_the_kernels_moved_out():
    from dac_ros import dac, susan, susan_response
    from dac_ros.kernels import som, susan_kernels

    assert susan.corner_response is susan_response.corner_response
    assert susan.MASK_OFFSETS is susan_kernels.MASK_OFFSETS
    for name in (
        "DacConfig",
        "DacResult",
        "match",
        "delta_heuristic",
        "neighbourhood_gain",
        "schedule_value",
    ):
        assert callable(getattr(dac, name)), name
    assert dac.neighbourhood_gain(0.0, 5.0) == 1.0 and som.EXP_TABLE[0] == 1.0


def test_the_settings_table_and_the_pipeline_parts_keep_their_import_paths():
    from dac_ros import config, frames, pipeline, settings

    for name in ("SETTINGS", "SETTINGS_BY_NAME", "PIPELINE_SETTINGS", "NODE_SETTINGS", "Setting"):
        assert getattr(config, name) is getattr(settings, name), name
    for name in (
        "FrameDetection",
        "PairResult",
        "detect_frame",
        "pipeline_threads",
        "TRACK_ID_STRIDE",
        "new_track_ids",
    ):
        assert getattr(pipeline, name) is getattr(frames, name), name
    assert callable(pipeline.coarse_motion) and callable(pipeline.downscaled)


def test_every_name_the_package_exports_resolves():
    import dac_ros

    for name in dac_ros.__all__:
        assert callable(getattr(dac_ros, name)), name
    assert dac_ros.numpy_to_imgmsg.__module__ == "dac_ros.ros_messages"
