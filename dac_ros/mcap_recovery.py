"""Moved to :mod:`dac_ros.bags.mcap_recovery`; re-exported here so that
``from dac_ros.mcap_recovery import recover_bag`` keeps working.
"""

from .bags.mcap_recovery import (
    McapScan,
    Recovery,
    RecoveryError,
    needs_recovery,
    pairs_held,
    recover_bag,
    scan_mcap,
    whole_pairs,
)

__all__ = [
    "McapScan",
    "Recovery",
    "RecoveryError",
    "needs_recovery",
    "pairs_held",
    "recover_bag",
    "scan_mcap",
    "whole_pairs",
]
