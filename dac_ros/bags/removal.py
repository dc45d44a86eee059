"""Removing an earlier output, with the checks that keep a tool from removing anything else:
shared by the outputs of ``dac_bag`` and the recovery of an interrupted MCAP output.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

from .common import BagError

__all__ = ["check_removable", "remove_output"]


def remove_output(path: Path, protected) -> None:
    """Remove an earlier output (a bag folder, a ``.partial`` folder or a file) at ``path``.

    The check is made here, where the removal happens, whatever made the name: ``path``
    must name something (not ``.``, ``..`` or an empty name), and neither it nor the folder
    it resolves to may be, or contain, any of ``protected`` (the output folder, the lock
    file, the inputs): those are never removed. A folder is removed only if it is a bag
    (``metadata.yaml``), a ``.partial`` / recovery folder of this tool or empty, so
    ``--force`` replaces outputs, not a user's folder that happens to have the output's name.

    Raises
    ------
    BagError
        ``path`` is not one this tool may remove; nothing was removed.
    """
    path = Path(path)
    check_removable(path, protected)
    if not path.exists() and not path.is_symlink():
        return
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    else:
        path.unlink()


def check_removable(path: Path, protected) -> None:
    """BagError unless :func:`remove_output` may remove ``path`` (made before a run, so that
    an output that could not be replaced is refused before any work).
    """
    path = Path(path)
    if os.path.basename(os.path.normpath(path)) in ("", ".", ".."):  # "/", "x/..", "."
        raise BagError(f"refusing to remove {path}: it does not name an output")
    candidates = _absolute(path)
    for kept in protected:
        for kept_path in _absolute(Path(kept)):
            for candidate in candidates:
                if candidate == kept_path or candidate in kept_path.parents:
                    raise BagError(
                        f"refusing to remove {path}: it is or holds {kept}, which this "
                        "tool never removes"
                    )
    if path.is_dir() and not path.is_symlink():
        own = path.name.endswith((".partial", ".recovering")) or (path / "metadata.yaml").is_file()
        if not own and any(path.iterdir()):
            raise BagError(
                f"refusing to replace {path}: it is a folder but not a bag (no "
                "metadata.yaml); move it away or choose another output"
            )


def _absolute(path: Path) -> tuple[Path, Path]:
    """``path`` made absolute twice: with ``..`` folded lexically, and with links resolved."""
    return Path(os.path.abspath(path)), Path(os.path.realpath(path))
