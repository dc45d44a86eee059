"""Issue 21's random trials against dac.match: small feature sets under a common shift.

    python tools/dac_trials.py [--trials 10000] [--min 1] [--max 40] [--seed 0]

Each trial draws n1, n2 in [min, max] and two feature sets with
:func:`dac_ros.testing.shifted_feature_sets` (positions uniform in 640x480, image 2 shifted by
a common N(0, 60 px) offset plus 3 px noise, clipped; attributes: the coordinates as the
pipeline weighs them plus 12 N(0, 0.3) columns), runs ``dac.match`` with the pipeline's
DacConfig and checks the result with :func:`dac_ros.testing.assert_dac_result_valid`.
Run it with ``NUMBA_DISABLE_JIT=1`` or ``NUMBA_BOUNDSCHECK=1`` (and its own
``NUMBA_CACHE_DIR``) to check the kernels' indices; an out-of-bounds access then raises.
Prints the failures and the count.
"""

from __future__ import annotations

import argparse
import time
import traceback

import numpy as np

from dac_ros import dac
from dac_ros.config import pipeline_config
from dac_ros.testing import assert_dac_result_valid, shifted_feature_sets


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=10_000)
    parser.add_argument("--min", type=int, default=1)
    parser.add_argument("--max", type=int, default=40)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    config = pipeline_config().dac
    rng = np.random.default_rng(args.seed)
    failures = 0
    start = time.perf_counter()
    for trial in range(args.trials):
        n1, n2 = (int(n) for n in rng.integers(args.min, args.max + 1, 2))
        pos1, attr1, pos2, attr2, _ = shifted_feature_sets(rng, n1, n2)
        try:
            assert_dac_result_valid(dac.match(pos1, attr1, pos2, attr2, config=config), n1, n2)
        except (IndexError, AssertionError):
            failures += 1
            if failures <= 3:
                print(f"trial {trial} (n1={n1}, n2={n2}):\n{traceback.format_exc(limit=-2)}")
    print(
        f"{failures} of {args.trials} trials failed ({args.min}-{args.max} points, seed "
        f"{args.seed}, {time.perf_counter() - start:.1f} s)"
    )
    return 1 if failures else 0


if __name__ == "__main__":
    raise SystemExit(main())
