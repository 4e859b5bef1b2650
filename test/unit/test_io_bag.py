"""rosbag2/MCAP writer and reader, checked against rosbags and mcap as oracles."""

import shutil
import struct
import threading
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap.writer import IndexType
from mcap.writer import Writer as McapWriter
from rclpy.serialization import serialize_message
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as RosbagsWriter
from rosbags.typesys import Stores, get_typestore
from std_msgs.msg import Float64MultiArray

from face_filter.io.bag import (
    BagError,
    BagMessage,
    BagWarning,
    Rosbag2Writer,
    bag_topics,
    describe_bag,
    iter_bag_messages,
    offered_qos_yaml,
    ros2msg_definition,
)
from face_filter.io.bag import reader as bag_reader
from face_filter.io.pointcloud import cloud_to_points, landmarks_to_cloud

CLOUD_TYPE = "sensor_msgs/msg/PointCloud2"
ARRAY_TYPE = "std_msgs/msg/Float64MultiArray"
CLOUD_TOPIC = "/landmarks/measured"
MSE_TOPIC = "/evaluation/mse"
SEPARATOR = "\n" + "=" * 80 + "\n"
SHARE = Path(__file__).resolve().parents[2] / ".venv" / "share"


def _cloud(k: int) -> bytes:
    """CDR of landmark cloud number k (stamp k ms, one NaN landmark)."""
    points = np.random.default_rng(k).normal(0, 0.1, (54, 3))
    points[k % 54] = np.nan
    return serialize_message(landmarks_to_cloud(points, k * 1_000_000, "camera_optical_frame"))


def _mse(k: int) -> bytes:
    """CDR of a Float64MultiArray. rclpy leaves CDR padding bytes uninitialised, so two
    serialisations of one message may differ: tests compare against the bytes they wrote."""
    return serialize_message(Float64MultiArray(data=[float(k), k / 3]))


def _expected_messages() -> list[BagMessage]:
    """Messages whose log times are out of order across chunks (flushes), with ties."""
    log_times = [50, 10, 30, 20, 20, 70, 60, 40, 5, 90, 80, 80]
    messages = []
    for k, log_time in enumerate(log_times):
        messages.append(BagMessage(CLOUD_TOPIC, CLOUD_TYPE, log_time, _cloud(k)))
        messages.append(BagMessage(MSE_TOPIC, ARRAY_TYPE, log_time + 1, _mse(k)))
    return messages


def _write_bag(folder: Path, messages: list[BagMessage], chunk_every: int = 5) -> None:
    with Rosbag2Writer(folder) as writer:
        writer.add_topic(CLOUD_TOPIC, CLOUD_TYPE, offered_qos_profiles=offered_qos_yaml(depth=100))
        writer.add_topic(MSE_TOPIC, ARRAY_TYPE)
        for k, message in enumerate(messages, start=1):
            writer.write(message.topic, message.data, message.log_time_ns)
            if k % chunk_every == 0:
                writer.flush()  # several chunks whose time ranges overlap


def _log_time_order(messages: list[BagMessage]) -> list[BagMessage]:
    return sorted(messages, key=lambda m: m.log_time_ns)


@pytest.fixture(scope="module")
def bag(tmp_path_factory) -> tuple[Path, list[BagMessage]]:
    folder = tmp_path_factory.mktemp("bags") / "evaluation"
    messages = _expected_messages()
    _write_bag(folder, messages)
    return folder, messages


def test_definition_has_each_dependency_once_in_rosbag2_order():
    definition = ros2msg_definition(CLOUD_TYPE)
    parts = definition.split(SEPARATOR)
    assert parts[0] == (SHARE / "sensor_msgs/msg/PointCloud2.msg").read_text()
    names = [part.split("\n", 1)[0] for part in parts[1:]]
    assert names == [
        "MSG: sensor_msgs/PointField",
        "MSG: std_msgs/Header",
        "MSG: builtin_interfaces/Time",
    ]
    assert parts[2] == "MSG: std_msgs/Header\n" + (SHARE / "std_msgs/msg/Header.msg").read_text()


def test_definition_of_unknown_type_raises():
    with pytest.raises(BagError):
        ros2msg_definition("no_such_msgs/msg/Nothing")


def test_folder_layout_and_metadata_counts(bag):
    folder, messages = bag
    assert sorted(p.name for p in folder.iterdir()) == ["evaluation_0.mcap", "metadata.yaml"]
    info = yaml.safe_load((folder / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert (info["version"], info["storage_identifier"], info["ros_distro"]) == (
        9,
        "mcap",
        "jazzy",
    )
    assert info["message_count"] == len(messages)
    counts = {
        t["topic_metadata"]["name"]: t["message_count"] for t in info["topics_with_message_count"]
    }
    assert counts == {CLOUD_TOPIC: len(messages) // 2, MSE_TOPIC: len(messages) // 2}
    times = [m.log_time_ns for m in messages]
    assert info["starting_time"]["nanoseconds_since_epoch"] == min(times)
    assert info["duration"]["nanoseconds"] == max(times) - min(times)
    assert info["relative_file_paths"] == ["evaluation_0.mcap"]
    assert info["files"][0]["message_count"] == len(messages)


def test_rosbags_reads_types_counts_and_values(bag):
    folder, messages = bag
    with AnyReader([folder]) as reader:
        assert {c.topic: (c.msgtype, c.msgcount) for c in reader.connections} == {
            CLOUD_TOPIC: (CLOUD_TYPE, 12),
            MSE_TOPIC: (ARRAY_TYPE, 12),
        }
        qos = next(c for c in reader.connections if c.topic == CLOUD_TOPIC).ext
        assert qos.offered_qos_profiles[0].depth == 100
        decoded = [
            (c.topic, t, reader.deserialize(raw, c.msgtype)) for c, t, raw in reader.messages()
        ]
    assert [(topic, t) for topic, t, _ in decoded] == [
        (m.topic, m.log_time_ns) for m in _log_time_order(messages)
    ]
    for (_, _, foreign), mine in zip(decoded, _log_time_order(messages)):
        if mine.topic == CLOUD_TOPIC:
            np.testing.assert_array_equal(
                cloud_to_points(foreign), cloud_to_points(_rosbags_cloud(mine.data))
            )
            assert foreign.header.frame_id == "camera_optical_frame"
        else:
            k = int(foreign.data[0])
            np.testing.assert_array_equal(foreign.data, [k, k / 3])


def _rosbags_cloud(cdr: bytes):
    return get_typestore(Stores.ROS2_JAZZY).deserialize_cdr(cdr, CLOUD_TYPE)


def test_iter_bag_messages_returns_exact_bytes_in_log_time_order(bag):
    folder, messages = bag
    assert list(iter_bag_messages(folder)) == _log_time_order(messages)
    assert list(iter_bag_messages(folder / "evaluation_0.mcap")) == _log_time_order(messages)
    only_mse = [m for m in _log_time_order(messages) if m.topic == MSE_TOPIC]
    assert list(iter_bag_messages(folder, topics=[MSE_TOPIC])) == only_mse


def test_closed_file_is_indexed_from_its_summary_without_a_scan(bag, monkeypatch):
    folder, messages = bag

    def no_scan(*args):
        raise AssertionError("scanned a file that has a summary")

    monkeypatch.setattr(bag_reader, "_index_by_scan", no_scan)
    assert list(iter_bag_messages(folder)) == _log_time_order(messages)


def test_bag_topics(bag):
    folder, _ = bag
    assert bag_topics(folder) == {CLOUD_TOPIC: (CLOUD_TYPE, 12), MSE_TOPIC: (ARRAY_TYPE, 12)}


def test_mcap_reads_the_file(bag):
    folder, messages = bag
    with (folder / "evaluation_0.mcap").open("rb") as stream:
        reader = make_reader(stream, validate_crcs=True)
        header = reader.get_header()
        assert header.profile == "ros2" and "face_filter" in header.library
        read = list(reader.iter_messages())
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    assert len(read) == len(messages)
    assert {(s.name, s.encoding, c.message_encoding) for s, c, _ in read} == {
        (CLOUD_TYPE, "ros2msg", "cdr"),
        (ARRAY_TYPE, "ros2msg", "cdr"),
    }
    assert [(c.topic, m.log_time, m.data) for _, c, m in read] == [
        (mine.topic, mine.log_time_ns, mine.data) for mine in _log_time_order(messages)
    ]
    serialized = yaml.safe_load(metadata["rosbag2"]["serialized_metadata"])
    assert serialized["message_count"] == len(messages)


def test_bag_written_by_rosbags_is_read(tmp_path):
    typestore = get_typestore(Stores.ROS2_JAZZY)
    folder = tmp_path / "by_rosbags"
    messages = _log_time_order(_expected_messages())
    with RosbagsWriter(folder, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        connections = {
            CLOUD_TOPIC: writer.add_connection(CLOUD_TOPIC, CLOUD_TYPE, typestore=typestore),
            MSE_TOPIC: writer.add_connection(MSE_TOPIC, ARRAY_TYPE, typestore=typestore),
        }
        for message in messages:
            writer.write(connections[message.topic], message.log_time_ns, message.data)
    assert list(iter_bag_messages(folder)) == messages
    assert bag_topics(folder) == {CLOUD_TOPIC: (CLOUD_TYPE, 12), MSE_TOPIC: (ARRAY_TYPE, 12)}


def _write_with_mcap(path: Path, messages: list[BagMessage], **options) -> None:
    """A closed MCAP file from mcap's own Writer with ``options`` (no chunking, no index...)."""
    with path.open("wb") as stream:
        writer = McapWriter(stream, **options)
        writer.start(profile="ros2")
        channels = {}
        for topic, type_name in ((CLOUD_TOPIC, CLOUD_TYPE), (MSE_TOPIC, ARRAY_TYPE)):
            schema = writer.register_schema(
                type_name, "ros2msg", ros2msg_definition(type_name).encode()
            )
            channels[topic] = writer.register_channel(topic, "cdr", schema)
        for message in messages:
            writer.add_message(
                channels[message.topic], message.log_time_ns, message.data, message.log_time_ns
            )
        writer.finish()


@pytest.mark.parametrize(
    "options",
    [
        {"use_chunking": False},  # like rosbag2's fastwrite preset: no chunk index
        {
            "index_types": IndexType.NONE,
            "use_statistics": False,
            "repeat_channels": False,
            "repeat_schemas": False,
        },  # no summary section at all
    ],
    ids=["unchunked", "no_summary"],
)
def test_closed_file_without_an_index_is_complete_and_read_by_a_scan(tmp_path, options):
    path = tmp_path / "file.mcap"
    messages = _expected_messages()
    _write_with_mcap(path, messages, **options)
    with warnings.catch_warnings():
        warnings.simplefilter("error", BagWarning)
        assert list(iter_bag_messages(path)) == _log_time_order(messages)
        description = describe_bag(path)
    assert description.complete and description.problems == ()
    assert description.message_count == len(messages)


def _flip_chunk_index_offset(path: Path, byte: int, mask: int) -> None:
    """Flip bits of one byte of the second chunk index's chunk_start_offset (summary section)."""
    with path.open("rb") as stream:
        chunk = make_reader(stream).get_summary().chunk_indexes[1]
    data = bytearray(path.read_bytes())
    fields = struct.pack(
        "<QQQ", chunk.message_start_time, chunk.message_end_time, chunk.chunk_start_offset
    )
    data[data.rindex(fields) + 16 + byte] ^= mask
    path.write_bytes(bytes(data))


@pytest.mark.parametrize(
    "byte, mask, reason",
    [(0, 0x01, "where no chunk of"), (4, 0x10, "past the"), (7, 0x80, "past the")],
    ids=["near", "far", "beyond_int64"],
)
def test_unusable_summary_is_ignored_and_the_file_scanned(tmp_path, bag, byte, mask, reason):
    folder, messages = bag
    path = tmp_path / "flipped.mcap"
    shutil.copy(folder / "evaluation_0.mcap", path)
    _flip_chunk_index_offset(path, byte, mask)
    with pytest.warns(BagWarning, match=f"summary section is unusable .*{reason}"):
        assert list(iter_bag_messages(path)) == _log_time_order(messages)
    with pytest.warns(BagWarning):
        description = describe_bag(path)
    assert not description.complete and "summary unusable" in description.problems[0]
    assert description.message_count == len(messages)


def test_unclosed_bag_is_readable_after_periodic_flush(tmp_path):
    """A writer that is never closed (a killed process) leaves data and metadata on disk."""
    payloads = [_mse(k) for k in range(20)]
    writer = Rosbag2Writer(tmp_path / "live", flush_period_s=0.05)
    writer.add_topic(MSE_TOPIC, ARRAY_TYPE)
    for k, payload in enumerate(payloads):
        writer.write(MSE_TOPIC, payload, 1_000 + k)
    time.sleep(0.5)
    snapshot = tmp_path / "killed"
    shutil.copytree(tmp_path / "live", snapshot)
    writer.close()
    info = yaml.safe_load((snapshot / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["message_count"] == 20
    with pytest.warns(RuntimeWarning, match="ends mid-way"):
        read = list(iter_bag_messages(snapshot))
    assert [m.data for m in read] == payloads


def test_truncated_file_yields_the_complete_chunks_before_the_cut(tmp_path, bag):
    folder, messages = bag
    data = (folder / "evaluation_0.mcap").read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.warns(RuntimeWarning):
        prefix = list(iter_bag_messages(cut))
    assert 0 < len(prefix) < len(messages)
    assert prefix == _log_time_order([m for m in messages if m in prefix])
    assert all(m in messages for m in prefix)


def test_corrupt_chunk_raises_bag_error(tmp_path, bag):
    folder, _ = bag
    path = folder / "evaluation_0.mcap"
    with path.open("rb") as stream:
        chunk = make_reader(stream).get_summary().chunk_indexes[1]
    data = bytearray(path.read_bytes())
    data[chunk.chunk_start_offset + chunk.chunk_length - 10] ^= 0xFF  # fails the chunk CRC
    broken = tmp_path / "broken.mcap"
    broken.write_bytes(bytes(data))
    with pytest.raises(BagError, match="corrupt"):
        list(iter_bag_messages(broken))


def test_folder_of_several_files_is_merged_in_log_time_order(tmp_path):
    messages = _expected_messages()
    _write_bag(tmp_path / "first", messages[::2])
    _write_bag(tmp_path / "second", messages[1::2])
    merged = tmp_path / "merged"
    merged.mkdir()
    for name in ("first", "second"):
        shutil.copy(tmp_path / name / f"{name}_0.mcap", merged)
    assert list(iter_bag_messages(merged)) == _log_time_order(messages)
    assert bag_topics(merged) == {CLOUD_TOPIC: (CLOUD_TYPE, 12), MSE_TOPIC: (ARRAY_TYPE, 12)}


@pytest.mark.parametrize(
    "make",
    [
        lambda root: root / "missing",
        lambda root: (root / "empty").mkdir() or root / "empty",
        lambda root: (root / "text.mcap").write_text("not mcap") and root / "text.mcap",
    ],
)
def test_not_a_bag_raises_bag_error(tmp_path, make):
    with pytest.raises(BagError):
        list(iter_bag_messages(make(tmp_path)))


def test_writer_refuses_existing_folder_unknown_topic_and_use_after_close(tmp_path):
    with pytest.raises(FileExistsError):
        Rosbag2Writer(tmp_path)
    writer = Rosbag2Writer(tmp_path / "bag")
    with pytest.raises(BagError):
        writer.write("/unknown", b"", 0)
    writer.add_topic(MSE_TOPIC, ARRAY_TYPE)
    with pytest.raises(BagError):
        writer.add_topic(MSE_TOPIC, ARRAY_TYPE)
    writer.close()
    writer.close()
    with pytest.raises(BagError):
        writer.write(MSE_TOPIC, _mse(0), 0)


def test_concurrent_writers_lose_nothing(tmp_path):
    threads, per_thread = 4, 250
    payloads = [_mse(k) for k in range(threads * per_thread)]
    with Rosbag2Writer(tmp_path / "threads", flush_period_s=0.01) as writer:
        writer.add_topic(MSE_TOPIC, ARRAY_TYPE)

        def produce(thread: int) -> None:
            for k in range(thread * per_thread, (thread + 1) * per_thread):
                writer.write(MSE_TOPIC, payloads[k], k)

        workers = [threading.Thread(target=produce, args=(t,)) for t in range(threads)]
        for worker in workers:
            worker.start()
        for worker in workers:
            worker.join()
    read = list(iter_bag_messages(tmp_path / "threads"))
    assert [m.data for m in read] == payloads
