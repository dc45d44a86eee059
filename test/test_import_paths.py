"""The documented import paths and the console entry points keep working after the node
became a package (``dac_ros/node/``), the bag tools one (``dac_ros/bags/``) and the
kernels moved into ``dac_ros/kernels/``.
"""

from importlib.metadata import entry_points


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
    }
    for script in scripts.values():
        assert callable(script.load()), script


def test_the_old_bag_module_paths_re_export_the_bags_package():
    """dac_ros.bag_tools, .batch, .bag_cli and .mcap_recovery moved into dac_ros.bags; the old
    paths give the very same objects (a caller that patches STOP or a class sees one).
    """
    from dac_ros import bag_cli, bag_tools, bags, batch, mcap_recovery
    from dac_ros.bags import cli
    from dac_ros.bags import mcap_recovery as recovery

    for name in (
        "process_bag",
        "play_bag",
        "BagError",
        "BagSummary",
        "Interrupted",
        "STOP",
        "request_stop",
        "OutputBag",
        "OutputLock",
        "open_reader",
        "open_image_topic",
        "check_output_location",
        "typestore_with_dac_messages",
        "sqlite_connection",
        "pair_records",
        "mark_partial",
        "move_into_place",
        "gyro_config_from",
    ):
        assert getattr(bag_tools, name) is getattr(bags, name), name
    for name in ("process_bags", "find_bags", "output_names", "summary_table", "BagOutcome"):
        assert getattr(batch, name) is getattr(bags, name), name
    assert (bag_cli.dac_bag_main, bag_cli.dac_play_main) == (cli.dac_bag_main, cli.dac_play_main)
    for name in ("recover_bag", "needs_recovery", "scan_mcap", "RecoveryError", "whole_pairs"):
        assert getattr(mcap_recovery, name) is getattr(recovery, name), name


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
