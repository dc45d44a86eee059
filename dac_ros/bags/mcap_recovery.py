"""Make an MCAP rosbag2 that was cut short (a full disk, a killed run) readable again.

An MCAP file is written front to back: a header, then records (schemas, channels, messages,
mostly inside chunks of about 1 MiB), and only at the close its summary section and footer,
which readers such as rosbags need, as they need the bag folder's ``metadata.yaml``. A file
cut before that is unreadable although almost all of it is intact. :func:`scan_mcap` reads the
records in order and keeps every whole one, inside a cut chunk too (uncompressed chunks: the
records before the cut are whole; a cut compressed chunk is lost), and stops at the first that
is cut or malformed. :func:`recover_bag` writes those messages into a new bag with rosbags'
writer (so its summary and ``metadata.yaml`` are rosbags' own), keeping only whole pairs of
``dac_bag``'s output (a pair's records share one timestamp; the last group is dropped when it
lacks some of the records every other pair has), checks that it opens with the counts written,
and only then puts it in place of the cut one.

Records, from the MCAP specification (little-endian; ``string`` = uint32 length + UTF-8,
``bytes`` = uint32 length + data, a record = uint8 opcode + uint64 length + content):
schema 0x03 (uint16 id, string name, string encoding, bytes data), channel 0x04 (uint16 id,
uint16 schema id, string topic, string message encoding, map metadata), message 0x05
(uint16 channel id, uint32 sequence, uint64 log time, uint64 publish time, data), chunk 0x06
(uint64 start, uint64 end, uint64 uncompressed size, uint32 crc, string compression,
uint64 length + records), footer 0x02, data end 0x0F.
"""

from __future__ import annotations

import contextlib
import shutil
import struct
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

from .common import BagError
from .removal import remove_output

MAGIC = b"\x89MCAP0\r\n"
OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK, OP_DATA_END = (
    0x02,
    0x03,
    0x04,
    0x05,
    0x06,
    0x0F,
)


RECORD_NAMES = {
    OP_SCHEMA: "a schema record",
    OP_CHANNEL: "a channel record",
    OP_MESSAGE: "a message record",
    OP_CHUNK: "a chunk",
}


class RecoveryError(Exception):
    """The bag cannot be recovered (the message says why)."""


@dataclass
class McapScan:
    """What :func:`scan_mcap` found: ``schemas`` id -> (name, encoding, data), ``channels``
    id -> (topic, schema id, message encoding), ``messages`` [(channel id, log time ns,
    data)] in file order, ``size`` (bytes), ``complete`` (the data section ended as a closed
    file's does), ``cut_at`` (the offset of the first record not read whole, else None) and
    ``reason`` (why reading stopped there).
    """

    size: int
    schemas: dict[int, tuple[str, str, bytes]] = field(default_factory=dict)
    channels: dict[int, tuple[str, int, str]] = field(default_factory=dict)
    messages: list[tuple[int, int, bytes]] = field(default_factory=list)
    complete: bool = False
    cut_at: int | None = None
    reason: str = ""


class _Cut(Exception):
    pass


def _string(buffer, offset: int) -> tuple[str, int]:
    (length,) = struct.unpack_from("<I", buffer, offset)
    end = offset + 4 + length
    if end > len(buffer):
        raise _Cut("a string runs past its record")
    return bytes(buffer[offset + 4 : end]).decode(), end


def _records(buffer, offset: int, end: int, scan: McapScan, nested: bool) -> int:
    """Read records of ``buffer[offset:end]`` into ``scan``; the offset after the last whole
    one. Raises _Cut (with the offset in ``args[1]``) at a cut or malformed record.
    """
    while offset < end:
        if offset + 9 > end:
            raise _Cut("a record header is cut", offset)
        opcode, length = struct.unpack_from("<BQ", buffer, offset)
        start, stop = offset + 9, offset + 9 + length
        if stop > end:
            cut = _Cut(
                f"{RECORD_NAMES.get(opcode, f'record 0x{opcode:02x}')} of {length} "
                f"bytes is cut after {end - start}",
                offset,
            )
            if opcode == OP_CHUNK and not nested:
                # the whole records of an uncompressed chunk before the cut
                with contextlib.suppress(_Cut, struct.error):
                    _chunk(buffer, start, end, scan, cut_short=True)
            raise cut
        try:
            if opcode == OP_SCHEMA:
                (key,) = struct.unpack_from("<H", buffer, start)
                name, at = _string(buffer, start + 2)
                encoding, at = _string(buffer, at)
                (size,) = struct.unpack_from("<I", buffer, at)
                scan.schemas[key] = (name, encoding, bytes(buffer[at + 4 : at + 4 + size]))
            elif opcode == OP_CHANNEL:
                key, schema = struct.unpack_from("<HH", buffer, start)
                topic, at = _string(buffer, start + 4)
                encoding, at = _string(buffer, at)
                scan.channels[key] = (topic, schema, encoding)
            elif opcode == OP_MESSAGE:
                channel, _, log_time = struct.unpack_from("<HIQ", buffer, start)
                if channel not in scan.channels:
                    raise _Cut(f"a message on unknown channel {channel}", offset)
                scan.messages.append((channel, log_time, bytes(buffer[start + 22 : stop])))
            elif opcode == OP_CHUNK and not nested:
                _chunk(buffer, start, stop, scan)
            elif opcode in (OP_DATA_END, OP_FOOTER) and not nested:
                scan.complete = True
                return stop
        except struct.error:
            raise _Cut(f"record 0x{opcode:02x} is malformed", offset) from None
        offset = stop
    return offset


def _chunk(buffer, start: int, stop: int, scan: McapScan, cut_short: bool = False) -> None:
    """The records of the chunk record ``buffer[start:stop]``; ``cut_short``: the chunk
    runs past ``stop`` (the end of the file), so only its records before it are read.
    """
    _, _, size, _ = struct.unpack_from("<QQQI", buffer, start)
    compression, at = _string(buffer, start + 28)
    (length,) = struct.unpack_from("<Q", buffer, at)
    records_end = at + 8 + length
    if records_end > stop and not cut_short:
        raise _Cut("a chunk's records run past it", start - 9)
    if compression:
        if cut_short:
            return  # a cut compressed chunk cannot be read
        try:
            from rosbags.rosbag2.storage_mcap import decompress  # zstd or lz4, as written

            records = decompress(bytes(buffer[at + 8 : records_end]), compression, size, 0)
        except Exception as error:
            raise _Cut(
                f"a {compression} chunk cannot be decompressed ({error})", start - 9
            ) from None
        _records(records, 0, len(records), scan, nested=True)
    else:
        _records(buffer, at + 8, min(records_end, stop), scan, nested=True)


def scan_mcap(path) -> McapScan:
    """Every whole record of the MCAP file ``path``, up to the first cut or malformed one.

    Raises
    ------
    RecoveryError
        Not an MCAP file (no magic), or cut inside its header.
    """
    data = Path(path).read_bytes()
    view = memoryview(data)
    scan = McapScan(size=len(data))
    if not data.startswith(MAGIC):
        raise RecoveryError(f"{path} is not an MCAP file (it does not start with the MCAP magic)")
    offset = len(MAGIC)
    try:
        _records(view, offset, len(data), scan, nested=False)
    except _Cut as cut:
        scan.reason, scan.cut_at = cut.args[0], cut.args[1] if len(cut.args) > 1 else None
    if not scan.channels:
        raise RecoveryError(
            f"{path} holds no whole channel record: nothing to recover"
            + (f" ({scan.reason})" if scan.reason else "")
        )
    return scan


@dataclass
class Recovery:
    """What :func:`recover_bag` did: ``messages`` kept (of ``found`` whole ones),
    ``pairs`` (timestamps kept), ``dropped`` (records of an incomplete last pair),
    ``size`` of the cut file and ``cut_at`` / ``reason`` where and why it stopped.
    """

    bag: Path
    found: int
    messages: int
    pairs: int
    dropped: int
    size: int
    cut_at: int | None
    reason: str

    def line(self) -> str:
        """One line for the command line: what was cut, and what the recovered bag holds."""
        where = (
            f"cut at byte {self.cut_at} of {self.size} ({self.reason})"
            if self.cut_at is not None
            else f"{self.size} bytes without a summary"
        )
        dropped = (
            f"; {self.dropped} records of an incomplete last pair dropped" if self.dropped else ""
        )
        return (
            f"{self.bag}: recovered {self.messages} messages ({self.pairs} pairs) from an "
            f"MCAP file {where}{dropped}"
        )


def needs_recovery(bag) -> bool:
    """True when ``bag`` is a rosbag2 folder with an MCAP file that rosbags cannot open (no
    ``metadata.yaml``, or a file without its summary).
    """
    bag = Path(bag)
    files = sorted(bag.glob("*.mcap")) if bag.is_dir() else []
    if not files:
        return False
    from rosbags.rosbag2 import Reader

    try:
        with Reader(bag):
            return False
    except Exception:
        return True


def pairs_held(bag) -> int:
    """How many whole pairs the cut MCAP bag folder ``bag`` holds (a read-only scan: it needs
    no disk space, so it works on the full disk that cut the file).
    """
    files = sorted(Path(bag).glob("*.mcap"))
    if len(files) != 1:
        return 0
    try:
        scan = scan_mcap(files[0])
        kept, _ = whole_pairs(scan.messages, scan.channels)
    except RecoveryError:
        return 0
    return len({message[1] for message in kept})


def whole_pairs(messages, channels) -> tuple[list, int]:
    """``messages`` without the records of an incomplete last timestamp group: (kept,
    dropped count). Every pair of ``dac_bag``'s output has records on each of its
    ``channels`` (all declared before the first pair), the same number each time; only the
    last group can be cut, and it is whole when it has a record on every channel and, with
    groups before it, as many on each as the first group.
    """
    groups: dict[int, list] = {}
    for message in messages:
        groups.setdefault(message[1], []).append(message)
    if not groups:
        return [], 0
    stamps = list(groups)
    last = Counter(m[0] for m in groups[stamps[-1]])
    whole = set(last) >= set(channels)
    if len(stamps) > 1:
        whole = whole and last == Counter(m[0] for m in groups[stamps[0]])
    if whole:
        return list(messages), 0
    return [m for m in messages if m[1] != stamps[-1]], len(groups[stamps[-1]])


def recover_bag(bag, *, store=None) -> Recovery:
    """Rewrite the cut MCAP bag folder ``bag`` from its whole records, in place (it needs
    free space for the copy, about the bag's size).

    The new bag is written to ``.<name>.recovering/`` beside it, checked (it opens, with every
    kept message), then swapped in; until then the cut bag is untouched. ``store``: a rosbags
    typestore for message types the schemas do not define (default: this package's).

    Raises
    ------
    RecoveryError
        ``bag`` is not an MCAP bag folder, opens already, or nothing in it can be read.
    """
    from rosbags.rosbag2 import Reader, StoragePlugin, Writer

    bag = Path(bag)
    files = sorted(bag.glob("*.mcap")) if bag.is_dir() else []
    if len(files) != 1:
        raise RecoveryError(
            f"{bag} is not a rosbag2 folder with one MCAP file ({len(files)} found)"
        )
    if not needs_recovery(bag):
        raise RecoveryError(f"{bag} opens as it is: nothing to recover")
    scan = scan_mcap(files[0])
    kept, dropped = whole_pairs(scan.messages, scan.channels)
    workspace = bag.with_name(f".{bag.name}.recovering")  # the new bag inside keeps its name
    try:
        remove_output(workspace, (bag,))  # a run that died while recovering left it
    except BagError as error:
        raise RecoveryError(str(error)) from None
    workspace.mkdir()
    target = workspace / bag.name
    if store is None:
        from .inputs import typestore_with_dac_messages

        store = typestore_with_dac_messages()
    try:
        writer = Writer(target, version=9, storage_plugin=StoragePlugin.MCAP)
        writer.open()
        connections = {}
        for key, (topic, schema, encoding) in scan.channels.items():
            msgtype, _, _msgdef = scan.schemas.get(schema, ("", "", b""))
            if msgtype not in store.fielddefs:
                raise RecoveryError(f"topic {topic}: message type {msgtype!r} is unknown")
            connections[key] = writer.add_connection(
                topic, msgtype, typestore=store, serialization_format=encoding or "cdr"
            )
        for channel, log_time, data in kept:
            writer.write(connections[channel], log_time, data)
        writer.close()
        with Reader(target) as reader:
            held = sum(1 for _ in reader.messages())
        if held != len(kept):
            raise RecoveryError(f"the rewritten bag holds {held} messages, not {len(kept)}")
    except RecoveryError:
        shutil.rmtree(workspace, ignore_errors=True)
        raise
    except Exception as error:
        shutil.rmtree(workspace, ignore_errors=True)
        raise RecoveryError(f"rewriting {bag} failed: {error}") from None
    bag.rename(workspace / (bag.name + ".cut"))
    target.rename(bag)
    shutil.rmtree(workspace)
    return Recovery(
        bag=bag,
        found=len(scan.messages),
        messages=len(kept),
        pairs=len({m[1] for m in kept}),
        dropped=dropped,
        size=scan.size,
        cut_at=scan.cut_at,
        reason=scan.reason,
    )
