"""The executables' malloc setting (:mod:`dac_ros.heap`): freed frames' memory is reused
instead of being faulted in again, and the environment switch turns it off.
"""

import os
import subprocess
import sys
import textwrap

import pytest

pytestmark = pytest.mark.child

#: 20 "frames", each filling a 640x480 int32 map and two int16 ones (the SUSAN corner map's
#: arrays, 2.4 MB); prints keep_freed_memory()'s answer and the minor page faults of the
#: loop: a fill of fresh pages faults each of its 4 KiB pages.
_PROGRAM = textwrap.dedent(
    """
    import resource, sys
    import numpy as np
    from dac_ros.heap import keep_freed_memory
    kept = keep_freed_memory() if sys.argv[1] == "1" else None
    def frame():
        return [np.ones((480, 640), dtype) for dtype in (np.int32, np.int16, np.int16)]
    frame()  # the first one faults in either case
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(20):
        frame()
    print(kept, resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
    """
)


def _faults(keep: bool, env=None) -> tuple[str, int]:
    out = subprocess.run(
        [sys.executable, "-c", _PROGRAM, "1" if keep else "0"],
        capture_output=True,
        text=True,
        check=True,
        env=env,
    ).stdout.split()
    return out[0], int(out[1])


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's malloc")
def test_freed_frames_are_not_faulted_in_again():
    default_answer, default_faults = _faults(False)
    kept_answer, kept_faults = _faults(True)
    # measured: 11392 faults without (glibc gives the blocks back), 0 with
    assert default_answer == "None" and default_faults >= 20 * 300
    assert kept_answer == "True" and kept_faults <= 300


def test_the_environment_switch_turns_it_off():
    env = {**os.environ, "DAC_ROS_KEEP_FREED_MEMORY": "0"}
    answer, faults = _faults(True, env)
    assert answer == "False"
    if sys.platform.startswith("linux"):
        assert faults >= 20 * 300
