"""A batch's work units: a run of one bag's records (a whole bag, or a chunk of it with the
frames before it replayed first), run in any process, and the track ids continued from chunk
to chunk so that a bag cut into chunks gives a whole run's records.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..config import pipeline_config
from ..heap import keep_freed_memory
from ..pipeline import (
    TRACK_ID_STRIDE,
)
from .common import BagOptions, BagSummary
from .inputs import open_image_topic, open_reader, typestore_with_dac_messages
from .processing import pair_records


@dataclass(frozen=True)
class Unit:
    """Records [start, stop) of one bag, replaying from ``warm_up`` (picklable); ``options``
    as :func:`~dac_ros.bags.processing.pair_records` takes them.
    """

    bag: str
    topic: str
    settings: dict
    options: BagOptions
    warm_up: int
    start: int
    stop: int


@dataclass
class UnitResult:
    """What a unit gives back: per pair (timestamp, [(output key, bytes)], matches, occluded,
    Tracks), and its counts and seconds of work.
    """

    records: list
    frames: int = 0
    resets: int = 0
    skipped: dict = field(default_factory=dict)
    seconds: float = 0.0  # the unit's own work, wherever it ran


def run_unit(unit: Unit) -> UnitResult:
    """Match one unit's records (in a worker process, or here)."""
    from ..ros_messages import MessageMatcher, typestore_types

    started = time.monotonic()
    store = typestore_with_dac_messages()
    reader = open_reader(Path(unit.bag), store)
    try:
        connections = open_image_topic(reader, unit.topic)
        frames = MessageMatcher(pipeline_config(unit.settings), typestore_types(store))
        summary = BagSummary()
        records = [
            (
                timestamp,
                data,
                len(pair.result.dac.matches),
                int(pair.result.not_visible1.sum() + pair.result.not_visible2.sum()),
                Tracks(
                    pair.result.sequence2,
                    pair.result.track_ids1,
                    pair.result.track_ids2,
                    pair.result.track_lengths2,
                ),
            )
            for timestamp, data, pair in pair_records(
                reader,
                connections,
                frames,
                summary,
                unit.options,
                start=unit.warm_up,
                stop=unit.stop,
                keep_from=unit.start,
            )
        ]
    finally:
        reader.close()
    return UnitResult(
        records, summary.frames, summary.resets, summary.skipped, time.monotonic() - started
    )


@dataclass(frozen=True)
class Tracks:
    """A pair's track ids: the current frame's sequence number, the previous and the current
    frame's ids, and the current frame's track lengths.
    """

    sequence: int
    previous_ids: np.ndarray  # (N1,) uint64
    ids: np.ndarray  # (N2,) uint64
    lengths: np.ndarray  # (N2,) uint32


def continue_tracks(records: list, boundary: Tracks | None, start: int, store) -> list:
    """A chunk's records with the track ids and lengths of a run from the start.

    The chunk's matcher started the tracks alive at record ``start - 1`` afresh: their ids are
    those of tracks born there (``(start - 1) * TRACK_ID_STRIDE + j + 1`` for feature j) and
    their lengths count from there. ``boundary`` is the previous chunk's last pair; when its
    current frame is record ``start - 1`` (the same frame, the same features), feature j's
    id and length there replace them. Records are re-serialized only where something changes.
    """
    if boundary is None or boundary.sequence != start - 1:
        return records
    born = np.uint64(start - 1)
    stride = np.uint64(TRACK_ID_STRIDE)

    def mapped(ids):
        ids = np.asarray(ids, np.uint64)
        restarted = ids // stride == born
        feature = (ids[restarted] % stride - np.uint64(1)).astype(np.int64)
        out = ids.copy()
        out[restarted] = boundary.ids[feature]
        return out, restarted, feature

    fixed = []
    for timestamp, data, matches, occluded, tracks in records:
        ids1, restarted1, _ = mapped(tracks.previous_ids)
        ids2, restarted2, feature2 = mapped(tracks.ids)
        if not restarted1.any() and not restarted2.any():
            fixed.append((timestamp, data, matches, occluded, tracks))
            continue
        lengths = np.asarray(tracks.lengths, np.uint32).copy()
        lengths[restarted2] += boundary.lengths[feature2] - np.uint32(1)
        rewritten = []
        for key, raw in data:
            if key == "correspondences":
                msg = store.deserialize_cdr(raw, "dac_ros/msg/Correspondences")
                msg.previous_track_ids = ids1
                msg.current_track_ids = ids2
                msg.current_track_lengths = lengths
                raw = bytes(store.serialize_cdr(msg, "dac_ros/msg/Correspondences"))
            rewritten.append((key, raw))
        fixed.append(
            (timestamp, rewritten, matches, occluded, Tracks(tracks.sequence, ids1, ids2, lengths))
        )
    return fixed


def init_worker() -> None:
    """Set up a worker process of the default pool: it leaves Ctrl-C to the parent, which
    stops the run cleanly; SIGTERM ends it (not the parent's handler, inherited by fork); it
    keeps the memory it frees (:func:`~dac_ros.heap.keep_freed_memory`); and
    it dies with the parent, even a parent killed by SIGKILL, instead of going on orphaned:
    Linux's ``PR_SET_PDEATHSIG`` where there is one, and everywhere a thread that watches
    for the parent process to change.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    keep_freed_memory()
    parent = os.getppid()
    if sys.platform.startswith("linux"):
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # 1: PR_SET_PDEATHSIG
    if os.getppid() != parent:  # the parent died before the above took effect
        os._exit(1)

    def watch():
        while os.getppid() == parent:
            time.sleep(1.0)
        os._exit(1)

    threading.Thread(target=watch, name="parent-watch", daemon=True).start()
