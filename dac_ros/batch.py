"""Moved to :mod:`dac_ros.bags.batch`; re-exported here so that
``from dac_ros.batch import process_bags`` keeps working.
"""

from .bags.batch import (
    CHUNK_FRAMES,
    WARM_UP_FRAMES,
    BagOutcome,
    find_bags,
    output_names,
    process_bags,
    summary_table,
)

__all__ = [
    "CHUNK_FRAMES",
    "WARM_UP_FRAMES",
    "BagOutcome",
    "find_bags",
    "output_names",
    "process_bags",
    "summary_table",
]
