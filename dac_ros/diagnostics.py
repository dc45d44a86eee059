"""``dac_node``'s health as one ``diagnostic_msgs/DiagnosticStatus`` on ``/diagnostics``.

What diagnostic_updater would publish (it has no wheel on the pip path): one status per node,
named ``"<node name>: feature matching"``, ``hardware_id`` the input image topic (the stream
this node's outputs describe), its counters as key/values, every ``diagnostics_period`` s.

The level is judged on the last :data:`WINDOW` s (counter differences between two snapshots),
so one bad second neither hides nor sticks:

- ERROR: subscribed, and no image arrived for ``no_image_warning`` s (the log warns at the
  same time); or images arrive but none of the window's gave a published pair while more than
  :data:`MIN_FRAMES` were offered (all rejected, failed or over the time budget).
- WARN: more than :data:`DROP_WARN` (10 %) of the frames offered in the window were dropped
  (keep-latest slot: processing slower than the camera) or lost in transport; or a frame in the
  window was rejected (undecodable), failed, or went over ``time_budget``.
- OK otherwise, also while a managed node is inactive (not subscribed: said in the message).
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

WINDOW = 5.0  # s: the span the level is judged on
DROP_WARN = 0.10  # fraction of the offered frames dropped or lost that makes a WARN
MIN_FRAMES = 3  # frames offered in the window before "none gave a pair" is an ERROR

#: The key/values of the gyro's counters (a node with an IMU).
GYRO_KEYS = {
    "used": "gyro: pairs predicted (since start)",
    "fallbacks": "gyro: pairs without the gyro (since start)",
    "refused": "gyro: IMU samples refused (since start)",
}


@dataclass(frozen=True)
class Health:
    """One judgement: ``level`` (a ``DiagnosticStatus`` level byte), ``message`` (one line),
    ``values`` (key -> text, in order).
    """

    level: bytes
    message: str
    values: dict[str, str]


class HealthMonitor:
    """Judges a :class:`~dac_ros.node.FrameStats` at each call of :meth:`judge`.

    ``counters`` names the cumulative counters of the stats object to difference over the
    window (``received``, ``lost``, ``dropped``, ``rejected``, ``failed``, ``over_budget``,
    ``pairs`` are used for the level; all are reported).
    """

    def __init__(self, counters, window: float = WINDOW):
        self.counters = tuple(counters)
        self.window = window
        self._snapshots: deque[tuple[float, dict[str, int]]] = deque()

    def reset(self) -> None:
        """Forget the window (a managed node re-activated: the gap is no drop)."""
        self._snapshots.clear()

    def _window_counts(self, stats, now: float) -> tuple[float, dict[str, int]]:
        """Counter increases over the last ``window`` s (or since the first snapshot), and the
        span they cover.
        """
        current = {name: getattr(stats, name) for name in self.counters}
        self._snapshots.append((now, current))
        while len(self._snapshots) > 1 and now - self._snapshots[1][0] >= self.window:
            self._snapshots.popleft()
        start, base = self._snapshots[0]
        return now - start, {name: current[name] - base[name] for name in self.counters}

    def judge(
        self,
        stats,
        *,
        active: bool,
        silent_for: float,
        silence_limit: float,
        input_topic: str,
        now: float | None = None,
    ) -> Health:
        """The health now. ``silent_for``: s since the last image (or since subscribing);
        ``silence_limit``: the ``no_image_warning`` setting (0 = never an ERROR for it).
        """
        now = time.monotonic() if now is None else now
        span, delta = self._window_counts(stats, now)
        values = self._values(stats, span, delta, input_topic)
        if not active:
            return Health(
                DiagnosticStatus.OK, "inactive: not subscribed, nothing processed", values
            )
        if silence_limit > 0 and silent_for > silence_limit:
            return Health(
                DiagnosticStatus.ERROR, f"no image for {silent_for:.0f} s on {input_topic}", values
            )
        offered = delta["received"] + delta["lost"]
        if offered > MIN_FRAMES and delta["pairs"] == 0 and delta["dropped"] < offered:
            return Health(
                DiagnosticStatus.ERROR,
                f"{offered} frames in the last {span:.0f} s and no pair published "
                f"({delta['rejected']} rejected, {delta['failed']} failed, "
                f"{delta['over_budget']} over the time budget)",
                values,
            )
        problems = []
        missing = delta["dropped"] + delta["lost"]
        if offered and missing > DROP_WARN * offered:
            problems.append(
                f"{100 * missing / offered:.0f} % of the frames dropped or lost "
                f"in the last {span:.0f} s ({delta['dropped']} dropped, "
                f"{delta['lost']} lost)"
            )
        for name, what in (
            ("rejected", "rejected (undecodable)"),
            ("failed", "failed in processing"),
            ("over_budget", "over the time budget"),
        ):
            if delta[name]:
                problems.append(f"{delta[name]} frame{'s' if delta[name] > 1 else ''} {what}")
        rate = delta["pairs"] / span if span > 0 else 0.0
        if problems:
            return Health(DiagnosticStatus.WARN, "; ".join(problems), values)
        if not stats.latency_ms:
            return Health(DiagnosticStatus.OK, "running, no pair yet", values)
        return Health(
            DiagnosticStatus.OK,
            f"{rate:.1f} pairs/s, latency p50 {np.percentile(stats.latency_ms, 50):.0f} ms",
            values,
        )

    def _values(self, stats, span: float, delta: dict[str, int], input_topic: str):
        values = {"input topic": input_topic, "window (s)": f"{span:.1f}"}
        offered = delta["received"] + delta["lost"]
        values["pairs per s (window)"] = f"{delta['pairs'] / span:.2f}" if span > 0 else "0"
        values["dropped or lost (window, %)"] = (
            f"{100 * (delta['dropped'] + delta['lost']) / offered:.1f}" if offered else "0"
        )
        if stats.latency_ms:
            p50, p95 = np.percentile(stats.latency_ms, [50, 95])
            values["latency p50 (ms)"] = f"{p50:.1f}"
            values["latency p95 (ms)"] = f"{p95:.1f}"
            values["processing median (ms)"] = f"{np.median(stats.process_ms):.1f}"
            values["matches median"] = f"{np.median(stats.matches):.0f}"
            values["epochs median"] = f"{np.median(stats.epochs):.0f}"
        for name in self.counters:
            values[f"{name.replace('_', ' ')} (since start)"] = str(getattr(stats, name))
        for name, count in (getattr(stats, "gyro", None) or {}).items():
            values[GYRO_KEYS[name]] = str(count)
        return values


def diagnostic_array(health: Health, *, name: str, hardware_id: str, stamp) -> DiagnosticArray:
    """The ``/diagnostics`` message of one status (``stamp``: a ``builtin_interfaces/Time``)."""
    status = DiagnosticStatus(
        level=health.level,
        name=name,
        message=health.message,
        hardware_id=hardware_id,
        values=[KeyValue(key=k, value=v) for k, v in health.values.items()],
    )
    array = DiagnosticArray(status=[status])
    array.header.stamp = stamp
    return array
