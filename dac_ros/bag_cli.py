"""Moved to :mod:`dac_ros.bags.cli`; re-exported here so that entry points written against
``dac_ros.bag_cli`` (an older install's scripts) keep working.
"""

from .bags.cli import (
    dac_bag_main,
    dac_play_main,
    install_sigterm_handler,
)

__all__ = [
    "dac_bag_main",
    "dac_play_main",
    "install_sigterm_handler",
]
