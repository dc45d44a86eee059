"""The README and the generated documents: the README stays a user's page (its length, its
parameter table generated), and no file speaks of how the project was developed.
"""

import subprocess
import sys
from pathlib import Path

import pytest

from dac_ros.config import parameter_reference_markdown

ROOT = Path(__file__).resolve().parents[1]
if not (ROOT / "tools" / "readme_parameters.py").exists():  # the package alone (colcon's copy)
    pytest.skip("tools/ and docs/ are not part of this source tree", allow_module_level=True)
sys.path.insert(0, str(ROOT / "tools"))

from readme_parameters import readme_with_table  # noqa: E402

#: The README's length limit, words.
README_WORDS = 2500

#: The word no file but the changelog may use: the project speaks of its commits, versions
#: and dates, not of how it was developed (spelt in two halves so this file passes itself).
DEVELOPMENT_WORD = "ses" + "sion"


def tracked_files() -> list[Path]:
    """The repository's files (``git ls-files``; every file under the root without git)."""
    try:
        listed = subprocess.run(
            ["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True, timeout=60
        ).stdout.decode()
        return [ROOT / name for name in listed.split("\0") if name]
    except (OSError, subprocess.CalledProcessError):
        ignored = {".git", ".venv", "build", "install", "log", "out", "__pycache__"}
        return [
            p
            for p in ROOT.rglob("*")
            if p.is_file() and not ignored & set(p.relative_to(ROOT).parts)
        ]


def test_the_readme_is_at_most_2500_words():
    words = len((ROOT / "README.md").read_text().split())
    assert 1000 < words <= README_WORDS, words


def test_no_file_but_the_changelog_speaks_of_how_the_project_was_developed():
    found = []
    for path in tracked_files():
        if path.name == "CHANGELOG.rst" or not path.is_file():
            continue
        try:
            text = path.read_text()
        except UnicodeDecodeError:  # a picture, a bag
            continue
        found += [
            f"{path.relative_to(ROOT)}:{k}"
            for k, line in enumerate(text.splitlines(), 1)
            if DEVELOPMENT_WORD in line.lower()
        ]
    assert found == [], "name a commit, a version or a date instead: " + ", ".join(found)


def test_the_readme_parameter_table_and_docs_parameters_are_generated():
    readme = (ROOT / "README.md").read_text()
    assert readme == readme_with_table(readme), "regenerate: python tools/readme_parameters.py"
    reference = (ROOT / "docs" / "parameters.md").read_text()
    assert reference == parameter_reference_markdown(), "regenerate: tools/readme_parameters.py"
