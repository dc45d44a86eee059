"""The numba kernels run as plain Python too (NUMBA_DISABLE_JIT=1): SUSAN's exactness and
corner tests, and DAC's kernels against the NumPy reference, in a child pytest with the JIT
off. This catches what only compiled code forgives, such as uint8 sums that wrap under
NumPy 2's promotion rules."""

import os
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).parent


def test_susan_and_dac_kernels_pass_their_tests_without_jit(tmp_path):
    env = {**os.environ, "NUMBA_DISABLE_JIT": "1"}
    done = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
         *(str(HERE / name) for name in ("test_susan.py", "test_dac_reference.py",
                                         "test_dac.py")),
         # the slowest (runs of 400-1300 features, full real pairs) stay JIT-only
         "-k", "not blocks_equal_one_kernel_call and not field_changes_few_matches"
               " and not one_position_array and not real_features"],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stdout[-4000:] + done.stderr[-2000:]
    summary = done.stdout.strip().splitlines()[-1]
    assert " passed" in summary and "failed" not in summary and "error" not in summary, summary
