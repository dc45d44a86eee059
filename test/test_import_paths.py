"""The documented import paths and the console entry points keep working after the node
became a package (``dac_ros/node/``)."""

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
    scripts = {e.name: e for e in entry_points(group="console_scripts")
               if e.value.startswith("dac_ros.")}
    assert set(scripts) == {"dac_node", "dac_lifecycle_node", "dac_match", "dac_bag",
                            "dac_play", "dac_param"}
    for script in scripts.values():
        assert callable(script.load()), script
