"""Writing a result bag: the exclusive lock on the output, the check that the output never
overwrites an input, the ``OUT.partial/`` folder with its ``PARTIAL.txt`` and its move into
place, and :class:`OutputBag` (the rosbags writer, with its metadata kept current so that an
interrupted run leaves a bag that opens).
"""

from __future__ import annotations

import contextlib
import os
import time
from pathlib import Path

from .common import (
    OUTPUT_TOPICS,
    BagError,
    BagOptions,
)
from .mcap_recovery import needs_recovery
from .removal import check_removable, remove_output


class OutputLock:
    """An exclusive lock on an output path, so that two runs never write one output.

    ``flock`` on the file ``lock_path`` (created, with the holder's pid in it): the kernel
    releases it when the holder ends however it ends, so a lock left by a killed run is
    taken over at once. The file is removed on :meth:`release`; a run that opened it just
    before checks that the file it locked is still the one at ``lock_path``.

    Raises
    ------
    BagError
        Another process holds the lock (its pid is named), or the file cannot be created or
        written (a full disk: no lock file is left behind then).
    """

    def __init__(self, lock_path: Path, what: str):
        import fcntl

        self.path = Path(lock_path)
        while True:
            try:
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            except OSError as error:
                raise BagError(
                    f"cannot create the lock file {self.path}: {error.strerror or error}"
                ) from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                holder = os.read(fd, 32).decode(errors="replace").strip() or "?"
                os.close(fd)
                raise BagError(
                    f"another dac_bag (pid {holder}) is writing {what}; wait for "
                    f"it to end (lock: {self.path})"
                ) from None
            try:
                same = os.fstat(fd).st_ino == os.stat(self.path).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)  # the holder removed it between our open and our lock: again
        try:
            os.ftruncate(fd, 0)
            os.write(fd, f"{os.getpid()}\n".encode())
        except OSError as error:
            with contextlib.suppress(OSError):
                self.path.unlink()
            os.close(fd)
            raise BagError(
                f"cannot write the lock file {self.path}: {error.strerror or error}"
            ) from None
        self._fd: int | None = fd

    def release(self) -> None:
        """Unlock, remove the lock file (if it is still ours) and close it; idempotent."""
        if self._fd is None:
            return
        with contextlib.suppress(OSError):
            self.path.unlink()
        os.close(self._fd)
        self._fd = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.release()
        return False


def check_output_location(
    input_bag: Path, output_bag: Path, partial_dir: Path, force: bool, protected=()
) -> None:
    """Refuse outputs that would overwrite or sit inside the input, or the other way round,
    outputs that are symbolic links (replacing a link's target, or the link, would
    surprise one user or another), and (with ``force``) existing outputs that
    :func:`remove_output` would not replace (``protected``, the input always among them).
    """
    source = input_bag.resolve()
    for path in (output_bag, partial_dir):
        if path.is_symlink():
            raise BagError(
                f"output {path} is a symbolic link (to {os.readlink(path)}); give "
                "the path it points to, or another output"
            )
        target = path.resolve()
        if target == source or source in target.parents or target in source.parents:
            raise BagError(
                f"output {path} overlaps the input bag {input_bag}: the input is "
                "only read, never replaced or written into; choose another --out"
            )
    if output_bag.exists() and not force:
        raise BagError(f"output {output_bag} exists; use --force to replace it")
    for path in (output_bag, partial_dir):
        check_removable(path, (*protected, input_bag, partial_dir.parent))
    if partial_dir.exists() and not force:
        raise BagError(
            f"{partial_dir} holds the output of an interrupted run; look at it or "
            "remove it, or use --force to replace it"
        )


def recover_interrupted_output(bag: Path) -> None:
    """An interrupted run's MCAP output that cannot be opened (cut short) is made readable
    (:func:`~dac_ros.bags.recover_bag`); the refusal that follows says so.
    """
    from .mcap_recovery import RecoveryError, recover_bag

    if not needs_recovery(bag):
        return
    try:
        line = recover_bag(bag).line()
    except RecoveryError as error:
        line = f"its MCAP file was cut short and cannot be recovered: {error}"
    note = bag.parent / "PARTIAL.txt"
    before = note.read_text().strip() + "\n" if note.exists() else ""
    mark_partial(bag.parent, f"{before}The next run found the MCAP file cut short: {line}")
    raise BagError(
        f"{bag.parent} holds the output of an interrupted run, now readable: "
        f"{line}. Look at it or remove it, or use --force to replace it"
    )


def mark_partial(partial_dir: Path, text: str) -> bool:
    """Say in ``partial_dir/PARTIAL.txt`` why the bag beside it is unfinished (written whole
    or not at all: :func:`write_text_atomic`). Returns whether it could be written; the disk
    that failed the bag may fail this too, and the folder's name says it then.
    """
    try:
        write_text_atomic(partial_dir / "PARTIAL.txt", text + "\n")
    except OSError:
        return False
    return True


def write_text_atomic(path: Path, text: str) -> None:
    """Write ``path`` whole or leave it as it was: a temporary file beside it, flushed, then
    renamed over it (so a full disk never leaves a 0-byte or cut file under its name).

    Raises
    ------
    OSError
        The file could not be written; the temporary file is removed and ``path`` is as it
        was.
    """
    path = Path(path)
    temporary = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(temporary, "w", newline="") as stream:
            stream.write(text)
            stream.flush()
            os.fsync(stream.fileno())
        os.replace(temporary, path)
    except BaseException:
        with contextlib.suppress(OSError):
            temporary.unlink()
        raise


def move_into_place(partial_dir: Path, output_bag: Path, protected=()) -> None:
    """Replace ``output_bag`` by the finished ``partial_dir/<name>`` and remove the folder.
    ``protected``: paths the replaced output may not be or contain (:func:`remove_output`);
    the partial folder always is one.
    """
    remove_output(output_bag, (*protected, partial_dir))
    (partial_dir / output_bag.name).rename(output_bag)
    partial_dir.rmdir()


#: Seconds between rewrites of an output bag's ``metadata.yaml`` while it is written.
METADATA_PERIOD = 0.5


class OutputBag:
    """A rosbag2 written pair by pair that stays openable and exact however the run ends.

    After each pair (:meth:`write_pair`) the sqlite3 storage commits (with
    ``synchronous=OFF``, as rosbag2's own sqlite3 default: no fsync, so it survives the
    process dying, not a power cut), and every :data:`METADATA_PERIOD` s ``metadata.yaml``
    is rewritten with the counts so far (a temporary file, then a rename; each rewrite costs
    about 7 ms), so a run killed by SIGKILL leaves a bag that opens with every pair written
    until then (its metadata may not count the last half second of them). A pair whose write
    fails (a full disk) is rolled back whole, records and counts, and the metadata rewritten,
    so the bag and its metadata agree. The MCAP
    storage streams chunks and has neither: a killed or cut MCAP run leaves a file without its
    summary section, which :mod:`dac_ros.bags.mcap_recovery` rewrites from its whole records
    (``dac_bag --recover``, or the next run of the same command).

    Parameters
    ----------
    path : Path
        The bag folder to create.
    store : rosbags typestore
        With this package's messages (:func:`typestore_with_dac_messages`).
    options : BagOptions
        Its ``storage``, and which optional outputs of :data:`OUTPUT_TOPICS` to add
        (:meth:`BagOptions.writes`); the correspondences and occlusion maps are always there.

    Raises
    ------
    BagError
        The bag cannot be created.
    """

    def __init__(self, path: Path, store, options: BagOptions):
        from rosbags.rosbag2 import StoragePlugin, Writer

        storage = options.storage
        plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        self.path = Path(path)
        self.writer = Writer(self.path, version=9, storage_plugin=plugin)
        try:
            self.writer.open()
            self.connections = {
                key: self.writer.add_connection(name, msgtype, typestore=store)
                for key, (name, msgtype) in OUTPUT_TOPICS.items()
                if options.writes(key)
            }
            self._metadata_written = 0.0
            self._database = sqlite_connection(self.writer) if storage == "sqlite3" else None
            if self._database is not None:
                self._database.commit()  # the schema; a pragma cannot change in a transaction
                self._database.execute("PRAGMA synchronous=OFF")
                self._write_metadata()
        except Exception as error:
            raise BagError(f"cannot write the output bag {path}: {error}") from None

    def write_pair(self, timestamp: int, records) -> None:
        """Write one pair's ``[(output key, serialized message), ...]`` at ``timestamp`` (ns).

        Raises
        ------
        BagError
            The write failed (a full disk, say); the pair is not in the bag, the bag still
            holds every earlier pair and can be closed.
        """
        writer = self.writer
        before = dict(writer.counts), writer.min_timestamp, writer.max_timestamp
        try:
            for key, data in records:
                writer.write(self.connections[key], timestamp, data)
            if self._database is not None:
                self._database.commit()
        except Exception as error:
            if self._database is not None:
                # a connection the failure broke has nothing to keep
                with contextlib.suppress(Exception):
                    self._database.rollback()
            writer.counts, writer.min_timestamp, writer.max_timestamp = before
            if self._database is not None:
                self._write_metadata()
            raise BagError(f"write failed: {error}") from None
        if (
            self._database is not None
            and time.monotonic() - self._metadata_written >= METADATA_PERIOD
        ):
            self._write_metadata()

    def _write_metadata(self) -> None:
        """``metadata.yaml`` for what is committed: rosbags' own ``close`` run on a copy of
        the writer whose storage does nothing, so the file is exactly what close writes.
        """
        import copy

        self._metadata_written = time.monotonic()
        snapshot = copy.copy(self.writer)
        storage = self.writer.storage
        if storage is None:  # not open (closed already)
            return
        snapshot.storage = _NoStorage(storage.path)  # type: ignore[assignment]  # closes only
        # a full disk: the previous metadata.yaml stays, a pair behind
        with contextlib.suppress(OSError):
            snapshot.close()

    def close(self) -> None:
        """Close the bag (its final metadata). Raises BagError if that fails; the metadata
        of the last written pair then stays.
        """
        try:
            self.writer.close()
        except Exception as error:
            advice = ""
            if self._database is None:  # MCAP: the summary section is missing
                advice = (
                    f"; its MCAP file has no summary: dac_bag --recover {self.path} "
                    "makes it readable (a re-run of the same command does too)"
                )
            raise BagError(f"closing the bag failed: {error}{advice}") from None


#: The rosbags releases whose sqlite3 writer keeps its connection as ``writer.storage.conn``
#: (not a public API; :func:`sqlite_connection` refuses to go on without it).
ROSBAGS_CHECKED = "0.10, 0.11"


def sqlite_connection(writer):
    """The ``sqlite3.Connection`` of an open rosbags sqlite3 ``Writer``, which
    :class:`OutputBag` commits after each pair. rosbags has no public API for it; if the
    attribute moves, this raises BagError instead of silently writing without commits.
    """
    import sqlite3

    connection = getattr(writer.storage, "conn", None)
    if not isinstance(connection, sqlite3.Connection):
        from importlib.metadata import version

        raise BagError(
            f"rosbags {version('rosbags')} no longer keeps its sqlite3 connection "
            f"as writer.storage.conn (checked with rosbags {ROSBAGS_CHECKED}), so "
            "pairs cannot be committed one by one: use --storage mcap, or rosbags "
            "< 0.12"
        )
    return connection


class _NoStorage:
    """Stands in for a rosbags storage in :meth:`OutputBag._write_metadata`."""

    def __init__(self, path: Path):
        self.path = path

    def close(self, version: int, metadata: str) -> None:
        pass
