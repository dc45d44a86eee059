"""Many bags on all cores, on any ``concurrent.futures`` executor, resumable.

:func:`process_bags` is what ``dac_bag IN... --out-dir DIR`` runs. Each input bag gets its own
output bag ``DIR/<name>`` through ``DIR/<name>.partial/`` (as :func:`~dac_ros.bags.
process_bag` does), and the run ends with a summary per bag, printed and written beside the
outputs as ``summary.json`` and ``summary.csv``.

**Work units.** A bag is cut into chunks of ``chunk_frames`` records when more than one
process works, so that one long bag keeps every core busy. A chunk starting at record s
first replays records ``s - WARM_UP_FRAMES`` to ``s - 1`` through the matcher without
output: the matcher's state is its previous frame and the median of its last
:data:`~dac_ros.pipeline.INTERVAL_WINDOW` frame intervals, so after the replay it equals
the state of a run from the start, and the chunk's pairs equal that run's. The replayed
records are only decoded and booked (``FrameMatcher.process(describe=False)``), except
record s - 1, whose features the first pair needs: a chunk costs one frame more. (A reset
storm inside the replay window could make the auto time-gap limit differ; frames of such a
bag are not consecutive anyway.) Sequence numbers are record indices, the same in any
chunking, and so are the ids of tracks that start inside a chunk
(:data:`~dac_ros.pipeline.TRACK_ID_STRIDE`); tracks alive at record s - 1 started there in the
chunk's matcher, so this process gives them the ids and lengths the previous chunk ended
with (:func:`continue_tracks`).

With the stream motion prior (``prior.mode`` stream, the default) or the track rescue
(``pipeline.rescue_alignment``, the default) a pair depends on every frame before it (the
motion and the tracks seen there: :func:`~dac_ros.pipeline.depends_on_history`). A bag is
then cut into chunks of :data:`HISTORY_CHUNK_FRAMES` records, each of which first matches the
:data:`HISTORY_WARM_UP_FRAMES` records before it in full, output dropped (``replay_history``).
That rebuilds the motion and a set of tracks, but not the whole run's: a rescued feature's
position carries its track's whole history, so a chunk's features are another valid set,
and its pairs are as good but not the same (``bench/long_bag.py``: correct matches per pair
within 0.2 % of a whole run's on 600 frames). Its tracks join the previous chunk's through the
boundary frame (:func:`~dac_ros.bags.units.joined_tracks`: mutual nearest features within
2 px keep their ids and lengths; the others start there, with ids past that frame's).
``whole_bags`` keeps every bag one unit: the outputs then equal a one-process run's.

Units run on the executor; this process writes their records, in order, into the output
bags: where nothing depends on history, the outputs equal a one-process run's record for
record, except ``processing_time_ms``, which is measured, and the track trails of
``--debug-image`` overlays, which start afresh in each chunk.

**Resuming.** A bag whose output exists complete is skipped (``status: skipped``); a
``.partial`` left by an interrupted run is redone; ``force`` redoes everything. A bag that
cannot be read, or whose unit fails, is reported (``failed``) and the others go on.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import os
import sys
import time
from collections import deque
from concurrent.futures import Executor, ProcessPoolExecutor
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Literal

from ..config import pipeline_config
from ..pipeline import (
    INTERVAL_WINDOW,
    depends_on_history,
    pipeline_threads,
)
from .common import STOP, BagError, BagOptions, BagSummary, Interrupted
from .inputs import open_image_topic, open_reader, typestore_with_dac_messages
from .outputs import (
    OutputBag,
    OutputLock,
    check_output_location,
    mark_partial,
    move_into_place,
    write_text_atomic,
)
from .removal import remove_output
from .units import Unit, UnitResult, continue_tracks, init_worker, joined_tracks, run_unit

__all__ = [
    "CHUNK_FRAMES",
    "HISTORY_CHUNK_FRAMES",
    "HISTORY_WARM_UP_FRAMES",
    "WARM_UP_FRAMES",
    "BagOutcome",
    "Outcomes",
    "check_out_dir",
    "find_bags",
    "output_names",
    "process_bags",
    "summary_table",
]

#: Records per work unit when bags are cut into chunks (a few seconds of work each).
CHUNK_FRAMES = 200
#: The lock file that keeps a second run out of an output folder while one writes there.
LOCK_NAME = ".dac_bag.lock"
#: The files this tool writes beside the outputs: no output may take one of their names.
SUMMARY_NAMES = ("summary.json", "summary.csv")
RESERVED_NAMES = (LOCK_NAME, *SUMMARY_NAMES)
#: Records a chunk replays before its first one: the interval window plus the previous frame.
WARM_UP_FRAMES = INTERVAL_WINDOW + 1
#: Records per unit, and records matched in full before a unit's first one, when a bag whose
#: pairs depend on their history (the stream prior, the track rescue) is cut: long chunks,
#: since each costs its warm-up again (``bench/bag_speed.py`` measures what the cut changes).
HISTORY_CHUNK_FRAMES = 300
HISTORY_WARM_UP_FRAMES = 20


#: A bag's outcome in a batch run: not started yet (or stopped before it), written whole,
#: written in part (a unit failed or the run was stopped), nothing written, or already done.
BagStatus = Literal["not started", "complete", "partial", "failed", "skipped"]


@dataclass
class BagOutcome:
    """One input bag's line of the run summary. ``status``: complete, skipped (its complete
    output existed), partial (interrupted or a unit failed after output was written: see
    ``PARTIAL.txt`` in the ``.partial`` folder), failed (nothing written), not started.
    ``seconds`` is the bag's own work (its units, wherever they ran, and the writing), so it
    does not depend on ``jobs``.
    """

    input: str
    output: str
    name: str = ""  # the output's path under the output folder (:func:`output_names`)
    status: BagStatus = "not started"
    frames: int = 0
    pairs: int = 0
    skipped_records: int = 0
    seconds: float = 0.0
    error: str = ""


class Outcomes(list):
    """:func:`process_bags`' result: a list of :class:`BagOutcome`, in input order, and
    ``summary_errors``, why ``summary.json`` or ``summary.csv`` could not be written (empty
    when both were).
    """

    def __init__(self, outcomes=()):
        super().__init__(outcomes)
        self.summary_errors: list[str] = []


def find_bags(inputs) -> list[Path]:
    """The bags among ``inputs``: each a bag (a rosbag2 folder with ``metadata.yaml``, or a
    ROS 1 ``.bag`` file) or a folder searched (recursively) for bags. BagError names an input
    that is neither.
    """
    bags: list[Path] = []
    for item in map(Path, inputs):
        if _is_bag(item):
            bags.append(item)
        elif item.is_dir():
            found = sorted(
                path
                for path in item.rglob("*")
                if _is_bag(path) and not any(_is_bag(parent) for parent in path.parents)
            )
            if not found:
                raise BagError(f"no bags in {item}")
            bags += found
        else:
            raise BagError(f"{item} is not a bag or a folder of bags")
    unique: dict[Path, Path] = {}
    for bag in bags:  # a bag given directly and inside a folder given too is done once
        unique.setdefault(bag.resolve(), bag)
    return list(unique.values())


def _is_bag(path: Path) -> bool:
    return (path.is_dir() and (path / "metadata.yaml").is_file()) or (
        path.is_file() and path.suffix == ".bag"
    )


def output_names(bags) -> list[str]:
    """The name (a relative path) of each bag's output under ``--out-dir``.

    A pure function of the bags' paths: each bag's path relative to the deepest folder that
    holds all of them, ``/``-separated, ``.bag`` dropped from ROS 1 files, so the outputs
    mirror the input layout (``dup/p/q/r/cam`` and ``dup/a/cam`` give ``p/q/r/cam`` and
    ``a/cam``); one bag gives its own name. Distinct bags give distinct names, except a ROS 1
    ``x.bag`` beside a rosbag2 folder ``x`` (or a bag inside another, both given): BagError
    names the two.

    A name is never empty, ``.`` or ``..`` (an output there would be the output folder or
    its parent), one of the tool's own files (:data:`RESERVED_NAMES`) or another output's
    ``.partial`` folder: a ROS 1 file whose name without ``.bag`` would be one keeps its
    whole name (``..bag``, ``summary.json.bag``); a rosbag2 folder of such a name is a
    BagError.

    Parameters
    ----------
    bags : sequence of str or Path
        Distinct bags (as :func:`find_bags` returns them).

    Returns
    -------
    list of str
    """
    paths = [Path(os.path.abspath(bag)) for bag in bags]
    if not paths:
        return []
    root = Path(os.path.commonpath([path.parent for path in paths]))
    names = []
    for path in paths:
        relative = path.relative_to(root).as_posix()
        if path.suffix == ".bag" and path.is_file() and _usable_name(relative[: -len(".bag")]):
            relative = relative[: -len(".bag")]
        names.append(relative)
    for bag, name in zip(bags, names, strict=True):
        if not _usable_name(name):
            raise BagError(
                f"the output of {bag} would be named {name!r}, which is the output folder, "
                "its parent or a file of this tool's; rename the bag or use --out"
            )
    first: dict[str, Path] = {}
    for bag, name in zip(bags, names, strict=True):
        if name in first:
            raise BagError(
                f"{first[name]} and {bag} would both be written to {name}; "
                "process one of them in another run"
            )
        first[name] = bag
    for bag, name in zip(bags, names, strict=True):  # one output inside another's folder
        for folder in Path(name).parents:
            if folder.as_posix() in first:
                raise BagError(
                    f"the output of {bag} ({name}) would lie inside the output of "
                    f"{first[folder.as_posix()]}; process them in two runs"
                )
        if name.endswith(".partial") and name[: -len(".partial")] in first:
            raise BagError(
                f"the output of {bag} ({name}) is where the output of "
                f"{first[name[: -len('.partial')]]} is written first; process them in two runs"
            )
    return names


def _usable_name(name: str) -> bool:
    """Whether ``name`` (``/``-separated, relative) can name an output under the folder."""
    parts = name.split("/")
    return name not in RESERVED_NAMES and all(part not in ("", ".", "..") for part in parts)


def check_out_dir(out_dir: Path, inputs, bags) -> None:
    """Refuse an output folder that is, or lies inside, an input (a bag or a folder given),
    or whose outputs would be the inputs themselves (the folder holding them, perhaps through
    a link): the summary would be written into the input. BagError; nothing is written.
    """
    target = Path(os.path.realpath(out_dir))
    for item in (*map(Path, inputs), *bags):
        source = Path(os.path.realpath(item))
        if target == source or source in target.parents:
            raise BagError(
                f"--out-dir {out_dir} is or lies inside the input {item}; inputs are only "
                "read: choose an output folder outside them"
            )
    for bag, name in zip(bags, output_names(bags), strict=True):
        if Path(os.path.realpath(target / name)) == Path(os.path.realpath(bag)):
            raise BagError(
                f"--out-dir {out_dir} holds the input {bag} itself (its output would "
                "replace it); inputs are only read: choose another output folder"
            )


def process_bags(
    inputs,
    out_dir,
    settings: dict | None = None,
    *,
    topic: str,
    options: BagOptions | None = None,
    executor: Executor | None = None,
    jobs: int | None = None,
    force: bool = False,
    chunk_frames: int | None = None,
    whole_bags: bool = False,
    progress=sys.stderr,
) -> Outcomes:
    """Run the pipeline over every bag of ``inputs``, one output bag each in ``out_dir``.

    Parameters
    ----------
    inputs : iterable of str or Path
        Bags, or folders searched for bags (:func:`find_bags`); only read.
    out_dir : str or Path
        Created if needed; gets one output bag per input, ``summary.json`` and ``summary.csv``.
    settings : dict, optional
        Flat pipeline settings (:data:`dac_ros.config.SETTINGS`).
    topic : str
        The image topic (the same in every bag).
    options : BagOptions, optional
        As for :func:`~dac_ros.bags.process_bag` (its camera_info topic resolved per bag: a
        bag without a requested one fails); ``threads`` is each unit's, in each process.
    executor : concurrent.futures.Executor, optional
        Where units run: a ``ProcessPoolExecutor``, a Dask ``Client.get_executor()``, ...;
        it is not shut down here. Default: a process pool of ``jobs`` processes, or this
        process when ``jobs`` is 1.
    jobs : int, optional
        Processes for the default pool (default: the number of cores). Bags are cut into
        chunks when more than one process works (always with an ``executor``).
    force : bool
        Redo bags whose complete output exists (else they are skipped).
    chunk_frames : int, optional
        Records per unit when cutting (default :data:`CHUNK_FRAMES`, or
        :data:`HISTORY_CHUNK_FRAMES` where pairs depend on their history).
    whole_bags : bool
        Never cut a bag: where pairs depend on their history (the defaults), the outputs
        then equal a one-process run's record for record, and one bag keeps one core busy.
    progress : text stream or None
        One line per finished bag (bags done, frames/s, ETA).

    Returns
    -------
    Outcomes
        A list of BagOutcome, in input order, with ``summary_errors`` (the summary files
        that could not be written, and why). KeyboardInterrupt and
        :class:`~dac_ros.bags.Interrupted` are re-raised after the bag being written is
        closed and marked partial and the summary files are written.

    Raises
    ------
    BagError
        Invalid settings or storage, an input that is not a bag, an output folder that
        another run is writing (its lock file is held), that is or lies inside an input or
        holds the inputs themselves, outputs that would get an unusable name
        (:func:`output_names`); nothing is written then.
    """
    options = BagOptions() if options is None else options
    if chunk_frames is not None and chunk_frames < 1:
        raise BagError(f"chunk_frames must be >= 1, got {chunk_frames!r}")
    try:
        pipeline_config(settings)
    except ValueError as error:
        raise BagError(str(error)) from None
    bags = find_bags(inputs)
    out_dir = Path(out_dir)
    check_out_dir(out_dir, inputs, bags)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise BagError(f"cannot create {out_dir}: {error.strerror or error}") from None
    STOP.clear()  # a stop asked of an earlier run in this process is not this one's
    lock = OutputLock(out_dir / LOCK_NAME, str(out_dir))  # one run per output folder
    try:
        options = replace(options, threads=pipeline_threads(options.threads))
        return _process(
            bags,
            out_dir,
            settings,
            topic,
            executor,
            jobs,
            options,
            force,
            None if whole_bags else chunk_frames or 0,
            progress,
        )
    finally:
        lock.release()


def _process(
    bags,
    out_dir,
    settings,
    topic,
    executor,
    jobs,
    options: BagOptions,
    force,
    chunk_frames,
    progress,
) -> Outcomes:
    """:func:`process_bags` once the output folder is locked (``options.threads`` resolved)."""
    jobs = max(1, int(jobs or os.cpu_count() or 1))
    names = output_names(bags)
    outputs = [out_dir / name for name in names]
    outcomes = Outcomes(
        BagOutcome(str(bag), str(out), name)
        for bag, out, name in zip(bags, outputs, names, strict=True)
    )
    cut = executor is not None or jobs > 1
    protected = (out_dir, out_dir / LOCK_NAME, *bags)  # never removed, whatever the names
    plans = []  # (outcome index, units)
    for index, (bag, out) in enumerate(zip(bags, outputs, strict=True)):
        units = _plan(
            bag,
            out,
            outcomes[index],
            topic,
            settings or {},
            options,
            force,
            chunk_frames if cut else None,
            protected,
        )
        if units:
            plans.append((index, units))
    own_pool = None
    if executor is None and jobs > 1:
        executor = own_pool = ProcessPoolExecutor(jobs, initializer=init_worker)
    try:
        _run(plans, outputs, outcomes, executor, jobs, options, progress, protected)
    finally:
        if own_pool is not None:
            for process in list(getattr(own_pool, "_processes", {}).values()):
                process.terminate()  # after an interrupt: do not wait for running units
            own_pool.shutdown(wait=True, cancel_futures=True)
        _write_summary(outcomes, out_dir)
    return outcomes


def _plan(
    bag: Path,
    out: Path,
    outcome: BagOutcome,
    topic,
    settings,
    options: BagOptions,
    force,
    chunk_frames,
    protected=(),
) -> list[Unit]:
    """The units of one bag, or none (skipped, or failed with the reason in ``outcome``);
    an output that may not be replaced (``protected``) fails it before any work.
    """
    partial = out.with_name(out.name + ".partial")
    if out.exists() and not force:
        outcome.status = "skipped"
        return []
    try:
        check_output_location(bag, out, partial, force=True, protected=protected)
        store = typestore_with_dac_messages()
        reader = open_reader(bag, store)
        try:
            count = sum(c.msgcount for c in open_image_topic(reader, topic))
        finally:
            reader.close()
    except BagError as error:
        outcome.status, outcome.error = "failed", str(error)
        return []
    history = depends_on_history(pipeline_config(settings))
    if chunk_frames is None:  # not cut
        step, warm_up = max(count, 1), 0
    elif history:
        step, warm_up = chunk_frames or HISTORY_CHUNK_FRAMES, HISTORY_WARM_UP_FRAMES
    else:
        step, warm_up = chunk_frames or CHUNK_FRAMES, WARM_UP_FRAMES
    return [
        Unit(
            str(bag),
            topic,
            settings,
            options,
            max(0, start - warm_up),
            start,
            min(start + step, count),
            replay_history=history and start > 0,
        )
        for start in range(0, max(count, 1), step)
    ]


def _run(plans, outputs, outcomes, executor, jobs, options, progress, protected) -> None:
    """Submit the units in order, at most 2 x jobs ahead of the one being written, and write
    each bag as its units complete (``protected``: paths no removal may touch).
    """
    queue = _UnitQueue(plans, executor, jobs)
    line = _BatchProgress(plans, progress)
    for index, units in plans:
        _write_bag(index, units, queue, outputs[index], outcomes[index], options, protected)
        line.bag_done(outcomes[index], units)


class _UnitQueue:
    """Every bag's units in order, submitted to the executor at most 2 x jobs ahead of the one
    being written (without an executor, each is run when it is asked for). Only the writing
    loop of :func:`_run`, in the calling thread, uses it.
    """

    def __init__(self, plans, executor: Executor | None, jobs: int):
        self._flat = [(index, unit) for index, units in plans for unit in units]
        self._pending: deque = deque()
        self._submitted = 0
        self._abandoned: set[int] = set()  # bags whose remaining units are not to run
        self._executor, self._jobs = executor, jobs

    def next_result(self) -> tuple[Unit, UnitResult]:
        """The next unit and its result, in order; raises _UnitFailed if the unit raised."""
        self._top_up()
        _, unit, future = self._pending.popleft()
        try:
            return unit, future.result() if future is not None else run_unit(unit)
        except (KeyboardInterrupt, Interrupted):
            raise
        except Exception as error:
            raise _UnitFailed(f"{type(error).__name__}: {error}") from None

    def abandon(self, index: int) -> None:
        """Run none of bag ``index``'s remaining units."""
        self._abandoned.add(index)
        while self._pending and self._pending[0][0] == index:
            future = self._pending.popleft()[2]
            if future is not None:
                future.cancel()

    def cancel_all(self) -> None:
        for _, _, future in self._pending:
            if future is not None:
                future.cancel()

    def _top_up(self) -> None:
        while self._submitted < len(self._flat) and len(self._pending) < 2 * self._jobs:
            index, unit = self._flat[self._submitted]
            self._submitted += 1
            if index not in self._abandoned:
                future = self._executor.submit(run_unit, unit) if self._executor else None
                self._pending.append((index, unit, future))


def _write_bag(
    index, units, queue: _UnitQueue, out: Path, outcome: BagOutcome, options, protected
) -> None:
    """Write bag ``index``'s output from its units' results through ``OUT.partial/``; fills
    ``outcome``. A unit that failed, a bag error or an OSError leave the output partial (or
    none, without a pair) and abandon the bag's other units; an interrupt propagates.
    """
    partial = out.with_name(out.name + ".partial")
    work = 0.0  # this bag's own seconds: its units' work and the writing here, not the
    summary = BagSummary()  # waits for units of other bags running beside it
    bag = None
    try:
        remove_output(partial, protected)
        partial.mkdir(parents=True)
        store = typestore_with_dac_messages()
        bag = OutputBag(partial / out.name, store, options)
        boundary = None
        for _ in units:
            unit, result = queue.next_result()
            writing = time.monotonic()
            if unit.replay_history:
                records = joined_tracks(result.records, boundary, result.boundary, store)
            else:
                records = continue_tracks(result.records, boundary, unit.start, store)
            try:
                for timestamp, data, _matches, _occluded, tracks in records:
                    bag.write_pair(timestamp, data)
                    summary.pairs += 1
                    boundary = tracks
            finally:  # a unit whose writing failed was read and matched all the same
                summary.merge(result.frames, result.resets, result.skipped)
                work += result.seconds + time.monotonic() - writing
        bag.close()
        bag = None
        move_into_place(partial, out, protected)
        outcome.status = "complete"
    except (KeyboardInterrupt, Interrupted) as stop:
        if out.exists() and not (partial / out.name).exists():
            outcome.status = "complete"  # the signal came after the output was moved
            _discard(partial, protected)
        else:
            _close_partial(
                bag,
                partial,
                summary,
                outcome,
                "interrupted" if isinstance(stop, KeyboardInterrupt) else str(stop),
            )
        queue.cancel_all()
        raise
    except (BagError, _UnitFailed, OSError) as error:
        _close_partial(bag, partial, summary, outcome, str(error))
        outcome.status = "partial" if summary.pairs else "failed"
        if not summary.pairs:
            _discard(partial, protected)
            outcome.error = str(error)
        queue.abandon(index)
    finally:
        outcome.frames, outcome.pairs = summary.frames, summary.pairs
        outcome.skipped_records = summary.skipped_records
        outcome.seconds = round(work, 3)


class _BatchProgress:
    """One line per finished bag on ``stream`` (None: silent): its frames, pairs, seconds and
    frames/s (its own; none for a bag that failed or was skipped), and the time the bags left
    need at the rate of those done so far.
    """

    def __init__(self, plans, stream):
        self._stream, self._bags = stream, len(plans)
        self._started = time.monotonic()
        self._total = sum(unit.stop - unit.start for _, units in plans for unit in units)
        self._done_frames = self._done_bags = 0

    def bag_done(self, outcome: BagOutcome, units) -> None:
        self._done_bags += 1
        self._done_frames += sum(unit.stop - unit.start for unit in units)
        if self._stream is None:
            return
        elapsed = time.monotonic() - self._started
        line = f"dac_bag: [{self._done_bags}/{self._bags}] {outcome.name}: {outcome.status}"
        if outcome.status in ("complete", "partial") and outcome.frames:
            line += f", {outcome.frames} frames, {outcome.pairs} pairs in {outcome.seconds:.1f} s"
            if outcome.seconds > 0:
                line += f" ({outcome.frames / outcome.seconds:.1f} frames/s)"
        elif outcome.error:
            line += f" ({outcome.error})"
        left = self._total - self._done_frames
        if left > 0 and self._done_frames and elapsed > 0:
            line += f"; ETA {left / (self._done_frames / elapsed):.0f} s"
        print(line, file=self._stream, flush=True)


class _UnitFailed(Exception):
    pass


def _discard(partial: Path, protected) -> None:
    """Remove a ``.partial`` folder this run made and no longer needs, if it may be."""
    with contextlib.suppress(BagError, OSError):
        remove_output(partial, protected)


def _close_partial(
    bag, partial: Path, summary: BagSummary, outcome: BagOutcome, reason: str
) -> None:
    """Close an unfinished output so it opens, and say so in ``PARTIAL.txt``; a bag stopped
    before its ``.partial`` folder was made is "not started" (a signal between two bags).
    """
    outcome.error = reason
    if bag is not None:
        with contextlib.suppress(Exception):
            bag.close()
    if not partial.exists():
        outcome.status = "not started"
        return
    outcome.status = "partial"
    if not mark_partial(
        partial,
        f"Stopped ({reason}); this bag holds the {summary.pairs} pairs "
        "written until then. A re-run redoes it.",
    ):
        outcome.error = f"{reason}; its PARTIAL.txt could not be written"


def _write_summary(outcomes: Outcomes, out_dir: Path) -> None:
    """``summary.json`` and ``summary.csv`` in ``out_dir``: one entry per input bag, each
    written whole or not at all (:func:`~dac_ros.bags.outputs.write_text_atomic`). Where one
    cannot be written, that is said on stderr and in ``outcomes.summary_errors``.
    """
    rows = [asdict(outcome) for outcome in outcomes]
    table = io.StringIO(newline="")
    writer = csv.DictWriter(table, fieldnames=list(BagOutcome.__dataclass_fields__))
    writer.writeheader()
    writer.writerows(rows)
    contents = {"summary.json": json.dumps(rows, indent=2) + "\n", "summary.csv": table.getvalue()}
    for name, text in contents.items():
        path = out_dir / name
        try:
            write_text_atomic(path, text)
        except OSError as error:
            outcomes.summary_errors.append(f"cannot write the summary {path}: {error}")
            print(f"dac_bag: {outcomes.summary_errors[-1]}", file=sys.stderr)


def summary_table(outcomes: list[BagOutcome]) -> str:
    """The run summary as a text table, a row per bag named by its output (unique)."""
    width = max([len("output"), *(len(o.name or Path(o.output).name) for o in outcomes)])
    lines = [f"{'output':{width}} {'status':12} {'frames':>7} {'pairs':>7} {'skipped':>7} {'s':>7}"]
    for outcome in outcomes:
        lines.append(
            f"{outcome.name or Path(outcome.output).name:{width}} {outcome.status:12} "
            f"{outcome.frames:7d} {outcome.pairs:7d} {outcome.skipped_records:7d} "
            f"{outcome.seconds:7.1f}" + (f"  {outcome.error}" if outcome.error else "")
        )
    return "\n".join(lines)
