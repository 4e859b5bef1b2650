"""The records of a damaged MCAP file, resynchronised past the damage.

A writer killed mid-chunk leaves a file that ends inside a record; a disk or copy error leaves bad
bytes in the middle: a chunk whose CRC fails, or a record whose opcode and length are overwritten,
after which the record framing is lost. :func:`scan_records` reads the top-level records from the
start, as mcap's StreamReader does, and on damage goes on instead of stopping, as ``mcap recover``
does (foxglove/mcap, go/cli/mcap/cmd/recover.go: a chunk that fails to decompress or its CRC is
skipped and reading continues at the next record):

- a chunk whose framing holds but whose content is bad (CRC, decompression, inner records) is
  skipped whole, and reading continues at its end;
- a record that cannot even be framed (its length runs past the file, its bytes do not decode) is
  the start of a damaged range, and reading resumes at the next byte where a whole chunk starts:
  opcode 0x06, a length within the file, the chunk's own field lengths adding up to it, and its
  content passing its CRC (:func:`_next_chunk`). A false start would need all four by chance.

Messages live in chunks (the project's writer, like rosbag2's, writes every record in chunks), so
resynchronising on chunks keeps every message outside the damaged ones. The damaged byte ranges
are reported, with why each began.
"""

from __future__ import annotations

import io
import mmap
import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import IO

from mcap.exceptions import EndOfFile, RecordLengthLimitExceeded
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, DataEnd, Footer, McapRecord, Message, Schema
from mcap.stream_reader import StreamReader

MAGIC = b"\x89MCAP0\r\n"
_END_OF_RECORDS = bytes([Opcode.FOOTER]) + struct.pack("<QQQI", 20, 0, 0, 0) + MAGIC
_PREFIX = struct.Struct("<BQ")  # opcode, record length
_CHUNK_TIMES_SIZE_CRC = struct.Struct("<QQQI")
_COMPRESSIONS = (b"", b"zstd", b"lz4")


@dataclass
class Damage:
    """A byte range ``[start, end)`` left out, and why."""

    start: int
    end: int
    reason: str


@dataclass
class Scan:
    """What :func:`scan_records` found: the schema, channel and message records (file order),
    the damaged ranges, whether the data section's end (DataEnd or Footer) was reached, the end of
    the last whole record read, and why reading stopped before the data end ("" if it did not)."""

    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    messages: list[Message] = field(default_factory=list)
    damage: list[Damage] = field(default_factory=list)
    ended: bool = False
    end_offset: int = len(MAGIC)
    stop_reason: str = ""
    failure: tuple[int, str] | None = None  # while reading: the record that could not be framed

    def keep(self, records: list[McapRecord]) -> None:
        for record in records:
            if isinstance(record, Schema):
                self.schemas[record.id] = record
            elif isinstance(record, Channel):
                self.channels[record.id] = record
            elif isinstance(record, Message):
                self.messages.append(record)


def scan_records(stream: IO[bytes], size: int) -> Scan:
    """Every readable record of the MCAP file open as ``stream`` (``size`` bytes, magic already
    checked), past any damage (module docstring)."""
    scan = Scan()
    position = len(MAGIC)
    while position < size:
        stop = _read_from(stream, size, position, scan)
        if stop is None:
            return scan
        failed_at, reason = stop
        resume = _next_chunk(stream, failed_at + 1, size)
        if resume is None:
            scan.stop_reason = reason
            if failed_at < size:
                scan.damage.append(Damage(failed_at, size, reason))
            return scan
        scan.damage.append(Damage(failed_at, resume, reason))
        position = resume
    scan.stop_reason = f"file ends at byte {size} without a footer"
    return scan


def _read_from(stream: IO[bytes], size: int, position: int, scan: Scan) -> tuple[int, str] | None:
    """Read records from ``position`` into ``scan``; None at the data end, else (offset, reason)
    of the record that could not be framed."""
    for offset, end, record in _records(stream, size, position, scan):
        if isinstance(record, (DataEnd, Footer)):
            scan.ended = True
            return None
        if isinstance(record, Chunk):
            try:
                scan.keep(_chunk_records(stream, offset, end))
            except _Corrupt as err:
                scan.damage.append(Damage(offset, end, f"corrupt chunk at byte {offset}: {err}"))
                continue
        else:
            scan.keep([record])
        scan.end_offset = end
    return scan.failure


def _records(
    stream: IO[bytes], size: int, position: int, scan: Scan
) -> Iterator[tuple[int, int, McapRecord]]:
    """``(offset, end, record)`` of each top-level record from ``position`` (chunks undecoded);
    ends with ``scan.failure`` set to (offset, reason) of a record that cannot be framed."""
    scan.failure = None
    stream.seek(position)
    records = StreamReader(
        stream, skip_magic=True, emit_chunks=True, record_size_limit=size
    ).records
    offset = position
    while True:
        try:
            record = next(records)
        except StopIteration:
            scan.failure = (offset, f"file ends at byte {size} without a footer")
            return
        except (EndOfFile, RecordLengthLimitExceeded):
            scan.failure = (
                offset,
                f"file ends at byte {size} without a footer"
                if offset >= size
                else f"file ends at byte {size}, inside the record at byte {offset}",
            )
            return
        except Exception as err:  # decoding untrusted bytes fails in many ways
            scan.failure = (offset, f"corrupt record at byte {offset}: {err!r}")
            return
        end = stream.tell()  # StreamReader reads exactly one record per step
        yield offset, end, record
        stream.seek(end)  # the caller may have read elsewhere
        offset = end


class _Corrupt(Exception):
    """A chunk's content does not decode or fails its CRC."""


def _chunk_records(stream: IO[bytes], offset: int, end: int) -> list[McapRecord]:
    """The schema, channel and message records of the chunk at bytes ``[offset, end)``,
    decompressed and CRC-checked by mcap's StreamReader; _Corrupt otherwise."""
    stream.seek(offset)
    data = stream.read(end - offset) + _END_OF_RECORDS
    reader = StreamReader(io.BytesIO(data), skip_magic=True, validate_crcs=True)
    try:
        return [r for r in reader.records if isinstance(r, (Schema, Channel, Message))]
    except Exception as err:  # decoding untrusted bytes fails in library-specific ways
        raise _Corrupt(repr(err)) from err


def _next_chunk(stream: IO[bytes], start: int, size: int) -> int | None:
    """The first offset >= ``start`` where a whole, valid chunk record starts (module docstring),
    or None."""
    if start >= size:
        return None
    with mmap.mmap(stream.fileno(), 0, access=mmap.ACCESS_READ) as view:
        candidate = view.find(bytes([Opcode.CHUNK]), start)
        while candidate != -1:
            end = _chunk_end(view, candidate, size)
            if end is not None:
                try:
                    _chunk_records(stream, candidate, end)
                    return candidate
                except _Corrupt:
                    pass
            candidate = view.find(bytes([Opcode.CHUNK]), candidate + 1)
    return None


def _chunk_end(view: mmap.mmap, offset: int, size: int) -> int | None:
    """End of the chunk record at ``offset`` if its framing is consistent: the record length
    within the file and equal to the sum of its fields' lengths, a known compression."""
    head = offset + _PREFIX.size
    if head + _CHUNK_TIMES_SIZE_CRC.size + 4 > size:
        return None
    _, length = _PREFIX.unpack_from(view, offset)
    end = head + length
    if end > size:
        return None
    at = head + _CHUNK_TIMES_SIZE_CRC.size
    (compression_length,) = struct.unpack_from("<I", view, at)
    at += 4
    if compression_length > 4 or at + compression_length + 8 > end:
        return None
    if bytes(view[at : at + compression_length]) not in _COMPRESSIONS:
        return None
    at += compression_length
    (records_length,) = struct.unpack_from("<Q", view, at)
    return end if at + 8 + records_length == end else None
