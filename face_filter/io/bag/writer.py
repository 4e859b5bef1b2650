"""The rosbag2 writer: raw CDR bytes into a rosbag2 Jazzy folder with MCAP storage.

As rosbag2's MCAP storage plugin writes it: header profile ``ros2``, one schema per type
(encoding ``ros2msg``, the full definition from :func:`.schema.ros2msg_definition`), one
channel per topic (message encoding ``cdr``, metadata ``offered_qos_profiles`` and
``topic_type_hash``), uncompressed chunks, a ``rosbag2`` metadata record and ``metadata.yaml``
version 9, all through mcap's ``Writer``. Messages are stored exactly as given: CDR bytes in, the
same bytes out."""

from __future__ import annotations

import importlib.metadata
import os
import struct
import threading
from dataclasses import replace
from pathlib import Path
from typing import Any

from mcap.opcode import Opcode
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer

from face_filter.io.bag.metadata import (
    FileSpan,
    TopicEntry,
    bagfile_information,
    dump_yaml,
    parse_qos,
    write_metadata_yaml,
)
from face_filter.io.bag.schema import (
    BagError,
    MessageSchema,
    ros2msg_definition,
    type_description_hash,
)


def _package_version() -> str:
    """The installed face_filter version, for the MCAP header's library field."""
    try:
        return importlib.metadata.version("face_filter")
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


MCAP_MAGIC = b"\x89MCAP0\r\n"
# What closes a file without a summary: DataEnd (no data CRC), a Footer pointing at no summary
# section, the closing magic. Readers then scan the data section (the MCAP specification allows a
# file without summary; rosbags, mcap and this package read it).
SUMMARYLESS_END = (
    bytes([Opcode.DATA_END])
    + struct.pack("<QI", 4, 0)
    + bytes([Opcode.FOOTER])
    + struct.pack("<QQQI", 20, 0, 0, 0)
    + MCAP_MAGIC
)


class Rosbag2Writer:
    """Write a rosbag2 folder ``folder/`` holding ``<folder name>_0.mcap`` and ``metadata.yaml``.

    Thread-safe: ``write`` may be called from several executor threads. A background thread
    finishes the open chunk, flushes and fsyncs the file and rewrites ``metadata.yaml`` every
    ``flush_period_s``, so a killed process loses about that much data, and the file it leaves
    (no summary) is still read by :func:`iter_bag_messages`. ``close()`` writes the summary and the
    final metadata; use the writer as a context manager. Raises FileExistsError if ``folder``
    exists, as rosbag2 does.

    A write that fails (a full disk, a file-size limit: an OSError from ``write``, ``flush`` or the
    background flush) ends the recording: later ``write`` calls raise BagError, and ``close()``
    cuts the file back to the end of the last flush that reached the disk, closes it there
    without a summary (:data:`SUMMARYLESS_END`, 50 bytes, which fit in the space the cut frees)
    and writes that flush's ``metadata.yaml``, so the bag is readable with every message flushed
    before the failure; it then raises BagError naming the failure.
    """

    def __init__(self, folder: str | os.PathLike[str], *, flush_period_s: float = 0.5) -> None:
        if not flush_period_s > 0:
            raise ValueError(f"flush_period_s must be > 0, got {flush_period_s}")
        self.folder = Path(folder)
        self.folder.mkdir(parents=True)
        self.mcap_path = self.folder / f"{self.folder.name}_0.mcap"
        self._file = self.mcap_path.open("xb")
        self._writer = Writer(self._file, compression=CompressionType.NONE)
        self._writer.start(
            profile="ros2", library=f"face_filter {_package_version()}; {LIBRARY_IDENTIFIER}"
        )
        self._topics: dict[str, TopicEntry] = {}
        self._schema_ids: dict[str, int] = {}
        # What was registered, for the empty file a failure before any flush leaves
        self._schemas: dict[str, MessageSchema] = {}
        self._channels: list[tuple[str, str, str, dict[str, str]]] = []
        self._first_time_ns: int | None = None
        self._last_time_ns = 0
        self._dirty = True
        self._closed = False
        self._background_error: OSError | None = None  # the first failed write, any thread
        self._durable_end = 0  # file offset where the last flush that reached the disk ended
        self._durable_metadata: dict[str, Any] | None = None  # that flush's metadata.yaml
        self._lock = threading.Lock()  # guards the MCAP writer and the counts; held briefly
        self._io_lock = threading.Lock()  # serialises flush() and close(); held across fsync
        self._stop = threading.Event()
        self._flusher = threading.Thread(
            target=self._flush_periodically,
            args=(flush_period_s,),
            name="rosbag2-flush",
            daemon=True,
        )
        self._flusher.start()

    def __enter__(self) -> Rosbag2Writer:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def add_topic(
        self,
        name: str,
        type_name: str,
        serialization_format: str = "cdr",
        offered_qos_profiles: str = "",
        schema: MessageSchema | None = None,
        type_hash: str | None = None,
    ) -> None:
        """Register a topic: its schema (once per type) and its channel.

        ``offered_qos_profiles`` is the YAML list rosbag2 stores (see :func:`offered_qos_yaml`);
        empty means none recorded. ``schema`` and ``type_hash`` default to the installed
        definition (:func:`ros2msg_definition`) and hash; pass another bag's (``TopicInfo``) to
        copy a type that is not installed here.
        """
        if schema is None:
            schema = MessageSchema("ros2msg", ros2msg_definition(type_name).encode())
        qos_profiles = parse_qos(offered_qos_profiles)
        if type_hash is None:
            type_hash = type_description_hash(type_name)
        with self._lock:
            self._check_open()
            if name in self._topics:
                raise BagError(f"topic {name!r} already added")
            if type_name not in self._schema_ids:
                self._schema_ids[type_name] = self._writer.register_schema(
                    type_name, schema.encoding, schema.data
                )
                self._schemas[type_name] = schema
            channel_metadata = {
                "offered_qos_profiles": offered_qos_profiles,
                "topic_type_hash": type_hash,
            }
            channel_id = self._writer.register_channel(
                name, serialization_format, self._schema_ids[type_name], channel_metadata
            )
            self._channels.append((name, serialization_format, type_name, channel_metadata))
            self._topics[name] = TopicEntry(
                type_name, serialization_format, qos_profiles, type_hash, channel_id
            )
            self._dirty = True

    def write(
        self, topic: str, cdr_bytes: bytes, log_time_ns: int, publish_time_ns: int | None = None
    ) -> None:
        """Append one serialised message, exactly as given; publish time defaults to log time."""
        with self._lock:
            self._check_open()
            info = self._topics.get(topic)
            if info is None:
                raise BagError(f"topic {topic!r} was not added")
            try:
                self._writer.add_message(
                    info.channel_id,
                    log_time=log_time_ns,
                    data=cdr_bytes,
                    publish_time=log_time_ns if publish_time_ns is None else publish_time_ns,
                )
            except OSError as err:  # a chunk that no longer fits: the recording ends here
                self._background_error = err
                raise BagError(f"cannot write {self.mcap_path}: {err.strerror or err}") from err
            info.message_count += 1
            if self._first_time_ns is None or log_time_ns < self._first_time_ns:
                self._first_time_ns = log_time_ns
            self._last_time_ns = max(self._last_time_ns, log_time_ns)
            self._dirty = True

    def flush(self) -> None:
        """Finish the open chunk, push it to disk (flush + fsync), then rewrite metadata.yaml.
        BagError if the data cannot be written (the recording ends: class docstring)."""
        with self._io_lock:
            with self._lock:
                if self._closed or self._background_error is not None:
                    return
                dirty, metadata = self._dirty, self._metadata()
                try:
                    self._writer.flush()  # mcap >= 1.6: finalises the chunk in progress
                except OSError as err:
                    self._background_error = err
                    raise BagError(f"cannot write {self.mcap_path}: {err.strerror}") from err
                self._dirty = False
                end = self._file.tell()
            try:
                os.fsync(self._file.fileno())
            except OSError as err:
                self._background_error = err
                raise BagError(f"cannot write {self.mcap_path}: {err.strerror}") from err
            self._durable_end, self._durable_metadata = end, metadata
            if dirty:
                try:
                    write_metadata_yaml(self.folder, metadata)
                except OSError as err:  # the data is on disk; close() tries metadata.yaml again
                    self._background_error = err
                    raise BagError(
                        f"cannot write {self.folder / 'metadata.yaml'}: {err.strerror}"
                    ) from err

    def close(self) -> None:
        """Write the MCAP summary and the final metadata.yaml; later calls do nothing."""
        self._stop.set()
        self._flusher.join()
        with self._io_lock, self._lock:
            if self._closed:
                return
            self._closed = True
            if self._background_error is None:
                metadata = self._metadata()
                try:
                    self._writer.add_metadata(
                        "rosbag2", {"serialized_metadata": dump_yaml(metadata)}
                    )
                    self._writer.finish()
                    self._file.flush()
                    os.fsync(self._file.fileno())
                    self._file.close()
                    write_metadata_yaml(self.folder, metadata)
                except OSError as err:
                    self._background_error = err
            if self._background_error is not None:
                self._close_at_the_last_flush()
        if self._background_error is not None:
            err = self._background_error
            kept = (self._durable_metadata or {}).get("message_count", 0)
            raise BagError(
                f"cannot write {err.filename or self.mcap_path}: {err.strerror or err}; the bag "
                f"was closed with the {kept} messages flushed before"
            ) from err

    def _close_at_the_last_flush(self) -> None:
        """After a failed write: cut the file back to the last flush that reached the disk, close
        it there without a summary and write that flush's metadata.yaml (class docstring). The
        buffered writer's pending bytes go to /dev/null: its file descriptor is replaced first."""
        fd = self._file.fileno()
        # a flush before the first message (e.g. before any topic was registered) holds no
        # schema: cut back to nothing and write an empty but complete MCAP of every topic
        kept = bool((self._durable_metadata or {}).get("message_count", 0))
        end = self._durable_end if kept else 0
        try:
            os.ftruncate(fd, end)
            if end:
                os.pwrite(fd, SUMMARYLESS_END, end)
            else:
                os.pwrite(fd, self._empty_mcap(), 0)
            os.fsync(fd)
        except OSError:
            pass  # no room even for 50 bytes: the file ends at the last flush, for bag recover
        null = os.open(os.devnull, os.O_WRONLY)
        try:
            os.dup2(null, fd)
        finally:
            os.close(null)
        try:
            self._file.close()
        except OSError:
            pass
        if not kept:  # the topics, with no message
            topics = {name: replace(t, message_count=0) for name, t in self._topics.items()}
            self._durable_metadata = bagfile_information(
                topics, [FileSpan(self.mcap_path.name, None, None, 0)]
            )
        try:
            write_metadata_yaml(self.folder, self._durable_metadata)
        except OSError:
            pass  # the metadata.yaml of an earlier flush stays

    def _empty_mcap(self) -> bytes:
        """A complete MCAP file of this bag's schemas and channels and no message."""
        import io

        buffer = io.BytesIO()
        writer = Writer(buffer, compression=CompressionType.NONE)
        writer.start(profile="ros2", library=f"face_filter {_package_version()}")
        ids = {
            name: writer.register_schema(name, schema.encoding, schema.data)
            for name, schema in self._schemas.items()
        }
        for topic, encoding, type_name, metadata in self._channels:
            writer.register_channel(topic, encoding, ids[type_name], metadata)
        writer.finish()
        return buffer.getvalue()

    def _check_open(self) -> None:
        """Raise BagError if the writer is closed or its background flush failed."""
        if self._closed:
            raise BagError(f"bag {self.folder} is closed")
        if self._background_error is not None:
            err = self._background_error
            raise BagError(
                f"cannot write {self.mcap_path}: {err.strerror or err}; recording stopped"
            ) from err

    def _flush_periodically(self, period_s: float) -> None:
        """Background loop: flush every ``period_s`` until closed; keeps the first I/O error."""
        while not self._stop.wait(period_s):
            try:
                self.flush()
            except BagError:  # flush() kept the error: write() and close() report it
                return

    def _metadata(self) -> dict[str, Any]:
        """The ``rosbag2_bagfile_information`` mapping (metadata version 9) for what is written."""
        total = sum(t.message_count for t in self._topics.values())
        span = FileSpan(self.mcap_path.name, self._first_time_ns, self._last_time_ns, total)
        return bagfile_information(self._topics, [span])
