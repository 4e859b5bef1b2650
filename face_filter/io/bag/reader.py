"""The rosbag2 reader: a folder (``metadata.yaml`` lists the ``.mcap`` files) or a bare ``.mcap``
file, streamed in log-time order chunk by chunk, never the whole file at once, through mcap's
public readers: ``SeekingReader`` when the file's summary indexes it, ``StreamReader`` (a linear
scan) otherwise. A closed file without an index of its data (unchunked, or written without a
summary) is complete and read in full; a file cut short (its writer was killed) yields its
readable prefix with a :class:`BagWarning`; a summary that is present but unusable (a corrupt
byte) is ignored with a BagWarning and the file is scanned instead. Also what ``bag info`` shows
(:func:`describe_bag`)."""

from __future__ import annotations

import heapq
import os
import struct
import warnings
from collections import Counter
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path, PurePath
from typing import IO, Any, NamedTuple

from mcap.exceptions import EndOfFile, RecordLengthLimitExceeded
from mcap.opcode import Opcode
from mcap.reader import SeekingReader
from mcap.records import Channel, Chunk, DataEnd, Footer, McapRecord, Message, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.summary import Summary

from face_filter.io.bag.metadata import STORAGE_IDENTIFIER, read_metadata
from face_filter.io.bag.schema import BagError, MessageSchema

MCAP_MAGIC = b"\x89MCAP0\r\n"


class BagMessage(NamedTuple):
    """One stored message: its topic, type (``pkg/msg/Type``), log time and raw CDR bytes."""

    topic: str
    type_name: str
    log_time_ns: int
    data: bytes


# A file whose summary section is usable (statistics, chunk indexes that point at chunks) is read
# by mcap's SeekingReader, which decodes one chunk at a time in log-time order. Any other file is
# indexed by walking its top-level records with mcap's StreamReader (the linear scan): a closed
# file without chunk indexes (unchunked, or written without a summary) is complete and read in
# full; a file cut short (its writer was killed) is read up to its last whole record, with a
# BagWarning. mcap's NonSeekingReader is not used for those files: it yields file order, and in
# log-time order it loads the whole file into memory; the scan keeps each record's byte range
# instead, so messages are merged in log-time order one record at a time.

# The opcode and length that frame every MCAP record: read by hand only to check that a summary's
# chunk index points at a chunk (_summary_problem says why).
_RECORD_PREFIX = struct.Struct("<BQ")


class BagWarning(RuntimeWarning):
    """A bag read only in part (a file cut short) or by a linear scan because its summary section
    is present but unusable."""


class _RecordRef(NamedTuple):
    """A top-level data record (a chunk or an unchunked message) and what the merge and
    ``bag info`` need without decoding it."""

    start_time_ns: int  # earliest log time in the record
    end_time_ns: int  # latest log time in the record
    offset: int  # of the record's opcode byte
    end: int  # just past the record
    compression: str  # a chunk's compression ("" = none or an unchunked message)
    channel_ids: frozenset[int]


@dataclass
class _FileIndex:
    """What one MCAP file holds: its channels and schemas, messages per channel, its data
    records, the reader when mcap's SeekingReader indexes it (usable summary), whether it is
    complete, and what is wrong with it (``""``: nothing)."""

    channels: dict[int, Channel]
    schemas: dict[int, Schema]
    counts: dict[int, int]
    refs: list[_RecordRef]
    reader: SeekingReader | None
    complete: bool
    problem: str

    def type_name(self, channel_id: int) -> str:
        """The type (schema name) of a channel; ``""`` for a schemaless channel."""
        schema = self.schemas.get(self.channels[channel_id].schema_id)
        return schema.name if schema is not None else ""


def iter_bag_messages(
    path: str | os.PathLike[str], topics: Iterable[str] | None = None
) -> Iterator[BagMessage]:
    """Stream the messages of a rosbag2 folder or bare ``.mcap`` file in log-time order.

    ``topics`` restricts the output to those topics. A missing path or a folder that is not a
    bag raises BagError at once; corrupt data raises BagError while iterating. A file cut short
    (e.g. its writer was killed) yields its readable prefix and warns (:class:`BagWarning`).
    Memory stays bounded by the chunks that overlap in time, not by the file size.
    """
    files = mcap_files(Path(path))
    wanted = None if topics is None else frozenset(topics)
    streams = [_iter_file(file, wanted) for file in files]
    if len(streams) == 1:
        return streams[0]
    return heapq.merge(*streams, key=lambda message: message.log_time_ns)


def bag_topics(path: str | os.PathLike[str]) -> dict[str, tuple[str, int]]:
    """``{topic: (type_name, message_count)}`` of a rosbag2 folder or bare ``.mcap`` file,
    counted from the MCAP files themselves (their statistics, or a scan if there are none)."""
    return {
        topic: (info.type_name, info.message_count) for topic, info in bag_topic_info(path).items()
    }


class TopicInfo(NamedTuple):
    """One topic of a bag: type, message count, serialization format (the MCAP channel's message
    encoding, ``cdr`` for ROS 2), the ``offered_qos_profiles`` YAML and type hash recorded with
    it, and its schema (None for a schemaless channel)."""

    type_name: str
    message_count: int
    serialization_format: str
    offered_qos_profiles: str
    type_hash: str
    schema: MessageSchema | None


@dataclass(frozen=True)
class BagDescription:
    """What ``face-filter bag info`` shows; times are log times in ns (None: no messages).

    ``complete``: every file's data section ends properly (DataEnd or Footer) and any summary it
    has is usable; ``problems`` says, per file, what is not (a cut, an unusable summary).
    """

    path: Path
    files: tuple[Path, ...]
    size_bytes: int
    storage_identifier: str
    ros_distro: str
    compression_mode: str
    compression_format: str
    chunk_compression: tuple[str, ...]  # distinct MCAP chunk compressions ("" = uncompressed)
    start_ns: int | None
    end_ns: int | None
    message_count: int
    topics: dict[str, TopicInfo]
    complete: bool
    problems: tuple[str, ...] = ()


def bag_topic_info(path: str | os.PathLike[str]) -> dict[str, TopicInfo]:
    """``{topic: TopicInfo}`` of a rosbag2 folder or bare ``.mcap`` file (like :func:`bag_topics`,
    plus serialization format and offered QoS)."""
    return describe_bag(path).topics


def describe_bag(path: str | os.PathLike[str]) -> BagDescription:
    """Files, size, storage, compression, time range, message and per-topic counts of a bag,
    from the MCAP files (summary, or a scan of a file without a usable one) and, for a folder,
    its ``metadata.yaml``."""
    path = Path(path)
    files = mcap_files(path)
    metadata = folder_metadata(path)
    topics: dict[str, TopicInfo] = {}
    compressions: set[str] = set()
    times: list[int] = []
    problems: list[str] = []
    for file in files:
        with open_mcap(file) as stream:
            index = _index(stream, file)
        if index.problem:
            problems.append(f"{file.name}: {index.problem}")
        for ref in index.refs:
            times += [ref.start_time_ns, ref.end_time_ns]
            compressions.add(ref.compression)
        _add_topic_infos(topics, index)
    return BagDescription(
        path=path,
        files=tuple(files),
        size_bytes=sum(f.stat().st_size for f in files),
        storage_identifier=str(metadata.get("storage_identifier", STORAGE_IDENTIFIER)),
        ros_distro=str(metadata.get("ros_distro", "")),
        compression_mode=str(metadata.get("compression_mode") or ""),
        compression_format=str(metadata.get("compression_format") or ""),
        chunk_compression=tuple(sorted(compressions)),
        start_ns=min(times, default=None),
        end_ns=max(times, default=None),
        message_count=sum(t.message_count for t in topics.values()),
        topics=topics,
        complete=not problems,
        problems=tuple(problems),
    )


def folder_metadata(path: Path) -> dict[str, Any]:
    """The checked ``rosbag2_bagfile_information`` of a folder's metadata.yaml, {} if there is
    none."""
    metadata_path = path / "metadata.yaml"
    return read_metadata(metadata_path) if path.is_dir() and metadata_path.is_file() else {}


def _add_topic_infos(topics: dict[str, TopicInfo], index: _FileIndex) -> None:
    """Add one file's channels to ``topics``, summing message counts over files."""
    for channel_id, record in index.channels.items():
        previous = topics.get(record.topic)
        count = index.counts.get(channel_id, 0) + (previous.message_count if previous else 0)
        schema = index.schemas.get(record.schema_id)
        topics[record.topic] = TopicInfo(
            index.type_name(channel_id),
            count,
            record.message_encoding,
            record.metadata.get("offered_qos_profiles", ""),
            record.metadata.get("topic_type_hash", ""),
            MessageSchema(schema.encoding, schema.data) if schema else None,
        )


def mcap_files(path: Path) -> list[Path]:
    """The MCAP files of a bag: the file itself, or those a folder's metadata.yaml lists
    (every ``*.mcap`` in it, sorted, when metadata.yaml is missing)."""
    if path.is_file():
        return [path]
    if not path.is_dir():
        raise BagError(f"no such bag: {path}")
    metadata_path = path / "metadata.yaml"
    if not metadata_path.is_file():
        return mcap_files_in(path)
    info = read_metadata(metadata_path)
    files = [path / PurePath(name).name for name in info.get("relative_file_paths") or []]
    if missing := [str(f) for f in files if not f.is_file()]:
        raise BagError(f"{metadata_path} lists missing files {missing}")
    if not files:
        raise BagError(f"{metadata_path} lists no files")
    return files


def mcap_files_in(folder: Path) -> list[Path]:
    """Every ``*.mcap`` file in ``folder``, sorted; BagError when there is none."""
    files = sorted(folder.glob("*.mcap"))
    if not files:
        raise BagError(f"{folder} is not a bag: no metadata.yaml and no .mcap file")
    return files


# An MCAP header record holds two short strings (profile, library): a longer one is not a header.
MAX_HEADER_LENGTH = 1 << 20


def open_mcap(path: Path) -> IO[bytes]:
    """Open an MCAP file for reading after checking its magic bytes and that a header record
    follows them (opcode 0x01, a length a header can have); a file cut inside either passes (a
    killed writer's), BagError otherwise: a file of the magic then junk is not an MCAP file, which
    ``bag info`` reported as a complete-looking bag of 0 messages."""
    try:
        stream = path.open("rb")
    except OSError as err:
        raise BagError(f"cannot open {path}: {err.strerror or err}") from None
    head = stream.read(len(MCAP_MAGIC) + 9)
    magic, opcode, length = head[:8], head[8:9], head[9:17]
    problem = ""
    if not head:
        problem = "is empty (0 bytes), not an MCAP file"
    elif not MCAP_MAGIC.startswith(magic):
        problem = "is not an MCAP file (bad magic)"
    elif len(magic) < len(MCAP_MAGIC):
        problem = f"has {len(head)} bytes, cut inside the MCAP magic: nothing to read"
    elif opcode and opcode != b"\x01":
        problem = (
            f"is not an MCAP file: the magic is followed by byte 0x{opcode[0]:02x}, "
            "not a header record"
        )
    elif len(length) == 8 and int.from_bytes(length, "little") > MAX_HEADER_LENGTH:
        problem = (
            "is not an MCAP file: the magic is followed by no header record "
            "(a length beyond any header's)"
        )
    if problem:
        stream.close()
        raise BagError(f"{path} {problem}")
    stream.seek(len(MCAP_MAGIC))
    return stream


def _iter_file(path: Path, topics: frozenset[str] | None) -> Iterator[BagMessage]:
    """Messages of one MCAP file in log-time order, ties in file order."""
    with open_mcap(path) as stream:
        index = _index(stream, path)
        if index.reader is not None:
            messages = index.reader.iter_messages(topics=topics, log_time_order=True)
            while True:
                try:
                    schema, channel, message = next(messages)
                except StopIteration:
                    return
                except Exception as err:  # decoding untrusted bytes fails in many ways
                    raise BagError(f"{path}: corrupt data: {err!r}") from err
                type_name = schema.name if schema is not None else ""
                yield BagMessage(channel.topic, type_name, message.log_time, message.data)
        else:
            yield from _merge_records(stream, path, index, topics)


def _merge_records(
    stream: IO[bytes], path: Path, index: _FileIndex, topics: frozenset[str] | None
) -> Iterator[BagMessage]:
    """The messages of a scanned file in log-time order: a merge over its data records.

    Records are decoded in order of their earliest log time, each only when that time is <= the
    earliest message already decoded and not yet yielded (as mcap's SeekingReader does with chunk
    indexes), so memory holds just the records that overlap in time.
    """
    wanted = {i for i, c in index.channels.items() if topics is None or c.topic in topics}
    refs = sorted(
        (ref for ref in index.refs if ref.channel_ids & wanted),
        key=lambda ref: (ref.start_time_ns, ref.offset),
    )
    pending: list[tuple[int, int, int, BagMessage]] = []  # log time, offset, index, message
    next_ref = 0
    while next_ref < len(refs) or pending:
        ref = refs[next_ref] if next_ref < len(refs) else None
        if ref is not None and (not pending or ref.start_time_ns <= pending[0][0]):
            records = records_in(stream, ref.offset, ref.end, path)
            messages = (r for r in records if isinstance(r, Message) and r.channel_id in wanted)
            for position, record in enumerate(messages):
                channel = index.channels[record.channel_id]
                message = BagMessage(
                    channel.topic, index.type_name(channel.id), record.log_time, record.data
                )
                heapq.heappush(pending, (record.log_time, ref.offset, position, message))
            next_ref += 1
        else:
            yield heapq.heappop(pending)[3]


def _index(stream: IO[bytes], path: Path) -> _FileIndex:
    """Index from the file's summary section when it is usable, else from a linear scan (with a
    BagWarning when a summary is there but unusable)."""
    reader, summary, problem = read_summary(stream)
    if reader is not None and summary is not None:
        return _index_from_summary(reader, summary)
    if problem:
        warnings.warn(
            f"{path}: the summary section is unusable ({problem}); read by a linear scan",
            BagWarning,
            stacklevel=3,
        )
    index = _index_by_scan(stream, path)
    if problem:
        index.complete = False
        index.problem = f"summary unusable ({problem}); read by a linear scan"
    return index


def read_summary(stream: IO[bytes]) -> tuple[SeekingReader | None, Summary | None, str]:
    """(reader, summary, problem) of an MCAP file.

    The reader and summary are given when the summary indexes the file: statistics, and chunk
    indexes that point at chunks. Otherwise both are None and ``problem`` says what is wrong
    with a summary that is there (``""``: the file has none, has no index of its data by design,
    or was not finished; a scan tells which).
    """
    size = stream.seek(0, os.SEEK_END)
    stream.seek(max(0, size - len(MCAP_MAGIC)))
    if size < 2 * len(MCAP_MAGIC) or stream.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
        return None, None, ""  # no closing magic: the file was not finished
    stream.seek(0)
    try:
        reader = SeekingReader(stream, validate_crcs=True, record_size_limit=size)
        summary = reader.get_summary()
    except Exception as err:  # untrusted bytes: McapError, ValueError, OverflowError, OSError
        return None, None, f"{type(err).__name__}: {err}"
    if summary is None:
        return None, None, ""
    problem = _summary_problem(stream, summary, size)
    if problem:
        return None, None, problem
    statistics = summary.statistics
    if statistics is None or (statistics.message_count and not summary.chunk_indexes):
        return None, None, ""  # a summary without an index of the data: scan it
    return reader, summary, ""


def _summary_problem(stream: IO[bytes], summary: Summary, size: int) -> str:
    """What makes ``summary`` unusable for seeking (``""``: nothing): statistics that disagree
    with the chunk indexes or name unknown channels, or a chunk index that does not point at a
    chunk of the length it records.

    The check reads the 9-byte record prefix (opcode, length) at each chunk index by hand: mcap's
    StreamReader would read every chunk whole, i.e. the whole file before the first message.
    Measured on a 100 MB bag of 91 chunks (one run, interleaved, warm page cache, machine shared
    with other jobs): ``describe_bag`` 15.5 ms with the prefix, 35.3 ms with StreamReader, and
    the gap grows with the file (on 1-2 MB bags of 1-2 chunks the two are equal).
    """
    for channel in summary.channels.values():
        if channel.schema_id and channel.schema_id not in summary.schemas:
            return f"channel {channel.id} names schema {channel.schema_id}, which is not there"
    statistics = summary.statistics
    if statistics is not None:
        if statistics.chunk_count != len(summary.chunk_indexes):
            return (
                f"statistics count {statistics.chunk_count} chunks, "
                f"the chunk indexes {len(summary.chunk_indexes)}"
            )
        if unknown := set(statistics.channel_message_counts) - set(summary.channels):
            return f"statistics count messages on unknown channels {sorted(unknown)}"
    for chunk in summary.chunk_indexes:
        start, length = chunk.chunk_start_offset, chunk.chunk_length
        if not (len(MCAP_MAGIC) <= start and _RECORD_PREFIX.size <= length <= size - start):
            return f"a chunk index points at bytes {start} + {length}, past the {size}-byte file"
        stream.seek(start)
        opcode, record_length = _RECORD_PREFIX.unpack(stream.read(_RECORD_PREFIX.size))
        if opcode != Opcode.CHUNK or _RECORD_PREFIX.size + record_length != length:
            return f"a chunk index points at byte {start}, where no chunk of {length} bytes starts"
        if unknown := set(chunk.message_index_offsets) - set(summary.channels):
            return f"a chunk index names unknown channels {sorted(unknown)}"
    return ""


def _index_from_summary(reader: SeekingReader, summary: Summary) -> _FileIndex:
    """Index from a usable summary: channels, schemas, statistics and chunk indexes."""
    refs = [
        _RecordRef(
            chunk.message_start_time,
            chunk.message_end_time,
            chunk.chunk_start_offset,
            chunk.chunk_start_offset + chunk.chunk_length,
            chunk.compression,
            frozenset(chunk.message_index_offsets),
        )
        for chunk in summary.chunk_indexes
    ]
    return _FileIndex(
        dict(summary.channels),
        dict(summary.schemas),
        dict(summary.statistics.channel_message_counts),
        refs,
        reader,
        True,
        "",
    )


class Walk:
    """The top-level records of an MCAP file from its start, through mcap's StreamReader, as
    ``(offset, end, record)`` (chunks undecoded) up to DataEnd/Footer or the first record that
    cannot be read. Afterwards ``ended`` says whether DataEnd or Footer was reached,
    ``end_offset`` is the end of the last whole record and ``stop_reason`` why the walk stopped
    early (``corrupt``: a record that is there but does not decode)."""

    def __init__(self, stream: IO[bytes], size: int) -> None:
        self.stream = stream
        self.size = size
        self.ended = False
        self.corrupt = False
        self.end_offset = len(MCAP_MAGIC)
        self.stop_reason = ""

    def __iter__(self) -> Iterator[tuple[int, int, McapRecord]]:
        self.stream.seek(0)
        records = StreamReader(self.stream, emit_chunks=True, record_size_limit=self.size).records
        offset = len(MCAP_MAGIC)
        while True:
            try:
                record = next(records)
            except StopIteration:
                self.ended = True
                return
            except (EndOfFile, RecordLengthLimitExceeded):
                self.stop_reason = (
                    f"file ends at byte {self.size} without a footer"
                    if offset >= self.size
                    else f"file ends at byte {self.size}, inside the record at byte {offset}"
                )
                return
            except Exception as err:  # decoding untrusted bytes fails in many ways
                self.corrupt = True
                self.stop_reason = f"corrupt record at byte {offset}: {err!r}"
                return
            end = self.stream.tell()  # StreamReader reads exactly one record per step
            if isinstance(record, (DataEnd, Footer)):
                self.ended = True
                return
            yield offset, end, record
            self.stream.seek(end)  # the caller may have read elsewhere
            offset = self.end_offset = end


def _index_by_scan(stream: IO[bytes], path: Path) -> _FileIndex:
    """Index by walking the top-level records; a truncated tail warns (BagWarning), a corrupt
    record raises BagError."""
    size = stream.seek(0, os.SEEK_END)
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    refs: list[_RecordRef] = []
    counts: Counter[int] = Counter()
    walk = Walk(stream, size)
    for offset, end, record in walk:
        if isinstance(record, Chunk):
            records, compression = records_in(stream, offset, end, path), record.compression
        else:
            records, compression = [record], ""
        messages = []
        for item in records:
            if isinstance(item, Schema):
                schemas[item.id] = item
            elif isinstance(item, Channel):
                channels[item.id] = item
            elif isinstance(item, Message) and item.channel_id in channels:
                messages.append(item)
        if messages:
            counts.update(m.channel_id for m in messages)
            times = [m.log_time for m in messages]
            ids = frozenset(m.channel_id for m in messages)
            refs.append(_RecordRef(min(times), max(times), offset, end, compression, ids))
    if walk.corrupt:
        raise BagError(f"{path}: {walk.stop_reason}")
    problem = ""
    if not walk.ended:
        problem = f"truncated, no summary (writer not closed?): {walk.stop_reason}"
        warnings.warn(
            f"{path}: file ends mid-way (writer not closed?); read the first "
            f"{walk.end_offset} of {size} bytes",
            BagWarning,
            stacklevel=4,
        )
    return _FileIndex(channels, schemas, dict(counts), refs, None, walk.ended, problem)


def records_in(stream: IO[bytes], offset: int, end: int, path: Path) -> list[McapRecord]:
    """The schema, channel and message records of the top-level record at bytes
    ``[offset, end)``: mcap's StreamReader reads that one record (``emit_chunks``: a chunk whole,
    no longer than ``end - offset``), mcap's ``breakup_chunk`` decompresses a chunk, checks its
    CRC and splits it. Corrupt bytes raise BagError."""
    stream.seek(offset)
    reader = StreamReader(
        stream, skip_magic=True, emit_chunks=True, record_size_limit=end - offset
    ).records
    try:
        record = next(reader)
        records = (
            breakup_chunk(record, validate_crc=True) if isinstance(record, Chunk) else [record]
        )
    except Exception as err:  # decoding untrusted bytes fails in library-specific ways
        raise BagError(f"{path}: corrupt record at byte {offset}: {err!r}") from err
    return [r for r in records if isinstance(r, (Schema, Channel, Message))]
