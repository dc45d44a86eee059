"""The numba kernels' tests again, in two child runs that check what compiled code forgives.

* without the JIT (``NUMBA_DISABLE_JIT=1``): the kernels run as plain Python, so an index
  past an array's end raises, and so do uint8 sums that wrap under NumPy 2's promotion rules;
* with bounds checking (``NUMBA_BOUNDSCHECK=1``): the compiled kernels themselves raise
  ``IndexError`` on any out-of-bounds access. Checked builds go to their own numba cache
  (``build/numba-boundscheck``), never mixed with the unchecked ones.

Both run SUSAN's, the attributes', DAC's, the reference's, the track rescue's, the occlusion
maps' and the neighbourhoods' tests and the core fuzz (test_fuzz_core.py, with the smaller
"kernel-checks" hypothesis profile).
"""

import os
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

HERE = Path(__file__).parent
KERNEL_TESTS = (
    "test_susan.py",
    "test_attributes.py",
    "test_dac_reference.py",
    "test_dac.py",
    "test_fuzz_core.py",
    "test_rescue.py",
    "test_visibility.py",
    "test_patches.py",
)


def _child_pytest(tmp_path, env, markers: str = ""):
    env = {**os.environ, "DAC_ROS_HYPOTHESIS_PROFILE": "kernel-checks", **env}
    command = [
        sys.executable,
        "-m",
        "pytest",
        "-q",
        "-p",
        "no:cacheprovider",
        *(str(HERE / name) for name in KERNEL_TESTS),
    ]
    if markers:
        command += ["-m", markers]
    done = subprocess.run(
        command, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=1800
    )
    assert done.returncode == 0, done.stdout[-4000:] + done.stderr[-2000:]
    summary = done.stdout.strip().splitlines()[-1]
    assert " passed" in summary and "failed" not in summary and "error" not in summary, summary


def test_kernel_tests_pass_without_jit(tmp_path):
    # the slowest (runs of 400-2000 features, full real pairs, whole real frames through
    # SUSAN: marked jit_only) run compiled only, here and bounds-checked below
    _child_pytest(tmp_path, {"NUMBA_DISABLE_JIT": "1"}, "not jit_only")


def test_kernel_tests_pass_with_bounds_checking(tmp_path):
    cache = HERE.parent / "build" / "numba-boundscheck"
    cache.mkdir(parents=True, exist_ok=True)
    _child_pytest(tmp_path, {"NUMBA_BOUNDSCHECK": "1", "NUMBA_CACHE_DIR": str(cache)})
