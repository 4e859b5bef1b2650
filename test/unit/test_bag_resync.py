"""face_filter.io.bag.resync: damage in the middle of an MCAP file costs only the chunks it
touches. The expected messages come from the undamaged file's chunk index (mcap's reader), never
from the code under test."""

from __future__ import annotations

import io
import random
import struct
from pathlib import Path

import pytest
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Message
from mcap.stream_reader import StreamReader

from face_filter.io.bag import Rosbag2Writer
from face_filter.io.bag.resync import MAGIC, scan_records

MESSAGES = 2100
TOPIC = "/landmarks/measured"
OVERWRITE = 4096
FOOTER = bytes([Opcode.FOOTER]) + struct.pack("<QQQI", 20, 0, 0, 0) + MAGIC


@pytest.fixture(scope="module")
def original(tmp_path_factory) -> Path:
    """A closed bag of 2100 messages of 700 bytes, a chunk every 50 messages."""
    folder = tmp_path_factory.mktemp("resync") / "bag"
    rng = random.Random(3)
    with Rosbag2Writer(folder, flush_period_s=3600.0) as writer:
        writer.add_topic(TOPIC, "sensor_msgs/msg/PointCloud2")
        for k in range(MESSAGES):
            writer.write(TOPIC, rng.randbytes(700), 1_000 + k)
            if k % 50 == 49:
                writer.flush()
    return next(folder.glob("*.mcap"))


def chunk_messages(data: bytes) -> list[tuple[int, int, list[int]]]:
    """(start, end, log times of its messages) of every chunk, from mcap's own chunk index."""
    chunks = []
    for index in make_reader(io.BytesIO(data)).get_summary().chunk_indexes:
        start, end = index.chunk_start_offset, index.chunk_start_offset + index.chunk_length
        reader = StreamReader(io.BytesIO(MAGIC + data[start:end] + FOOTER), skip_magic=False)
        chunks.append((start, end, [r.log_time for r in reader.records if isinstance(r, Message)]))
    return chunks


def scanned(path: Path) -> list[int]:
    with path.open("rb") as stream:
        return [m.log_time for m in scan_records(stream, path.stat().st_size).messages]


def test_an_undamaged_file_reads_whole(original):
    chunks = chunk_messages(original.read_bytes())
    assert len(chunks) == MESSAGES // 50
    assert scanned(original) == [t for _, _, times in chunks for t in times]
    assert len(scanned(original)) == MESSAGES


# where the 4 kB land: the middle, a chunk's start (its framing gone), two chunks' boundary
PLACES = {
    "middle of the file": lambda chunks, size: size // 2,
    "on a chunk's opcode": lambda chunks, size: chunks[len(chunks) // 2][0],
    "across a chunk boundary": lambda chunks, size: chunks[20][1] - OVERWRITE // 2,
    "just before the summary": lambda chunks, size: chunks[-1][1] - 100,
}
FILLS = {"zeros": lambda rng: bytes(OVERWRITE), "random": lambda rng: rng.randbytes(OVERWRITE)}


@pytest.mark.parametrize("fill", FILLS.values(), ids=FILLS.keys())
@pytest.mark.parametrize("place", PLACES.values(), ids=PLACES.keys())
def test_a_4_kb_overwrite_loses_only_the_chunks_it_touches(original, tmp_path, place, fill):
    data = original.read_bytes()
    chunks = chunk_messages(data)
    at = place(chunks, len(data))
    damaged = bytearray(data)
    damaged[at : at + OVERWRITE] = fill(random.Random(at))
    path = tmp_path / "damaged.mcap"
    path.write_bytes(bytes(damaged))
    hit = [s < at + OVERWRITE and at < e for s, e, _ in chunks]
    expected = [t for (_, _, times), lost in zip(chunks, hit) if not lost for t in times]
    assert 0 < sum(hit) <= 2
    with path.open("rb") as stream:
        scan = scan_records(stream, len(damaged))
    assert [m.log_time for m in scan.messages] == expected
    assert len(expected) >= MESSAGES - 2 * 50
    assert scan.damage and all(d.start < at + OVERWRITE and at <= d.end for d in scan.damage)


@pytest.mark.parametrize("fraction", [0.1, 0.5, 0.9, 0.999])
def test_a_cut_file_keeps_its_whole_chunks_and_says_where_it_ends(original, tmp_path, fraction):
    data = original.read_bytes()
    chunks = chunk_messages(data)
    cut = int(chunks[-1][1] * fraction)  # inside the data section
    path = tmp_path / "cut.mcap"
    path.write_bytes(data[:cut])
    expected = [t for _, end, times in chunks if end <= cut for t in times]
    with path.open("rb") as stream:
        scan = scan_records(stream, cut)
    assert [m.log_time for m in scan.messages] == expected
    assert not scan.ended and f"file ends at byte {cut}" in scan.stop_reason
