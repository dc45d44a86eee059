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
    #: Match the warm-up records in full (a pair depends on every frame before it:
    #: :func:`~dac_ros.pipeline.depends_on_history`), not only replay their stamps.
    replay_history: bool = False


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
    #: The replayed pair whose current frame is record ``start - 1`` (``replay_history``
    #: units): the tracks :func:`joined_tracks` joins to the previous unit's.
    boundary: Tracks | None = None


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
        boundary: list = []  # the replayed pair that ends at record start - 1

        def replayed(index: int, pair) -> None:
            if index == unit.start - 1:
                boundary.append(pair.result)

        records = [
            (
                timestamp,
                data,
                len(pair.result.dac.matches),
                int(pair.result.not_visible1.sum() + pair.result.not_visible2.sum()),
                pair_tracks(pair.result),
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
                describe_from=unit.warm_up if unit.replay_history else None,
                replayed=replayed,
            )
        ]
    finally:
        reader.close()
    return UnitResult(
        records,
        summary.frames,
        summary.resets,
        summary.skipped,
        time.monotonic() - started,
        pair_tracks(boundary[-1]) if unit.replay_history and boundary else None,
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
    keypoints: np.ndarray  # (N2, 2) float px, the current frame's


def pair_tracks(result) -> Tracks:
    """The :class:`Tracks` of a :class:`~dac_ros.pipeline.PairResult`."""
    return Tracks(
        result.sequence2,
        result.track_ids1,
        result.track_ids2,
        result.track_lengths2,
        np.asarray(result.keypoints2, np.float64).reshape(-1, 2),
    )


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
        lengths = np.zeros(len(ids), np.int64)
        lengths[restarted] = boundary.lengths[feature].astype(np.int64) - 1
        return out, restarted, lengths

    return _renamed_tracks(records, mapped, store)


#: A replayed chunk's track joins the previous chunk's track whose feature in the boundary
#: frame is its mutual nearest, within this (px); the features of the two runs there differ
#: (:func:`joined_tracks`).
JOIN_PX = 2.0


def joined_tracks(records: list, boundary: Tracks | None, own: Tracks | None, store) -> list:
    """A ``replay_history`` chunk's records with track ids continued from the previous chunk.

    Such a chunk matched its warm-up records in full, so its features of the boundary frame
    (record ``start - 1``: ``own``) are those of a run that started a few frames early, not
    the previous chunk's (``boundary``, its last pair): a stream's features carry where its
    tracks were placed before. Each of its tracks alive there takes the id and length of the
    previous chunk's track whose boundary feature is its mutual nearest within
    :data:`JOIN_PX`; the others start at the boundary frame (length 1 there) with ids
    ``(start - 1) * TRACK_ID_STRIDE + n + j + 1``, n the previous chunk's feature count in
    that frame (past every id born there; 0 where it ended no pair there), j the feature's
    index.
    """
    if own is None:  # no pair ended at the boundary frame: its tracks start there anyway
        return records
    if boundary is None or boundary.sequence != own.sequence:  # nor in the previous chunk
        none = np.zeros(0, np.uint64)
        boundary = Tracks(own.sequence, none, none, none.astype(np.uint32), own.keypoints[:0])
    partner = _mutual_nearest(own.keypoints, boundary.keypoints, JOIN_PX)
    joined = partner >= 0
    if len(boundary.ids) + len(own.ids) >= TRACK_ID_STRIDE:
        raise ValueError("too many features in the boundary frame for new track ids")
    first = np.uint64(own.sequence) * np.uint64(TRACK_ID_STRIDE) + np.uint64(len(boundary.ids))
    new_ids = first + np.arange(1, len(own.ids) + 1, dtype=np.uint64)
    new_ids[joined] = boundary.ids[partner[joined]]
    new_lengths = np.ones(len(own.ids), np.int64)
    new_lengths[joined] = boundary.lengths[partner[joined]]
    order = np.argsort(own.ids)
    sorted_ids, sorted_new = np.asarray(own.ids, np.uint64)[order], new_ids[order]
    delta = (new_lengths - np.asarray(own.lengths, np.int64))[order]

    def mapped(ids):
        ids = np.asarray(ids, np.uint64)
        at = np.minimum(np.searchsorted(sorted_ids, ids), max(len(sorted_ids) - 1, 0))
        known = (sorted_ids[at] == ids) if len(sorted_ids) else np.zeros(len(ids), bool)
        out = ids.copy()
        out[known] = sorted_new[at[known]]
        lengths = np.zeros(len(ids), np.int64)
        lengths[known] = delta[at[known]]
        return out, known, lengths

    return _renamed_tracks(records, mapped, store)


def _mutual_nearest(points: np.ndarray, others: np.ndarray, radius: float) -> np.ndarray:
    """(P,) int: for each of ``points`` (P, 2) the index of its nearest of ``others``
    (Q, 2), where each is the other's nearest and they lie within ``radius``; else -1.
    """
    partner = np.full(len(points), -1, np.int64)
    if not len(points) or not len(others):
        return partner
    distance = np.linalg.norm(points[:, None, :] - others[None, :, :], axis=-1)
    nearest = distance.argmin(axis=1)
    back = distance.argmin(axis=0)
    mutual = (back[nearest] == np.arange(len(points))) & (
        distance[np.arange(len(points)), nearest] <= radius
    )
    partner[mutual] = nearest[mutual]
    return partner


def _renamed_tracks(records: list, mapped, store) -> list:
    """``records`` with their track ids through ``mapped(ids) -> (ids, changed, length
    delta)``, the current lengths shifted by the delta; re-serialized only where changed.
    """
    fixed = []
    for timestamp, data, matches, occluded, tracks in records:
        ids1, changed1, _ = mapped(tracks.previous_ids)
        ids2, changed2, delta = mapped(tracks.ids)
        if not changed1.any() and not changed2.any():
            fixed.append((timestamp, data, matches, occluded, tracks))
            continue
        lengths = (np.asarray(tracks.lengths, np.int64) + delta).astype(np.uint32)
        rewritten = []
        for key, raw in data:
            if key == "correspondences":
                msg = store.deserialize_cdr(raw, "dac_ros/msg/Correspondences")
                msg.previous_track_ids = ids1
                msg.current_track_ids = ids2
                msg.current_track_lengths = lengths
                raw = bytes(store.serialize_cdr(msg, "dac_ros/msg/Correspondences"))
            rewritten.append((key, raw))
        renamed = Tracks(tracks.sequence, ids1, ids2, lengths, tracks.keypoints)
        fixed.append((timestamp, rewritten, matches, occluded, renamed))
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
