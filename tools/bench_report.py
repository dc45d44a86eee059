"""Run benchmarks and write their output into docs/benchmarks.md, with when, where and what.

    python tools/bench_report.py NAME [NAME ...] [--out docs/benchmarks.md]

NAME is a script of ``bench/`` (``quality``, ``detector``, ...). Each runs as
``python bench/NAME.py`` from the repository root; its output (markdown tables) is shown as it
comes and, when it ends with status 0, replaces the section ``<!-- bench:NAME -->`` ...
``<!-- /bench:NAME -->`` of the report, headed by the date, the commit (and whether the tree
had uncommitted changes), the machine and the library versions of the run. Sections of other
benchmarks stay as they are, so ``make bench`` and ``make bench-speed`` each rewrite their
own. A benchmark that fails leaves its section untouched; the exit status is then 1.
"""

from __future__ import annotations

import argparse
import contextlib
import datetime
import os
import platform
import re
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: Every benchmark, in the report's order: (what it measures, its arguments).
BENCHMARKS = {
    "table1": ("Table 1 of the paper on its synthetic protocol, with the baselines", []),
    "quality": (
        "Matching quality on real images with exact ground truth (plots in out/quality/)",
        ["--out", "out/quality"],
    ),
    "wide": (
        "Two images no tracker relates: large motion, any turn, a viewpoint change, stereo",
        [],
    ),
    "forward": (
        "A camera driving forward through a 3D scene: matches, tracks and occlusion maps",
        [],
    ),
    "tracks": ("Tracks over 40 real frames with exact ground truth", []),
    "gyro": ("A rotating camera with a gyro: DAC and KLT with and without its prediction", []),
    "detector": ("SUSAN speed and repeatability against goodFeaturesToTrack and FAST", []),
    "dac_speed": ("DAC time per pair and its growth with N, against ORB's cross-check", []),
    "node_speed": ("Per-frame cost in the node's way; latency and drops through DDS", []),
    "bag_speed": ("dac_bag frames/s and peak memory, one and many bags", []),
    "long_bag": ("One long bag on two cores: --jobs 2 against 1, and what the cut changes", []),
    "soak": ("A long run through DDS: latency, drops and memory over time", []),
}

PREAMBLE = """# Benchmarks

Written by `make bench` and `make bench-speed` (`tools/bench_report.py`): each section is the
output of one script of `bench/`, as its last run printed it, with the date, commit and
machine of that run. Do not edit by hand; run the benchmark again. Peers (OpenCV) run in the
same process on the same data, at the same feature budget.
"""


def section_pattern(name: str) -> re.Pattern:
    return re.compile(rf"<!-- bench:{name} -->\n.*?<!-- /bench:{name} -->\n", re.S)


def machine() -> str:
    """The machine and the libraries, in one line."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    memory = ""
    try:
        kib = int(Path("/proc/meminfo").read_text().split()[1])
        memory = f", {kib / 2**20:.0f} GiB"
    except (OSError, ValueError, IndexError):
        pass
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    versions = []
    for module in ("numpy", "cv2", "numba"):
        with contextlib.suppress(ImportError):
            versions.append(f"{module} {__import__(module).__version__}")
    return (
        f"{cpu}, {cores} cores{memory}; {platform.system()} {platform.release()}; "
        f"Python {platform.python_version()}, " + ", ".join(versions)
    )


def commit() -> str:
    """The commit of the tree, and whether it had changes not committed (the report itself,
    which an earlier benchmark of the same call may have just written, not counted).
    """

    def git(*args: str) -> str:
        done = subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True)
        return done.stdout.strip() if done.returncode == 0 else ""

    sha = git("rev-parse", "--short=12", "HEAD") or "unknown"
    dirty = git("status", "--porcelain", "--untracked-files=no", "--", ".", ":!docs/benchmarks.md")
    return sha + (" with uncommitted changes" if dirty else "")


def run(name: str) -> tuple[int, str, float]:
    """Run bench/NAME.py, showing its output as it comes; (status, output, seconds)."""
    command = [sys.executable, str(ROOT / "bench" / f"{name}.py"), *BENCHMARKS[name][1]]
    started = time.monotonic()
    process = subprocess.Popen(command, cwd=ROOT, stdout=subprocess.PIPE, text=True)
    assert process.stdout is not None
    lines = []
    for line in process.stdout:
        sys.stdout.write(line)
        sys.stdout.flush()
        lines.append(line)
    return process.wait(), "".join(lines), time.monotonic() - started


def section(name: str, output: str, seconds: float, when: datetime.datetime, at_commit: str) -> str:
    """NAME's section of the report: its ``output``, headed by when it started (``when``),
    the commit the tree was at then (``at_commit``: the tree may move on during a long run),
    the command, ``seconds`` it took and the machine.
    """
    what, args = BENCHMARKS[name]
    command = " ".join(["python", f"bench/{name}.py", *args])
    return (
        f"<!-- bench:{name} -->\n## {name}: {what}\n\n"
        f"Run {when:%Y-%m-%d %H:%M} UTC at commit {at_commit}, `{command}`, "
        f"{seconds:.0f} s, on {machine()}.\n\n{output.rstrip()}\n\n<!-- /bench:{name} -->\n"
    )


def updated(report: str, name: str, text: str) -> str:
    """``report`` with NAME's section replaced by ``text`` (or put in the benchmarks'
    order if it has none).
    """
    pattern = section_pattern(name)
    if pattern.search(report):
        return pattern.sub(lambda _: text, report, count=1)
    order = list(BENCHMARKS)
    for later in order[order.index(name) + 1 :]:
        match = section_pattern(later).search(report)
        if match:
            return report[: match.start()] + text + "\n" + report[match.start() :]
    return report.rstrip("\n") + "\n\n" + text


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("names", nargs="+", choices=sorted(BENCHMARKS), metavar="NAME")
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "benchmarks.md")
    args = parser.parse_args(argv)
    failed = []
    for name in args.names:
        when, at_commit = datetime.datetime.now(datetime.timezone.utc), commit()
        status, output, seconds = run(name)
        if status != 0:
            print(
                f"bench_report: bench/{name}.py exited with {status}; its section is kept",
                file=sys.stderr,
            )
            failed.append(name)
            continue
        report = args.out.read_text() if args.out.exists() else PREAMBLE
        args.out.write_text(updated(report, name, section(name, output, seconds, when, at_commit)))
        print(f"bench_report: {name} written to {args.out}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
