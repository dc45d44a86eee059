"""Keep the memory a process frees for its next frame, instead of handing it back to the
kernel.

glibc's malloc gives every block above its mmap threshold (128 KiB at start, adjusted up to
32 MiB as blocks are freed) a mapping of its own and unmaps it on ``free``; it also returns
the top of the heap to the kernel once more than ``M_TRIM_THRESHOLD`` of it is free. A
frame's working arrays are of that size (a 640x480 int32 map is 1.2 MB; the detector, the
attributes, the alignment's pyramids and DAC's state make dozens per frame), so each frame
they come back as new pages that the kernel must fault in and zero. Measured on this
project's machines (a 2-core VM): allocating and filling a 640x480 int32 map and two int16
ones took 1.47 ms, against 0.12 ms with the thresholds below; the node's frame
(``bench/node_speed.py``'s in-process loop) 26.9-27.0 ms against 20.1-23.1 ms.

Real-time ROS 2 executables do the same for the same reason (no page faults in the loop;
the ROS 2 real-time guides pair it with ``mlockall``, which this does not do). It is a
policy of a process, not of a library: ``dac_node``, ``dac_lifecycle_node``, ``dac_bag``
(and its worker processes) and the detection worker of ``threads:=2`` call
:func:`keep_freed_memory` at their start; importing :mod:`dac_ros` changes nothing. The cost:
the process's resident memory stays at its peak instead of shrinking between frames.
``DAC_ROS_KEEP_FREED_MEMORY=0`` in the environment turns it off.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os

__all__ = ["MMAP_THRESHOLD", "TRIM_THRESHOLD", "keep_freed_memory"]

#: Blocks up to this size come from the heap (glibc: ``M_MMAP_THRESHOLD``), bytes: above a
#: 4K frame's int32 map (33 MB).
MMAP_THRESHOLD = 64 * 1024 * 1024
#: Free memory at the top of the heap kept for reuse up to this size (``M_TRIM_THRESHOLD``).
TRIM_THRESHOLD = 256 * 1024 * 1024
#: The environment variable that turns :func:`keep_freed_memory` off ("0").
SWITCH = "DAC_ROS_KEEP_FREED_MEMORY"

_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3


def keep_freed_memory() -> bool:
    """Set glibc malloc's mmap threshold to :data:`MMAP_THRESHOLD` and its trim threshold to
    :data:`TRIM_THRESHOLD` for this process (``mallopt``). Returns whether both took effect:
    False without glibc (another C library, another system), when ``mallopt`` refuses a
    value, or when the environment's ``DAC_ROS_KEEP_FREED_MEMORY`` is "0" (then nothing is
    changed).
    """
    if os.environ.get(SWITCH, "1").strip() == "0":
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
    mallopt.restype = ctypes.c_int
    if not mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD):
        return False
    return bool(mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD))
