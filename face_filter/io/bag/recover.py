"""``face-filter bag recover``: rewrite what is readable of a damaged bag as a complete bag.

A writer that is killed (SIGKILL, power loss, a full disk) leaves an MCAP file without its summary
and footer, often cut inside a chunk, and a ``metadata.yaml`` from its last flush (or none).
``rosbags`` and ``ros2 bag`` refuse such a file ("File end magic is invalid"); bad bytes in the
middle (a disk, a copy) leave a chunk that fails its CRC or records that cannot be framed.
Recovery walks the file's top-level records from the start and keeps every schema, channel and
message it can read, past damage as ``mcap recover`` does (:mod:`face_filter.io.bag.resync`: a
chunk that fails is skipped, reading resumes at the next whole chunk that passes its CRC), and
writes them through :class:`~face_filter.io.bag.Rosbag2Writer` into a fresh, complete MCAP
(summary, statistics, chunk indexes, footer) with a new ``metadata.yaml`` whose counts are the
recovered messages. Schemas (type definitions), channel metadata (offered QoS, type hash), log and
publish times and the CDR bytes are copied unchanged, in file order.

In place (the default) the damaged file is kept beside the new one as ``<file>.damaged``, which no
reader picks up; ``out`` writes a new bag folder instead and leaves the input untouched. A bag
whose files are all complete is left alone: a file is complete when its data section ends
(DataEnd or Footer) and any summary it has is usable, so a closed file written without chunk
indexes or statistics needs nothing. A folder whose ``metadata.yaml`` is unreadable is recovered
from its ``.mcap`` files; when those are complete, only ``metadata.yaml`` is rebuilt from them (the
unreadable one kept as ``metadata.yaml.damaged``).
"""

from __future__ import annotations

import os
import shutil
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.records import Channel, Message, Schema

from face_filter.io.bag.metadata import (
    FileSpan,
    TopicEntry,
    bagfile_information,
    dump_yaml,
    parse_qos,
    write_metadata_yaml,
)
from face_filter.io.bag.reader import (
    MCAP_MAGIC,
    describe_bag,
    folder_metadata,
    mcap_files,
    mcap_files_in,
    open_mcap,
    read_summary,
)
from face_filter.io.bag.resync import scan_records
from face_filter.io.bag.schema import BagError, MessageSchema
from face_filter.io.bag.writer import Rosbag2Writer

DAMAGED_SUFFIX = ".damaged"
_MAGIC_SIZE = 8


@dataclass
class RecoveryReport:
    """What recovery found and wrote."""

    path: Path
    output: Path | None  # the recovered bag folder; None when nothing needed doing
    complete: bool  # every input file was already complete (then nothing is written in place)
    messages: int = 0
    per_topic: dict[str, int] = field(default_factory=dict)
    bytes_read: int = 0  # of the input files, up to the end of the readable prefix
    bytes_total: int = 0
    first_log_time_ns: int | None = None
    last_log_time_ns: int | None = None
    stop_reasons: list[str] = field(default_factory=list)  # per damaged file, why reading stopped
    damaged_files: list[Path] = field(default_factory=list)  # originals kept (in place)
    notes: list[str] = field(default_factory=list)  # what else was repaired, and how


@dataclass
class _Prefix:
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    messages: list[Message] = field(default_factory=list)
    end_offset: int = _MAGIC_SIZE
    complete: bool = False
    stop_reason: str = ""


def _readable_prefix(path: Path) -> _Prefix:
    """Every readable record of ``path`` up to its data end, past damage: a chunk that fails is
    skipped, and after bytes that cannot be framed reading resumes at the next whole chunk
    (:func:`face_filter.io.bag.resync.scan_records`, as ``mcap recover`` does). The channels and
    schemas of a summary that is still readable are kept too, for the messages whose channel
    record was in a damaged chunk."""
    prefix = _Prefix()
    head = path.read_bytes()[:_MAGIC_SIZE] if path.stat().st_size < _MAGIC_SIZE else b""
    if path.stat().st_size < _MAGIC_SIZE and MCAP_MAGIC.startswith(head):
        prefix.stop_reason = (
            f"file has {len(head)} bytes: killed before its header reached the disk"
        )
        prefix.end_offset = 0
        return prefix
    with open_mcap(path) as stream:
        size = stream.seek(0, os.SEEK_END)
        _, summary, summary_problem = read_summary(stream)
        scan = scan_records(stream, size)
    prefix.schemas, prefix.channels, prefix.messages = scan.schemas, scan.channels, scan.messages
    if summary is not None:
        for schema_id, schema in summary.schemas.items():
            prefix.schemas.setdefault(schema_id, schema)
        for channel_id, channel in summary.channels.items():
            prefix.channels.setdefault(channel_id, channel)
    prefix.end_offset = scan.end_offset
    reasons = [
        f"skipped bytes {d.start}..{d.end} ({d.reason})" for d in scan.damage if d.end < size
    ]
    if not scan.ended:
        reasons.append(scan.stop_reason)
    elif summary_problem:
        reasons.append(f"data end reached, but the summary is unusable: {summary_problem}")
    prefix.stop_reason = "; ".join(reasons)
    prefix.complete = not reasons
    return prefix


def _topics(
    prefixes: list[_Prefix], metadata: dict[str, Any]
) -> Iterator[tuple[str, str, str, str, MessageSchema | None, str]]:
    """(topic, type, encoding, offered QoS, schema, type hash) of every channel, first seen first,
    then the topics that only the folder's (last flushed) metadata.yaml still knows, e.g. when the
    first chunk, which holds the channel records, was cut (schema: the installed definition)."""
    seen: set[str] = set()
    for prefix in prefixes:
        for channel in prefix.channels.values():
            if channel.topic in seen:
                continue
            seen.add(channel.topic)
            schema = prefix.schemas.get(channel.schema_id)
            yield (
                channel.topic,
                schema.name if schema else "",
                channel.message_encoding,
                channel.metadata.get("offered_qos_profiles", ""),
                MessageSchema(schema.encoding, schema.data) if schema else None,
                channel.metadata.get("topic_type_hash", ""),
            )
    for entry in metadata.get("topics_with_message_count") or []:
        topic = entry.get("topic_metadata") or {}
        name, type_name = topic.get("name"), topic.get("type")
        if not name or not type_name or name in seen:
            continue
        seen.add(name)
        qos = topic.get("offered_qos_profiles") or []
        yield (
            name,
            type_name,
            topic.get("serialization_format") or "cdr",
            qos if isinstance(qos, str) else dump_yaml(qos),
            None,
            topic.get("type_description_hash") or None,
        )


def recover_bag(
    path: str | os.PathLike[str], out: str | os.PathLike[str] | None = None
) -> RecoveryReport:
    """Recover the bag at ``path`` (module docstring); ``out`` writes a new folder instead of
    repairing in place. Raises BagError for a path that is not a bag, FileExistsError if ``out``
    exists."""
    path = Path(path)
    files, metadata_problem = _bag_files(path)
    if path.is_file() and out is None:
        raise BagError(f"{path} is a bare .mcap file: give --out FOLDER for the recovered bag")
    if out is not None and Path(out).exists():
        raise FileExistsError(f"{out} exists; choose a new folder for the recovered bag")
    prefixes = [_readable_prefix(file) for file in files]
    if all(p.end_offset == 0 for p in prefixes) and not _stale_topics(path):
        sizes = ", ".join(f"{f.name} {f.stat().st_size} bytes" for f in files)
        raise BagError(
            f"{path}: nothing to recover ({sizes}, cut before the MCAP header, and no "
            "metadata.yaml names the topics)"
        )
    report = RecoveryReport(
        path=path,
        output=None,
        complete=all(p.complete for p in prefixes) and not metadata_problem,
        bytes_total=sum(f.stat().st_size for f in files),
    )
    report.stop_reasons = [
        f"{file.name}: {p.stop_reason}" for file, p in zip(files, prefixes) if not p.complete
    ]
    if metadata_problem:
        report.notes.append(f"{metadata_problem}; recovered from the .mcap files")
    if all(p.complete for p in prefixes) and out is None:
        report.bytes_read = report.bytes_total
        report.messages = sum(len(p.messages) for p in prefixes)
        if metadata_problem:
            _rebuild_metadata(path, files, report)
        return report
    # Written in a hidden folder beside the result, renamed into place only once whole.
    final = Path(out) if out is not None else path
    holder = final.parent / f".{final.name}.recovering-{os.getpid()}"
    target = holder / final.name
    try:
        _write(target, prefixes, _stale_metadata(path), report)
        report.bytes_read = sum(p.end_offset for p in prefixes)
        report.output = final
        if out is None:
            _swap_in(path, files, target, report, keep_metadata=bool(metadata_problem))
        else:
            os.rename(target, final)
    finally:
        shutil.rmtree(holder, ignore_errors=True)
    return report


def _bag_files(path: Path) -> tuple[list[Path], str]:
    """The bag's MCAP files and, for a folder whose metadata.yaml cannot be used, why (its
    ``*.mcap`` files are taken instead)."""
    try:
        return mcap_files(path), ""
    except BagError as err:
        if not (path.is_dir() and (path / "metadata.yaml").is_file()):
            raise
        return mcap_files_in(path), str(err)


def _rebuild_metadata(folder: Path, files: list[Path], report: RecoveryReport) -> None:
    """Complete MCAP files, unusable metadata.yaml: write metadata.yaml from the files, the old one
    kept as ``metadata.yaml.damaged``."""
    old = folder / "metadata.yaml"
    kept = old.with_name(old.name + DAMAGED_SUFFIX)
    if kept.exists():
        raise FileExistsError(f"{kept} exists from an earlier recovery; move it away first")
    metadata = _metadata_of_files(files)
    os.replace(old, kept)
    write_metadata_yaml(folder, metadata)
    report.output = folder
    report.damaged_files.append(kept)
    report.per_topic = {
        t["topic_metadata"]["name"]: t["message_count"]
        for t in metadata["topics_with_message_count"]
    }


def _stale_topics(path: Path) -> list[Any]:
    """The topics the folder's last flushed metadata.yaml lists ([] for none or no file)."""
    return list(_stale_metadata(path).get("topics_with_message_count") or [])


def _stale_metadata(path: Path) -> dict[str, Any]:
    """The folder's metadata.yaml as last flushed, {} if there is none or it is unreadable."""
    try:
        return folder_metadata(path)
    except BagError:
        return {}


def _write(
    target: Path, prefixes: list[_Prefix], metadata: dict[str, Any], report: RecoveryReport
) -> None:
    """The recovered bag: every channel, then every message in file order."""
    counts: Counter[str] = Counter()
    with Rosbag2Writer(target, flush_period_s=3600.0) as writer:
        for topic, type_name, encoding, qos, schema, type_hash in _topics(prefixes, metadata):
            try:
                writer.add_topic(topic, type_name, encoding, qos, schema, type_hash)
            except BagError as err:  # no schema in the file and none installed
                report.stop_reasons.append(f"topic {topic} ({type_name}) left out: {err}")
        for prefix in prefixes:
            for message in prefix.messages:
                channel = prefix.channels.get(message.channel_id)
                if channel is None:  # a message before its channel: not a valid MCAP prefix
                    continue
                writer.write(channel.topic, message.data, message.log_time, message.publish_time)
                counts[channel.topic] += 1
                t = message.log_time
                report.first_log_time_ns = (
                    t if report.first_log_time_ns is None else min(report.first_log_time_ns, t)
                )
                report.last_log_time_ns = (
                    t if report.last_log_time_ns is None else max(report.last_log_time_ns, t)
                )
    report.messages = sum(counts.values())
    report.per_topic = dict(counts)


def _swap_in(
    folder: Path,
    files: list[Path],
    recovered: Path,
    report: RecoveryReport,
    keep_metadata: bool = False,
) -> None:
    """Put the recovered bag in ``folder``: each original file (and an unreadable metadata.yaml
    when ``keep_metadata``) kept as ``<name>.damaged``, the new MCAP moved in, metadata.yaml
    replaced last (a crash in between leaves the originals)."""
    if keep_metadata:
        files = [*files, folder / "metadata.yaml"]
    for file in files:
        kept = file.with_name(file.name + DAMAGED_SUFFIX)
        if kept.exists():
            raise FileExistsError(f"{kept} exists from an earlier recovery; move it away first")
        os.replace(file, kept)
        report.damaged_files.append(kept)
    for item in recovered.iterdir():
        if item.name != "metadata.yaml":
            os.replace(item, folder / item.name)
    os.replace(recovered / "metadata.yaml", folder / "metadata.yaml")
    shutil.rmtree(recovered.parent, ignore_errors=True)


def format_report(report: RecoveryReport) -> str:
    """A few lines for the command line."""
    if report.output is None:
        return f"{report.path}: complete ({report.messages} messages); nothing to recover"
    span = ""
    if report.first_log_time_ns is not None:
        span = (
            f", log times {report.first_log_time_ns} .. {report.last_log_time_ns} ns "
            f"({(report.last_log_time_ns - report.first_log_time_ns) / 1e9:.3f} s)"
        )
    lines = [
        f"recovered {report.messages} messages{span} from {report.bytes_read} of "
        f"{report.bytes_total} bytes into {report.output}"
    ]
    lines += [f"  {topic}: {count}" for topic, count in sorted(report.per_topic.items())]
    lines += [f"  stopped: {reason}" for reason in report.stop_reasons]
    lines += [f"  note: {note}" for note in report.notes]
    lines += [f"  kept the original as {kept}" for kept in report.damaged_files]
    return "\n".join(lines)


def _metadata_of_files(files: list[Path]) -> dict[str, Any]:
    """The ``rosbag2_bagfile_information`` of MCAP files, rebuilt from the files themselves
    (channels, offered QoS, type hashes, message counts and log times)."""
    topics: dict[str, TopicEntry] = {}
    spans = []
    for file in files:
        description = describe_bag(file)
        spans.append(
            FileSpan(
                file.name, description.start_ns, description.end_ns, description.message_count
            )
        )
        for name, topic in description.topics.items():
            if name in topics:
                topics[name].message_count += topic.message_count
                continue
            try:
                qos = parse_qos(topic.offered_qos_profiles)
            except BagError:
                qos = []
            topics[name] = TopicEntry(
                topic.type_name,
                topic.serialization_format,
                qos,
                topic.type_hash,
                channel_id=0,
                message_count=topic.message_count,
            )
    return bagfile_information(topics, spans)
