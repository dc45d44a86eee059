"""Keep the machine's cores busy for a bounded time: the load under which the tests must pass.

``python tools/cpu_burner.py --seconds 600 [--processes N]`` starts N busy processes (default:
one per core) that spin on arithmetic until the time is up or the burner is interrupted.
Standard library only, so it runs before any set-up.
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import signal
import time


def burn(deadline: float) -> None:
    x = 1.0
    while time.monotonic() < deadline:
        for _ in range(100_000):
            x = x * 1.0000001 + 1e-9


def _interrupt(signum, frame):
    raise KeyboardInterrupt


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, required=True, help="how long to burn")
    parser.add_argument("--processes", type=int, default=os.cpu_count() or 1)
    args = parser.parse_args(argv)
    deadline = time.monotonic() + args.seconds
    workers = [
        multiprocessing.Process(target=burn, args=(deadline,), daemon=True)
        for _ in range(args.processes)
    ]
    for worker in workers:
        worker.start()
    signal.signal(signal.SIGTERM, _interrupt)  # `kill` must stop the workers, not orphan them
    try:
        for worker in workers:
            worker.join()
    except KeyboardInterrupt:
        for worker in workers:
            worker.terminate()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
