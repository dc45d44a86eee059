"""README.md's benchmark figures are the files the benchmarks wrote (tools/readme_figures.py):
a figure typed into the README by hand, or a benchmark rerun without `make readme-figures`,
fails here."""

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
if not (ROOT / "tools" / "readme_figures.py").exists():  # the package alone (colcon's copy)
    pytest.skip("tools/ and README.md are not part of this source tree",
                allow_module_level=True)
sys.path.insert(0, str(ROOT / "tools"))

from readme_figures import rewritten  # noqa: E402


def test_readme_blocks_equal_the_generated_figures():
    done = subprocess.run([sys.executable, str(ROOT / "tools" / "readme_figures.py"), "--check"],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "<!-- figures:node_speed -->" in (ROOT / "README.md").read_text()


def test_a_block_is_rewritten_from_its_file_and_a_missing_file_is_named(tmp_path):
    (tmp_path / "speed.md").write_text("- 12 ms\n")
    readme = "a\n<!-- figures:speed -->\n- 99 ms (typed)\n<!-- /figures:speed -->\nb\n"
    text, changed = rewritten(readme, tmp_path)
    assert text == "a\n<!-- figures:speed -->\n- 12 ms\n<!-- /figures:speed -->\nb\n"
    assert changed == ["speed"] and rewritten(text, tmp_path) == (text, [])
    with pytest.raises(FileNotFoundError, match="'other' has no"):
        rewritten("<!-- figures:other -->\nx\n<!-- /figures:other -->\n", tmp_path)
