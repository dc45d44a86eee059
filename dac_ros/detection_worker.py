"""Detection in a process of its own, beside the matcher (the node's and dac_bag's ``threads``).

The frame pipeline spends about a fifth of a frame on detecting it (pre-smoothing, SUSAN, the
coarse level) and could do that for the next frame while it matches the pair before. On a
thread of the same process it does not pay: the matcher releases and re-takes the GIL
hundreds of times per frame (between its numba kernels and NumPy calls), and each time it can
wait for the other thread's Python code, so with a detection thread a frame took longer than
without one (``bench/node_speed.py``). A process has its own interpreter: the caller sends the
frame over a pipe and waits for the result without holding the GIL.

:class:`DetectionWorker` runs :func:`dac_ros.pipeline.detect_frame` in a spawned process (no
ROS in it), the track rescue's alignment included (it reads only the frame before's basis),
and gives back a :class:`~dac_ros.pipeline.FrameDetection` equal to the one made in this
process; :meth:`FrameMatcher.detect_ahead` takes it as ``worker``. One frame at a
time: :meth:`DetectionWorker.detect` is for one calling thread.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import threading
import time
from dataclasses import replace
from typing import Any

import numpy as np

from .budget import OverBudget
from .heap import keep_freed_memory

__all__ = ["DetectionWorker"]

#: Seconds to wait for the worker process to start (it loads the numba kernels) and to end.
START_TIMEOUT = 120.0
STOP_TIMEOUT = 5.0


class DetectionWorker:
    """A spawned process that detects frames for :meth:`FrameMatcher.detect_ahead`.

    :meth:`detect` raises :class:`~dac_ros.budget.OverBudget` as detection does, and
    ``RuntimeError`` when the process failed or died (the caller then detects the frame
    itself); the constructor raises ``RuntimeError`` when the process does not start.
    """

    def __init__(self) -> None:
        context = multiprocessing.get_context("spawn")  # no fork of a process with DDS threads
        self._connection, child = context.Pipe()
        self._process = context.Process(
            target=_serve, args=(child,), daemon=True, name="dac_detection"
        )
        self._process.start()
        child.close()
        self._lock = threading.Lock()
        if not self._connection.poll(START_TIMEOUT) or self._connection.recv() != "ready":
            self.close()
            raise RuntimeError("the detection process did not start")

    def detect(
        self,
        gray: np.ndarray,
        config: Any,
        window: list[float] | None,
        budget: float | None = None,
        ahead: dict[str, Any] | None = None,
    ) -> Any:
        """:func:`~dac_ros.pipeline.detect_frame` of ``gray`` in the worker process, within
        ``budget`` s if given, with ``ahead``'s keyword arguments (the rescue's); the result
        holds ``gray`` itself (so :meth:`FrameMatcher.process` knows it is this frame's), its
        ``basis`` an empty array for the frame (the caller puts a copy of ``gray`` there).
        """
        with self._lock:
            try:
                self._connection.send((gray, config, window, budget, ahead or {}))
                outcome, value = self._connection.recv()
            except (EOFError, OSError, BrokenPipeError) as error:
                raise RuntimeError(f"the detection process is gone ({error!r})") from None
        if outcome == "over_budget":
            raise OverBudget(value)
        if outcome != "ok":
            raise RuntimeError(f"detection in the worker process failed: {value}")
        return replace(value, gray=gray)

    def close(self) -> None:
        """End the process (it also ends when this process dies: its pipe then closes)."""
        with contextlib.suppress(OSError, BrokenPipeError):
            self._connection.send(None)
        self._process.join(STOP_TIMEOUT)
        if self._process.is_alive():
            self._process.terminate()
            self._process.join(STOP_TIMEOUT)
        self._connection.close()


def _serve(connection: Any) -> None:  # pragma: no cover - runs in the worker process
    import signal

    from .pipeline import detect_frame, warm_up

    # Ctrl-C reaches the whole process group: the parent ends this process (close, or its
    # pipe closing when it exits), so the worker does not die mid-frame with a traceback.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    import cv2

    cv2.setNumThreads(1)  # one core is this process's, the other the matcher's
    keep_freed_memory()
    warm_up()  # load the kernels before saying ready
    connection.send("ready")
    while True:
        try:
            request = connection.recv()
        except (EOFError, OSError):
            return
        if request is None:
            return
        gray, config, window, budget, ahead = request
        deadline = None if budget is None else time.perf_counter() + budget
        try:
            detection = detect_frame(gray, config, window, deadline, **ahead)
            # the caller puts its own array back: do not send the frame (or its copy) again
            nothing = np.empty((0, 0), np.uint8)
            basis = detection.basis
            reply: tuple[str, object] = (
                "ok",
                replace(
                    detection,
                    gray=nothing,
                    basis=None if basis is None else basis._replace(gray=nothing),
                    rescued_from=None,
                ),
            )
        except OverBudget as over:
            reply = ("over_budget", over.stage)
        except Exception as error:
            reply = ("error", repr(error))
        try:
            connection.send(reply)
        except (OSError, BrokenPipeError):
            return
