"""Hostile input bags: a message definition that cannot be read costs only its own topic, a
huge type name is echoed short, and a record that cannot be read (an MCAP chunk whose checksum
does not match) is a clear error with a non-zero exit, in dac_bag and dac_play alike.
"""

import os
import struct
import subprocess
import sys

import pytest

from dac_ros.bags import BagError, process_bag, typestore_with_dac_messages
from dac_ros.testing import astronaut_sequence, write_image_bag

pytestmark = pytest.mark.bags

BIN = os.path.dirname(sys.executable)
TOPIC = "/camera/image_raw"
SEPARATOR = "=" * 80 + "\n"


def nested_definition(levels: int) -> str:
    """A ``.msg`` definition of ``deep/msg/L0`` holding ``deep/L1``, ... ``levels`` deep."""
    parts = ["deep/L1 next\n"]
    parts += [f"{SEPARATOR}MSG: deep/L{k}\ndeep/L{k + 1} next\n" for k in range(1, levels)]
    parts.append(f"{SEPARATOR}MSG: deep/L{levels}\nint32 x\n")
    return "".join(parts)


def digest(msgtype: str, msgdef: str) -> str:
    """The RIHS01 hash of a readable definition, as rosbag2 records it."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.EMPTY)
    store.register(get_types_from_msg(msgdef, msgtype))
    return store.hash_rihs01(msgtype)


def bag_with_a_bad_topic(path, msgtype: str, msgdef: str, image_type: str | None = None):
    """Three image frames on TOPIC and, on ``/other``, records of ``msgtype`` defined by
    ``msgdef`` (written as given: rosbags does not parse it when writing).
    """
    from rosbags.rosbag2 import Writer

    store = typestore_with_dac_messages()
    Image = store.types["sensor_msgs/msg/Image"]
    Header, Time = store.types["std_msgs/msg/Header"], store.types["builtin_interfaces/msg/Time"]
    with Writer(path, version=9) as writer:
        if image_type is None:
            images = writer.add_connection(TOPIC, Image.__msgtype__, typestore=store)
        else:
            images = writer.add_connection(
                TOPIC, image_type, msgdef="int32 x\n", rihs01=digest(image_type, "int32 x\n")
            )
        other = writer.add_connection("/other", msgtype, msgdef=msgdef, rihs01="RIHS01_" + "0" * 64)
        for k, frame in enumerate(astronaut_sequence(3, seed=2).frames):
            stamp = 5 * 10**9 + k * 10**8
            msg = Image(
                header=Header(stamp=Time(sec=stamp // 10**9, nanosec=stamp % 10**9), frame_id="c"),
                height=frame.shape[0],
                width=frame.shape[1],
                encoding="mono8",
                is_bigendian=0,
                step=frame.shape[1],
                data=frame.reshape(-1),
            )
            writer.write(images, stamp, store.serialize_cdr(msg, Image.__msgtype__))
            writer.write(other, stamp, bytes(12))
    return path


@pytest.mark.parametrize(
    "msgtype, msgdef",
    [
        ("deep/msg/L0", nested_definition(3000)),
        ("deep/msg/Loop", "deep/Loop next\nint32 x\n"),
        ("broken/msg/Syntax", "int32[[ x\n"),
    ],
    ids=["3000-deep", "self-referential", "malformed"],
)
def test_an_unreadable_definition_on_another_topic_costs_only_that_topic(tmp_path, msgtype, msgdef):
    bag = bag_with_a_bad_topic(tmp_path / "in", msgtype, msgdef)
    summary = process_bag(bag, TOPIC, tmp_path / "out", progress=False)
    assert (summary.frames, summary.pairs, summary.partial) == (3, 2, False)
    with pytest.raises(BagError, match=r"topic '/other': the definition of .* cannot be read"):
        process_bag(bag, "/other", tmp_path / "out2", progress=False)


def test_a_huge_type_name_is_echoed_short(tmp_path):
    huge = "x/msg/" + "A" * 100_000
    bag = bag_with_a_bad_topic(tmp_path / "in", "ok/msg/Fine", "int32 x\n", image_type=huge)
    done = subprocess.run(
        [f"{BIN}/dac_bag", str(bag), "--topic", TOPIC, "--out", str(tmp_path / "out")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 2
    assert "has type x/msg/AAAA" in done.stderr and "(100006 characters)" in done.stderr
    assert max(map(len, done.stderr.splitlines())) < 1000


def corrupt_first_chunk_crc(mcap) -> None:
    """Flip the uncompressed CRC of the first Chunk record (opcode 0x06) of an MCAP file."""
    data = bytearray(mcap.read_bytes())
    offset = 8  # the magic
    while data[offset] != 0x06:
        (length,) = struct.unpack_from("<Q", data, offset + 1)
        offset += 9 + length
    crc = offset + 9 + 24  # start time, end time, uncompressed size: three u64
    data[crc : crc + 4] = bytes(b ^ 0xFF for b in data[crc : crc + 4])
    mcap.write_bytes(bytes(data))


def test_dac_play_on_a_chunk_with_a_bad_checksum_names_it_and_exits_non_zero(tmp_path):
    frames = astronaut_sequence(3, seed=2).frames
    bag = write_image_bag(tmp_path / "in", frames, topic=TOPIC, storage="mcap")
    (mcap,) = bag.glob("*.mcap")
    corrupt_first_chunk_crc(mcap)
    done = subprocess.run(
        [f"{BIN}/dac_play", str(bag), "--topic", TOPIC, "--wait-for-subscriber", "0"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 2, (done.stdout, done.stderr)
    assert "Traceback" not in done.stderr, done.stderr
    assert f"cannot read record 1 of {TOPIC} in {bag} after 0 read" in done.stderr
    assert "checksum" in done.stderr.lower()
