"""The node's runtime pieces, free of the node class: the keep-latest mailbox between the
subscription callback and the worker (:class:`LatestSlot`), the hand-over from the detection
thread (:class:`Handoff`), the counters (:class:`FrameStats`), the signal handling
(:class:`ShutdownSignals`) and the kernels' compile at start-up (:func:`kernels_ready`).

Who owns what: the subscription callback (the executor's thread) only puts into the slot and
counts ``received``/``dropped``/``lost``; the worker thread takes from it (or from the hand-off)
and owns everything else of a frame. Requests from callbacks (a reset, changed settings) are
stored in one attribute each and taken by the worker before its next frame (one writer, one
reader, a reference assignment: atomic under the GIL).
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Any, NoReturn, get_args

import numpy as np

from ..kernel_cache import compiling_notice, uncached_kernels
from ..pipeline import warm_up
from ..prior import PriorSource


class LatestSlot:
    """The mailbox between the subscription callback and the worker: up to ``depth`` items
    wait, in arrival order (depth 1, the default: keep-latest).

    :meth:`put` stores an item; when ``depth`` wait already, the oldest of them is dropped
    and returned (else None). :meth:`take` blocks until an item is there and ``earliest`` (a
    ``time.monotonic()`` value, or a function giving it, asked again at each :meth:`put` and
    :meth:`wake`) has passed, and returns the oldest waiting item; with ``newest`` (a rate
    limit: frames beyond it are dropped) the newest, the others dropped; None once
    :meth:`close` is called. ``on_drop(item)`` is called (outside the lock) with every item
    dropped either way.
    """

    def __init__(self, depth: int = 1, on_drop: Callable[[Any], None] | None = None):
        if depth < 1:
            raise ValueError(f"depth must be >= 1, got {depth}")
        self.depth = depth
        self._items: deque = deque()
        self._closed = False
        self._changed = threading.Condition()
        self._on_drop = on_drop

    def put(self, item):
        """Store ``item``; returns the oldest waiting one it pushed out (dropped) or None."""
        with self._changed:
            self._items.append(item)
            replaced = self._items.popleft() if len(self._items) > self.depth else None
            self._changed.notify()
        if replaced is not None and self._on_drop is not None:
            self._on_drop(replaced)
        return replaced

    def take(self, earliest: float | Callable[[], float] = 0.0, newest: bool = False):
        """Wait for an item and for ``earliest`` (monotonic s, or a function giving it: a
        rate limit that may change while this waits), then take the oldest waiting item (with
        ``newest``: the newest, dropping the others); None once closed.
        """
        due = earliest if callable(earliest) else lambda: earliest
        with self._changed:
            self._changed.wait_for(lambda: bool(self._items) or self._closed)
            while not self._closed and time.monotonic() < due():
                self._changed.wait(timeout=due() - time.monotonic())
            if self._closed:
                return None
            dropped = []
            if newest:
                while len(self._items) > 1:
                    dropped.append(self._items.popleft())
            item = self._items.popleft()
        if self._on_drop is not None:
            for old in dropped:
                self._on_drop(old)
        return item

    def wake(self) -> None:
        """Make a waiting :meth:`take` ask its ``earliest`` again (a parameter changed)."""
        with self._changed:
            self._changed.notify_all()

    @property
    def occupied(self) -> bool:
        """Whether an item waits to be taken."""
        return bool(self._items)

    @property
    def waiting(self) -> int:
        """How many items wait to be taken."""
        return len(self._items)

    def close(self) -> None:
        """Wake the taker: it returns None from now on."""
        with self._changed:
            self._closed = True
            self._changed.notify_all()


class Handoff:
    """Depth-1 hand-over from the detection thread to the worker: :meth:`put` waits until the
    item before was taken, :meth:`take` until an item is there; both return None / False once
    :meth:`close` is called.
    """

    def __init__(self):
        self._item = None
        self._closed = False
        self._changed = threading.Condition()

    def put(self, item) -> bool:
        """Wait until the item before was taken, then store ``item``; False once closed."""
        with self._changed:
            self._changed.wait_for(lambda: self._item is None or self._closed)
            if self._closed:
                return False
            self._item = item
            self._changed.notify_all()
            return True

    def take(self):
        """Wait for an item and take it; None once closed."""
        with self._changed:
            self._changed.wait_for(lambda: self._item is not None or self._closed)
            if self._closed:
                return None
            item, self._item = self._item, None
            self._changed.notify_all()
            return item

    def wait_taken(self) -> bool:
        """Wait until no item waits to be taken; False once closed."""
        with self._changed:
            self._changed.wait_for(lambda: self._item is None or self._closed)
            return not self._closed

    def close(self) -> None:
        """Wake both sides: put returns False and take None from now on."""
        with self._changed:
            self._closed = True
            self._changed.notify_all()


class FrameStats:
    """Counters and rolling per-frame figures for the statistics line and the summary.

    Counters (since start): ``received`` (frames that reached the callback), ``lost``
    (frames the publisher sent that never arrived: gaps in its sequence numbers),
    ``dropped`` (overwritten in the keep-latest slot), ``rejected`` (undecodable), ``failed``
    (processing raised), ``resets``, ``over_budget`` (frames over the time budget: cut in DAC and
    published as not converged, or skipped before DAC),
    ``processed`` and ``pairs``.
    """

    COUNTERS = (
        "received",
        "lost",
        "dropped",
        "rejected",
        "failed",
        "resets",
        "over_budget",
        "processed",
        "pairs",
    )

    def __init__(self, window: int = 300):
        self.latency_ms: deque[float] = deque(maxlen=window)
        self.process_ms: deque[float] = deque(maxlen=window)
        self.matches: deque[int] = deque(maxlen=window)
        self.occluded: deque[int] = deque(maxlen=window)
        self.epochs: deque[int] = deque(maxlen=window)
        self.priors: deque[str] = deque(maxlen=window)  # PairResult.motion_prior of each pair
        self.priors_rejected = 0  # motion priors dropped by their check, since start
        self.received = self.lost = self.dropped = self.rejected = self.failed = 0
        self.resets = self.over_budget = self.processed = self.pairs = 0
        self.busy_since: float | None = None  # monotonic start of the frame being processed
        #: With an IMU: pairs given the gyro's rotation, and pairs left without it (reasons
        #: in the log); None without an IMU.
        self.gyro: dict[str, int] | None = None
        self._period_start = time.monotonic()
        self._period_pairs = 0

    def add_pair(self, result, latency_ms: float) -> None:
        """Count a published pair (a :class:`~dac_ros.pipeline.PairResult`) and its figures."""
        self.pairs += 1
        self.latency_ms.append(latency_ms)
        self.process_ms.append(result.timings_ms["total"] + result.timings_ms["detect_ahead"])
        self.matches.append(len(result.matches))
        self.occluded.append(int(result.not_visible1.sum() + result.not_visible2.sum()))
        self.epochs.append(result.dac.epochs)
        self.priors.append(result.motion_prior)
        self.priors_rejected += result.priors_rejected

    def counts(self) -> str:
        """The counters since start as text (and the gyro's, with an IMU)."""
        text = ", ".join(
            f"{getattr(self, name)} {name.replace('_', ' ')}" for name in self.COUNTERS
        )
        if self.gyro is not None:
            text += (
                f"; gyro: {self.gyro['used']} pairs predicted, {self.gyro['fallbacks']} without it"
            )
        return text

    def line(self) -> str:
        """The periodic statistics: rates over the period since the previous line, medians
        over the last ``window`` pairs, and the counters.
        """
        now = time.monotonic()
        elapsed = max(now - self._period_start, 1e-9)
        fps = (self.pairs - self._period_pairs) / elapsed
        self._period_start, self._period_pairs = now, self.pairs
        busy = ""
        if self.busy_since is not None and now - self.busy_since > 1.0:
            busy = f"busy on one frame for {now - self.busy_since:.0f} s; "
        if not self.latency_ms:
            return f"{busy}no pair processed yet; {self.counts()}"
        lat = np.percentile(self.latency_ms, [50, 95])
        return (
            f"{busy}{fps:.1f} pairs/s over the last {elapsed:.0f} s; last "
            f"{len(self.latency_ms)} pairs: latency p50 {lat[0]:.1f} ms p95 {lat[1]:.1f} ms,"
            f" processing median {np.median(self.process_ms):.1f} ms, matches median "
            f"{np.median(self.matches):.0f}, occluded (both frames) median "
            f"{np.median(self.occluded):.0f},"
            f" epochs median {np.median(self.epochs):.0f}, {self.prior_counts()};"
            f" {self.counts()}"
        )

    def prior_counts(self) -> str:
        """Where the motion priors of the last pairs came from, e.g.
        ``priors: 297 stream, 3 coarse (2 rejected since start)``.
        """
        sources = [name for name in (*get_args(PriorSource), "none") if name in self.priors]
        counts = ", ".join(
            f"{self.priors.count(name)} {'cold' if name == 'none' else name}" for name in sources
        )
        return f"priors: {counts} ({self.priors_rejected} rejected since start)"

    def summary(self) -> str:
        """The shutdown line: latency and matches medians over the window, and the counters."""
        if not self.latency_ms:
            return f"no pair processed; {self.counts()}"
        return (
            f"latency p50 {np.percentile(self.latency_ms, 50):.1f} ms, matches median "
            f"{np.median(self.matches):.0f} (last {len(self.latency_ms)} pairs); "
            f"{self.counts()}"
        )


class ShutdownSignals:
    """SIGINT and SIGTERM without races (rclpy's own handlers are not installed).

    A signal only records itself in :attr:`received`: the start-up (the kernels' compile
    included) and the spin loop, woken at least every ``SPIN_PERIOD`` s, look at it and end,
    and the node shuts down in order. Nothing is interrupted half-way, and SIGTERM (``docker
    stop``, systemd) gets the same clean shutdown and summary as Ctrl-C.
    """

    def __init__(self, received: str | None = None):
        """``received``: a signal that came before (its name), as if it came now."""
        self.received: str | None = received
        for signum in (signal.SIGINT, signal.SIGTERM):
            signal.signal(signum, self._handle)

    def _handle(self, signum, frame) -> None:
        self.received = signal.Signals(signum).name


SPIN_PERIOD = 0.1  # s: the longest a signal waits to be noticed while spinning


def kernels_ready(logger, config, stopping: Callable[[], bool]) -> bool:
    """Compile (or load) the numba kernels for ``config`` (a
    :class:`~dac_ros.config.PipelineConfig`, None: the defaults) in a thread, with the notice of
    :func:`~dac_ros.kernel_cache.compiling_notice` first when the cache lacks any; False as
    soon as ``stopping()`` (a signal came) while they compile, True once they are ready.

    numba cannot be interrupted inside a compile (an exception there leaves its cache
    library half built), so the main thread only watches: a stop abandons the thread.
    """
    missing = uncached_kernels()
    if missing:
        logger.info(compiling_notice(missing))
    failure: list[BaseException] = []

    def compile_kernels() -> None:
        try:
            warm_up(config, progress=lambda step: logger.debug(f"kernels warmed up: {step}"))
        except BaseException as error:  # re-raised in the main thread
            failure.append(error)

    thread = threading.Thread(target=compile_kernels, name="dac_warm_up", daemon=True)
    thread.start()
    while thread.is_alive():
        thread.join(SPIN_PERIOD)
        if thread.is_alive() and stopping():
            return False
    if failure:
        raise failure[0]
    if missing:
        logger.info("the matcher's kernels are compiled and cached")
    return True


def abandon_compiling() -> NoReturn:
    """End the process with status 0 while a kernel may still compile in its thread: an
    interpreter shutdown would run under it. numba writes each cache file whole (a temporary
    file, then a rename), so what it saved stays valid and the next start compiles the rest.
    """
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)
