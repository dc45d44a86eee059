"""docs/benchmarks.md is written by tools/bench_report.py, one section per benchmark, each with
the date, commit and machine of its run; a section is replaced without touching the others.
"""

import re
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
if not (ROOT / "tools" / "bench_report.py").exists():  # the package alone (colcon's copy)
    pytest.skip("tools/ and docs/ are not part of this source tree", allow_module_level=True)
sys.path.insert(0, str(ROOT / "tools"))

from bench_report import BENCHMARKS, PREAMBLE, section, updated  # noqa: E402


def test_a_section_is_replaced_and_the_others_kept():
    report = PREAMBLE
    for name, text in (("soak", "soak 1\n"), ("table1", "table 1\n"), ("detector", "det 1\n")):
        report = updated(report, name, f"<!-- bench:{name} -->\n{text}<!-- /bench:{name} -->\n")
    names = re.findall(r"<!-- bench:(\w+) -->", report)
    assert names == ["table1", "detector", "soak"]  # the benchmarks' order, whatever the runs'
    again = updated(
        report, "detector", "<!-- bench:detector -->\ndet 2\n<!-- /bench:detector -->\n"
    )
    assert "det 2" in again and "det 1" not in again
    assert again.replace("det 2", "det 1") == report


def test_a_section_says_when_where_and_what_ran():
    import datetime

    when = datetime.datetime(2026, 12, 16, 17, 40, tzinfo=datetime.timezone.utc)
    table = "| N | ms |\n|---|---|\n| 500 | 10.7 |\n"
    text = section("dac_speed", table, 42.0, when, "0123456789ab")
    assert text.startswith("<!-- bench:dac_speed -->\n## dac_speed: ")
    header = text.splitlines()[3]
    assert header.startswith("Run 2026-12-16 17:40 UTC at commit 0123456789ab, ")
    assert "`python bench/dac_speed.py`, 42 s, on " in header and " cores" in header
    assert "| 500 | 10.7 |" in text and text.endswith("<!-- /bench:dac_speed -->\n")


def test_the_committed_report_has_every_benchmark_with_its_run():
    report = (ROOT / "docs" / "benchmarks.md").read_text()
    for name in BENCHMARKS:
        match = re.search(
            rf"<!-- bench:{name} -->\n## {name}: .*?\n\nRun (\S+ \S+) UTC at "
            rf"commit (\w+)",
            report,
        )
        assert match, f"docs/benchmarks.md has no run of bench/{name}.py"
