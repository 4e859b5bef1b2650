"""`face-filter analyze` and `face-filter bag info` on bags from our writer, rosbags and mcap."""

from __future__ import annotations

import csv
import json
import re
import signal
from pathlib import Path

import numpy as np
import pytest
import rclpy
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from rclpy.context import Context
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.serialization import deserialize_message, serialize_message
from ros_env import ros_args, spin_until
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin
from rosbags.rosbag2 import Writer as RosbagsWriter
from rosbags.typesys import Stores, get_typestore
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import Float64MultiArray

from face_filter.cli import main
from face_filter.core.metrics import mse_mm2
from face_filter.io.bag import Rosbag2Writer, describe_bag, ros2msg_definition
from face_filter.io.pointcloud import cloud_to_points, landmarks_to_cloud
from face_filter.nodes.common import landmark_qos
from face_filter.pipeline.evaluation import CSV_HEADER, EvaluationStep
from face_filter.tools.bag_analysis import analyze_bag

N = 54
FRAMES = 40
T0_NS = 1_700_000_000_000_000_000
FRAME_NS = 33_333_333
CLOUD = "sensor_msgs/msg/PointCloud2"
ARRAY = "std_msgs/msg/Float64MultiArray"
TRUTH, MEASURED, FILTERED = "/landmarks/ground_truth", "/landmarks/measured", "/landmarks/filtered"
OTHER = "/evaluation/mse"
SKIPPED_FILTERED = {0, 7}  # frames without a filtered estimate (frames_missing = 2)


def _messages() -> list[tuple[str, str, int, bytes]]:
    """(topic, type, log time, CDR) in log-time order: per frame truth, measured, filtered
    (the filtered one two frames late, so matching crosses frames) and an unrelated array."""
    rng = np.random.default_rng(3)
    base = rng.normal(0.0, 0.05, (N, 3)) + [0.0, 0.0, 0.6]
    messages = []
    for k in range(FRAMES):
        stamp_ns, log_ns = T0_NS + k * FRAME_NS, T0_NS + k * FRAME_NS + 1000
        truth = base + 0.001 * k
        measured = truth + rng.normal(0.0, 0.001, (N, 3))
        measured[k % N] = np.nan
        for offset, (topic, points) in enumerate(((TRUTH, truth), (MEASURED, measured))):
            messages.append(
                (
                    topic,
                    CLOUD,
                    log_ns + offset,
                    serialize_message(landmarks_to_cloud(points, stamp_ns, "cam")),
                )
            )
        if k not in SKIPPED_FILTERED:
            filtered = truth + rng.normal(0.0, 0.0003, (N, 3))
            extra = {
                "var_x": np.full(N, 1e-7),
                "var_y": np.full(N, 1e-7),
                "var_z": np.full(N, 1e-7),
            }
            cloud = landmarks_to_cloud(filtered, stamp_ns, "cam", extra)
            messages.append((FILTERED, CLOUD, log_ns + 2 * FRAME_NS, serialize_message(cloud)))
        messages.append(
            (OTHER, ARRAY, log_ns + 3, serialize_message(Float64MultiArray(data=[float(k)])))
        )
    return sorted(messages, key=lambda m: m[2])


def _write_ours(path: Path, messages) -> Path:
    """A rosbag2 folder by Rosbag2Writer, a chunk every 20 messages (as its periodic flush)."""
    with Rosbag2Writer(path) as writer:
        for topic, type_name in dict.fromkeys((m[0], m[1]) for m in messages):
            writer.add_topic(topic, type_name)
        for index, (topic, _, log_ns, data) in enumerate(messages):
            writer.write(topic, data, log_ns)
            if index % 20 == 19:
                writer.flush()
    return path


def _write_rosbags(path: Path, messages, compressed: bool = False) -> Path:
    typestore = get_typestore(Stores.ROS2_JAZZY)
    writer = RosbagsWriter(path, version=9, storage_plugin=StoragePlugin.MCAP)
    if compressed:
        writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    with writer:
        connections = {
            topic: writer.add_connection(topic, type_name, typestore=typestore)
            for topic, type_name in dict.fromkeys((m[0], m[1]) for m in messages)
        }
        for topic, _, log_ns, data in messages:
            writer.write(connections[topic], log_ns, data)
    return path


def _write_mcap_lz4(path: Path, messages) -> Path:
    """A bare .mcap with lz4-compressed chunks (small chunks, so there are several)."""
    with path.open("wb") as stream:
        writer = McapWriter(stream, compression=CompressionType.LZ4, chunk_size=8192)
        writer.start(profile="ros2")
        schemas, channels = {}, {}
        for topic, type_name in dict.fromkeys((m[0], m[1]) for m in messages):
            if type_name not in schemas:
                schemas[type_name] = writer.register_schema(
                    type_name, "ros2msg", ros2msg_definition(type_name).encode()
                )
            channels[topic] = writer.register_channel(topic, "cdr", schemas[type_name])
        for topic, _, log_ns, data in messages:
            writer.add_message(channels[topic], log_ns, data, log_ns)
        writer.finish()
    return path


WRITERS = {
    "ours": lambda tmp, msgs: _write_ours(tmp / "ours", msgs),
    "rosbags": lambda tmp, msgs: _write_rosbags(tmp / "rosbags", msgs),
    "rosbags_zstd_chunks": lambda tmp, msgs: _write_rosbags(
        tmp / "rosbags_zstd", msgs, compressed=True
    ),
    "mcap_lz4_chunks": lambda tmp, msgs: _write_mcap_lz4(tmp / "lz4.mcap", msgs),
}


def _expected_rows(messages) -> list[tuple[str, int, int, float]]:
    """(topic, stamp, frame, MSE) computed directly with mse_mm2 on the decoded arrays."""
    decoded = [
        (topic, deserialize_message(data, PointCloud2))
        for topic, type_name, _, data in messages
        if type_name == CLOUD
    ]
    truth = {}
    for topic, msg in decoded:
        if topic == TRUTH:
            truth[msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec] = (
                len(truth),
                cloud_to_points(msg),
            )
    rows = []
    for topic, msg in decoded:
        if topic != TRUTH:
            stamp_ns = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
            frame, truth_m = truth[stamp_ns]
            rows.append((topic, stamp_ns, frame, float(mse_mm2(cloud_to_points(msg), truth_m))))
    return sorted(rows)


def _csv_rows(path: Path) -> list[tuple[str, int, int, float]]:
    with path.open() as stream:
        reader = csv.reader(stream)
        assert next(reader) == ["topic", "stamp_ns", "frame", "mse_mm2"]
        return sorted((t, int(s), int(f), float(m)) for t, s, f, m in reader)


@pytest.fixture(scope="module")
def messages():
    return _messages()


@pytest.mark.parametrize("writer", sorted(WRITERS))
def test_mse_equals_direct_computation_for_every_writer(tmp_path, messages, writer):
    bag = WRITERS[writer](tmp_path, messages)
    result = analyze_bag(bag, tmp_path / "out")
    assert _csv_rows(tmp_path / "out" / "mse.csv") == _expected_rows(messages)
    topics = result.summary["topics"]
    assert list(topics) == [MEASURED, FILTERED]
    assert topics[MEASURED]["frames_matched"] == FRAMES and topics[MEASURED]["frames_missing"] == 0
    assert (
        topics[FILTERED]["frames_matched"] == FRAMES - 2
        and topics[FILTERED]["frames_missing"] == 2
    )
    assert result.summary["ground_truth"] == {
        "topic": TRUTH,
        "frames": FRAMES,
        "received": FRAMES,
        "rejected": 0,
        "evicted": 0,
    }


def test_analyze_scores_each_frame_as_the_evaluator_step_does(tmp_path, messages):
    """The evaluator node's step, fed the bag's messages in log-time order, writes analyze's
    mse.csv row for row (same order, same digits) and the same per-topic statistics."""
    bag = _write_ours(tmp_path / "bag", messages)
    summary = analyze_bag(bag, tmp_path / "out", figures=False).summary
    step = EvaluationStep(TRUTH, [MEASURED, FILTERED], 2000, OTHER, "evaluator_node")
    rows = [
        score.csv_row
        for topic, type_name, _, data in messages
        if type_name == CLOUD
        for score in step.process(topic, data).scores
    ]
    assert len(rows) == 2 * FRAMES - len(SKIPPED_FILTERED)
    assert (tmp_path / "out" / "mse.csv").read_text() == CSV_HEADER + "".join(rows)
    for topic, stats in step.summary()["topics"].items():
        assert stats.items() <= summary["topics"][topic].items()


def test_summary_statistics_and_figures(tmp_path, messages):
    bag = _write_ours(tmp_path / "bag", messages)
    summary = analyze_bag(bag, tmp_path / "out", landmarks=[1, 54]).summary
    on_disk = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert on_disk == summary
    values = np.array([m for t, _, _, m in _expected_rows(messages) if t == FILTERED])
    stats = summary["topics"][FILTERED]
    assert stats["mean_mse_mm2"] == pytest.approx(values.mean(), rel=1e-12)
    assert stats["median_mse_mm2"] == pytest.approx(np.median(values), rel=1e-12)
    assert stats["p95_mse_mm2"] == pytest.approx(np.percentile(values, 95), rel=1e-12)
    assert stats["max_mse_mm2"] == values.max()
    assert stats["rmse_mm"] == pytest.approx(np.sqrt(values.mean()), rel=1e-12)
    assert summary["bag_topics"][OTHER] == {"type": ARRAY, "count": FRAMES}
    assert summary["landmarks"] == [1, 54]
    for name in summary["figures"]:
        assert (tmp_path / "out" / name).stat().st_size > 10_000


def test_cli_prints_topics_and_table(tmp_path, messages, capsys):
    bag = _write_ours(tmp_path / "bag", messages)
    assert (
        main(
            [
                "analyze",
                str(bag),
                "--out",
                str(tmp_path / "out"),
                "--estimate",
                "landmarks/filtered",
            ]
        )
        == 0
    )
    out = capsys.readouterr().out
    assert re.search(rf"{OTHER} +{ARRAY} +{FRAMES} msgs", out)
    assert FILTERED in out and "matched" in out and "missing" in out


def test_explicit_topics_override_the_defaults(tmp_path, messages):
    bag = _write_ours(tmp_path / "bag", messages)
    summary = analyze_bag(
        bag,
        tmp_path / "out",
        truth="landmarks/measured",
        measured="/landmarks/filtered",
        estimates=["/landmarks/ground_truth"],
    ).summary
    assert summary["ground_truth"]["topic"] == MEASURED
    assert list(summary["topics"]) == [FILTERED, TRUTH]


def test_truncated_bag_is_analysed_up_to_the_cut_with_a_warning(tmp_path, messages, capsys):
    bag = _write_ours(tmp_path / "bag", messages)
    data = (bag / "bag_0.mcap").read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])
    assert main(["analyze", str(cut), "--out", str(tmp_path / "out")]) == 0
    assert "face-filter analyze: warning:" in capsys.readouterr().err
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["warnings"] and 0 < summary["ground_truth"]["frames"] < FRAMES
    expected = [r for r in _expected_rows(messages) if r[2] < summary["ground_truth"]["frames"]]
    assert set(_csv_rows(tmp_path / "out" / "mse.csv")) <= set(expected)


def _one_line_error(capsys) -> str:
    """The error line; besides it stderr may hold only progress-bar redraws."""
    lines = [
        line
        for line in capsys.readouterr().err.splitlines()
        if line.strip() and not line.startswith("analyze:")
    ]
    assert len(lines) == 1 and lines[0].startswith("face-filter analyze: error: "), lines
    return lines[0]


@pytest.mark.parametrize(
    "args, message",
    [
        (["--truth", "/nope"], "topic /nope is not in the bag"),
        (["--estimate", "/evaluation/mse"], "is std_msgs/msg/Float64MultiArray, not"),
    ],
)
def test_wrong_topic_is_a_one_line_error(tmp_path, messages, capsys, args, message):
    bag = _write_ours(tmp_path / "bag", messages)
    assert main(["analyze", str(bag), "--out", str(tmp_path / "out"), *args]) == 2
    assert message in _one_line_error(capsys)


def test_bag_without_landmark_topics_missing_file_and_corrupt_mcap_are_errors(
    tmp_path, messages, capsys
):
    no_truth = _write_ours(tmp_path / "no_truth", [m for m in messages if m[0] != TRUTH])
    assert main(["analyze", str(no_truth), "--out", str(tmp_path / "o1")]) == 2
    assert "no ground-truth topic" in _one_line_error(capsys)
    assert main(["analyze", str(tmp_path / "missing"), "--out", str(tmp_path / "o2")]) == 2
    assert "no such bag" in _one_line_error(capsys)
    corrupt = tmp_path / "corrupt.mcap"
    data = bytearray((_write_ours(tmp_path / "good", messages) / "good_0.mcap").read_bytes())
    data[200:260] = bytes(60)  # inside the first chunk: its CRC fails
    corrupt.write_bytes(bytes(data))
    assert main(["analyze", str(corrupt), "--out", str(tmp_path / "o3")]) == 2
    assert "corrupt" in _one_line_error(capsys)


def test_bag_info_reports_topics_times_and_compression(tmp_path, messages, capsys):
    bag = _write_rosbags(tmp_path / "zstd", messages, compressed=True)
    info = describe_bag(bag)
    assert info.start_ns == messages[0][2] and info.end_ns == messages[-1][2]
    assert info.message_count == len(messages) and info.chunk_compression == ("zstd",)
    assert main(["bag", "info", str(bag)]) == 0
    out = capsys.readouterr().out
    assert (
        f"Topic: {FILTERED} | Type: {CLOUD} | Count: {FRAMES - 2} | Serialization Format: cdr"
        in out
    )
    assert "Storage id:        mcap" in out and "mcap chunks zstd" in out
    assert f"Messages:          {len(messages)}" in out


def test_analysis_of_an_evaluator_bag_reproduces_its_mse_csv_and_summary(
    tmp_path, messages, ros_env, launch
):
    """The evaluator node records and scores the stream live; analyze must find the same rows
    (same schema, same frames, same float MSE) and statistics in the bag it wrote."""
    out = tmp_path / "eval"
    evaluator = launch("evaluator_node", *ros_args(output_dir=str(out)))
    context = Context()
    rclpy.init(context=context, domain_id=int(ros_env["ROS_DOMAIN_ID"]))
    try:
        _publish_to_evaluator(context, [m for m in messages if m[1] == CLOUD], out)
    finally:
        context.try_shutdown()
    assert evaluator.stop(signal.SIGTERM) == 0, evaluator.stderr()
    summary = analyze_bag(out / "bag", tmp_path / "analysis").summary
    assert (
        _csv_rows(tmp_path / "analysis" / "mse.csv")
        == _csv_rows(out / "mse.csv")
        == _expected_rows(messages)
    )
    live = json.loads((out / "summary.json").read_text())["topics"]
    for topic, stats in live.items():
        for key in (
            "frames",
            "mean_mse_mm2",
            "median_mse_mm2",
            "p95_mse_mm2",
            "max_mse_mm2",
            "rmse_mm",
        ):
            assert summary["topics"][topic][key] == stats[key]


def _publish_to_evaluator(context: Context, clouds, out: Path) -> None:
    """Publish the stored CDR of each cloud topic (reliable) once the evaluator listens, then wait
    until its mse.csv holds every match."""
    node = Node("analysis_test_feeder", context=context)
    qos = landmark_qos("reliable", 100)
    publishers = {
        topic: node.create_publisher(PointCloud2, topic, qos)
        for topic in (TRUTH, MEASURED, FILTERED)
    }
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    spin_until(
        executor,
        lambda: all(p.get_subscription_count() >= 1 for p in publishers.values()),
        timeout_s=30.0,
        what="evaluator subscriptions",
    )
    for topic, _, _, data in clouds:
        publishers[topic].publish(data)
    assert all(p.wait_for_all_acked(Duration(seconds=20)) for p in publishers.values()), (
        "not acknowledged"
    )
    expected_rows = sum(1 for topic, *_ in clouds if topic != TRUTH)
    spin_until(
        executor,
        lambda: (
            (out / "mse.csv").is_file()
            and len((out / "mse.csv").read_text().splitlines()) > expected_rows
        ),
        timeout_s=30.0,
        what="evaluator mse.csv",
    )
    executor.shutdown()
    node.destroy_node()
