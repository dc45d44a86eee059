"""Keep README.md's benchmark figures equal to the files the benchmarks write.

    python tools/readme_figures.py [--check]

README.md holds blocks ``<!-- figures:NAME -->`` ... ``<!-- /figures:NAME -->``; each block's
text is ``docs/figures/NAME.md``, written by a benchmark (``bench/node_speed.py --figures
docs/figures``). Without ``--check`` the blocks are rewritten from the files; with it, exit
status 1 and the names of the blocks that differ (``test/test_readme_figures.py`` runs it, so a
figure typed into the README by hand fails the tests). ``make readme-figures`` runs the
benchmarks and this.
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BLOCK = re.compile(r"(<!-- figures:(?P<name>[\w-]+) -->\n)(?P<body>.*?)"
                   r"(<!-- /figures:(?P=name) -->)", re.S)


def rewritten(readme: str, figures: Path) -> tuple[str, list[str]]:
    """README text with every block replaced by its file, and the names that changed.
    Raises FileNotFoundError naming a block whose file is missing."""
    changed = []

    def replace(match: re.Match) -> str:
        path = figures / f"{match['name']}.md"
        if not path.exists():
            raise FileNotFoundError(f"README block {match['name']!r} has no {path}")
        body = path.read_text()
        if body != match["body"]:
            changed.append(match["name"])
        return match.group(1) + body + match.group(4)

    return BLOCK.sub(replace, readme), changed


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="only say which blocks differ")
    parser.add_argument("--readme", type=Path, default=ROOT / "README.md")
    parser.add_argument("--figures", type=Path, default=ROOT / "docs" / "figures")
    args = parser.parse_args(argv)
    text = args.readme.read_text()
    new, changed = rewritten(text, args.figures)
    if args.check:
        for name in changed:
            print(f"README.md: block {name!r} differs from {args.figures / (name + '.md')}")
        return 1 if changed else 0
    if changed:
        args.readme.write_text(new)
        print(f"README.md: rewrote {', '.join(changed)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
