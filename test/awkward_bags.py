"""The awkward bags of the ``face-filter bag`` / ``analyze`` user-error tests: a good rosbag2
folder of FRAMES ground-truth and measurement clouds in several chunks, and what is made from it
(flipped chunk offsets, a garbled metadata.yaml, truncated, corrupt, unchunked, unindexed, junk,
empty, bad and unmatched stamps), by name in one folder (:func:`write_inputs`)."""

from __future__ import annotations

import shutil
import struct
from pathlib import Path

import numpy as np
from mcap.reader import make_reader
from mcap.writer import IndexType
from mcap.writer import Writer as McapWriter
from rclpy.serialization import serialize_message

from face_filter.io.bag import Rosbag2Writer, ros2msg_definition
from face_filter.io.pointcloud import landmarks_to_cloud

CLOUD = "sensor_msgs/msg/PointCloud2"
TRUTH, MEASURED = "/landmarks/ground_truth", "/landmarks/measured"
N_LANDMARKS, FRAMES = 54, 12
MESSAGES = 2 * FRAMES


def clouds(seed: int = 5) -> list[tuple[str, int, bytes]]:
    """(topic, log time, CDR) per frame: ground truth, then a measurement 1 mm off on x."""
    rng = np.random.default_rng(seed)
    messages = []
    for k in range(FRAMES):
        truth = rng.normal(0.0, 0.05, (N_LANDMARKS, 3)) + [0.0, 0.0, 0.6]
        stamp_ns = 1_000_000 * k
        for offset, (topic, points) in enumerate(
            ((TRUTH, truth), (MEASURED, truth + [1e-3, 0, 0]))
        ):
            cdr = serialize_message(landmarks_to_cloud(points, stamp_ns, "camera"))
            messages.append((topic, stamp_ns + offset, cdr))
    return messages


def write_folder(folder: Path) -> None:
    """A closed rosbag2 folder, flushed every 4 frames: several chunks."""
    with Rosbag2Writer(folder, flush_period_s=3600.0) as writer:
        for topic in (TRUTH, MEASURED):
            writer.add_topic(topic, CLOUD)
        for k, (topic, log_time_ns, cdr) in enumerate(clouds(), start=1):
            writer.write(topic, cdr, log_time_ns)
            if k % 8 == 0:
                writer.flush()


def write_with_mcap(path: Path, topics: tuple[str, str] = (TRUTH, MEASURED), **options) -> None:
    """A closed MCAP file from mcap's own Writer, with ``options`` (chunking, indexes...)."""
    names = dict(zip((TRUTH, MEASURED), topics))
    with path.open("wb") as stream:
        writer = McapWriter(stream, **options)
        writer.start(profile="ros2")
        schema = writer.register_schema(CLOUD, "ros2msg", ros2msg_definition(CLOUD).encode())
        channels = {t: writer.register_channel(names[t], "cdr", schema) for t in (TRUTH, MEASURED)}
        for topic, log_time_ns, cdr in clouds():
            writer.add_message(channels[topic], log_time_ns, cdr, log_time_ns)
        writer.finish()


def restamped(frames: set[int], nanosec: int | None = None, shift_ns: int = 0):
    """``clouds()`` with the measurement of each of ``frames`` given header.stamp.nanosec
    ``nanosec`` (malformed when >= 1e9), or its stamp moved by ``shift_ns`` (then unmatched)."""
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import PointCloud2

    messages = []
    for k, (topic, log_time_ns, cdr) in enumerate(clouds()):
        if topic == MEASURED and k // 2 in frames:
            msg = deserialize_message(cdr, PointCloud2)
            if nanosec is not None:
                msg.header.stamp.nanosec = nanosec
            else:
                msg.header.stamp.nanosec += shift_ns
            cdr = serialize_message(msg)
        messages.append((topic, log_time_ns, cdr))
    return messages


def write_messages(path: Path, messages) -> None:
    """A closed bare .mcap of ``messages`` (topic, log time, CDR) on the two cloud topics."""
    with path.open("wb") as stream:
        writer = McapWriter(stream)
        writer.start(profile="ros2")
        schema = writer.register_schema(CLOUD, "ros2msg", ros2msg_definition(CLOUD).encode())
        channels = {t: writer.register_channel(t, "cdr", schema) for t in (TRUTH, MEASURED)}
        for topic, log_time_ns, cdr in messages:
            writer.add_message(channels[topic], log_time_ns, cdr, log_time_ns)
        writer.finish()


def flip_chunk_offset(path: Path, byte: int, mask: int) -> None:
    """Flip bits of one byte of the second chunk index's ``chunk_start_offset`` field (little
    endian: byte 0 is the lowest) in the summary section."""
    with path.open("rb") as stream:
        chunk = make_reader(stream).get_summary().chunk_indexes[1]
    data = bytearray(path.read_bytes())
    times_and_offset = struct.pack(
        "<QQQ", chunk.message_start_time, chunk.message_end_time, chunk.chunk_start_offset
    )
    data[data.rindex(times_and_offset) + 16 + byte] ^= mask
    path.write_bytes(bytes(data))


def write_inputs(root: Path) -> Path:
    """Every input of the tables, by name, in the folder ``root`` (rows work on copies)."""
    write_folder(root / "good")
    good_mcap = root / "good" / "good_0.mcap"
    data = good_mcap.read_bytes()
    for name, byte, mask in (("flip_low", 0, 0x01), ("flip_high", 7, 0x80)):
        shutil.copy(good_mcap, root / f"{name}.mcap")
        flip_chunk_offset(root / f"{name}.mcap", byte, mask)
    shutil.copytree(root / "good", root / "flipped_folder")
    flip_chunk_offset(root / "flipped_folder" / "good_0.mcap", 0, 0x01)
    shutil.copytree(root / "good", root / "garbled")
    (root / "garbled" / "metadata.yaml").write_text("rosbag2_bagfile_information: [\n ::: no\n")
    (root / "truncated.mcap").write_bytes(data[: len(data) * 2 // 3])
    (root / "t100.mcap").write_bytes(data[:100])
    with good_mcap.open("rb") as stream:
        chunk = make_reader(stream).get_summary().chunk_indexes[1]
    corrupt = bytearray(data)
    corrupt[chunk.chunk_start_offset + chunk.chunk_length - 10] ^= 0xFF  # its CRC fails
    (root / "corrupt_chunk.mcap").write_bytes(bytes(corrupt))
    for name, options in (
        ("unchunked", {"use_chunking": False}),
        (
            "no_summary",
            {
                "index_types": IndexType.NONE,
                "use_statistics": False,
                "repeat_channels": False,
                "repeat_schemas": False,
            },
        ),
    ):
        (root / name).mkdir()
        write_with_mcap(root / name / f"{name}.mcap", **options)
    write_with_mcap(root / "no_slash.mcap", topics=(TRUTH[1:], MEASURED[1:]))
    (root / "junk.mcap").write_bytes(b"\x89MCAP0\r\n" + bytes(range(256)) * 8)
    (root / "empty.mcap").write_bytes(b"")
    every = set(range(FRAMES))
    write_messages(root / "all_bad_stamps.mcap", restamped(every, nanosec=1_500_000_000))
    write_messages(root / "some_bad_stamps.mcap", restamped({0, 1, 2, 3}, nanosec=10**9))
    write_messages(root / "unmatched.mcap", restamped(every, shift_ns=1))
    return root
