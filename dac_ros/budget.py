"""One time budget for a whole frame: a deadline that every stage checks.

The node gives each frame ``time_budget`` seconds. :func:`check` is called between the
stages of the pipeline (decoding, pre-smoothing, detection, attributes, normalisation) and
between blocks of work inside the long ones (:data:`BLOCK` candidates or features at a
time), so a frame that cannot finish in time stops within about one block's time of its
deadline, whatever the settings. DAC itself takes the same deadline (:func:`dac_ros.dac.match`)
and returns its matches so far; before DAC, :class:`OverBudget` is raised and the frame is
skipped (:meth:`dac_ros.pipeline.FrameMatcher.process`).
"""

from __future__ import annotations

import time
from collections.abc import Iterator

__all__ = ["BLOCK", "OverBudget", "blocks", "check"]

#: Work items (candidate pixels, features) between two deadline checks inside a stage.
BLOCK = 1 << 16


class OverBudget(Exception):
    """The frame's deadline passed in ``stage`` (a name for logs: "detection", ...)."""

    def __init__(self, stage: str):
        super().__init__(f"over the time budget in {stage}")
        self.stage = stage


def check(deadline: float | None, stage: str) -> None:
    """Raise :class:`OverBudget` if ``deadline`` (a ``time.perf_counter()`` value) passed."""
    if deadline is not None and time.perf_counter() > deadline:
        raise OverBudget(stage)


def blocks(
    count: int, deadline: float | None, stage: str, size: int | None = None
) -> Iterator[slice]:
    """``slice`` objects covering ``range(count)`` in steps of ``size`` (default
    :data:`BLOCK`, read at each call), checking the deadline before each (so the caller's
    loop stops at the first block after it).
    """
    size = BLOCK if size is None else size
    for start in range(0, count, size):
        check(deadline, stage)
        yield slice(start, min(start + size, count))
