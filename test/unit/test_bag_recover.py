"""``face-filter bag recover``: a bag whose writer died mid-way becomes a complete bag that rosbags
reads, holding exactly the messages of the readable prefix (same bytes, times, order, schemas)."""

from __future__ import annotations

import random
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml
from example_counts import PROPERTY_EXAMPLES
from mcap.reader import make_reader
from rclpy.serialization import serialize_message
from rosbags.highlevel import AnyReader

from face_filter.cli import main
from face_filter.io.bag import (
    BagError,
    MessageSchema,
    Rosbag2Writer,
    describe_bag,
    iter_bag_messages,
    offered_qos_yaml,
)
from face_filter.io.bag.recover import DAMAGED_SUFFIX, recover_bag
from face_filter.io.pointcloud import landmarks_to_cloud

CLOUD = "sensor_msgs/msg/PointCloud2"
TOPICS = ("/landmarks/ground_truth", "/landmarks/measured")
CUSTOM_TOPIC, CUSTOM_TYPE = "/custom", "not_installed_pkg/msg/Thing"
CUSTOM_SCHEMA = MessageSchema("ros2msg", b"float64 value\n")


def write_bag(folder: Path, chunks: int = 6, per_chunk: int = 20) -> list[tuple[str, int, bytes]]:
    """A closed bag of ``chunks`` flushed chunks; (topic, log time, bytes) in write order."""
    written = []
    with Rosbag2Writer(folder, flush_period_s=3600.0) as writer:
        for topic in TOPICS:
            writer.add_topic(topic, CLOUD, offered_qos_profiles=offered_qos_yaml(depth=7))
        writer.add_topic(CUSTOM_TOPIC, CUSTOM_TYPE, schema=CUSTOM_SCHEMA, type_hash="")
        for c in range(chunks):
            for i in range(per_chunk):
                k = c * per_chunk + i
                points = np.random.default_rng(k).normal(0.0, 0.1, (54, 3))
                data = serialize_message(landmarks_to_cloud(points, k, "cam"))
                topic = TOPICS[k % 2]
                writer.write(topic, data, 1_000 + k)
                written.append((topic, 1_000 + k, data))
                if k % 10 == 0:
                    writer.write(CUSTOM_TOPIC, bytes(16), 1_000 + k)
                    written.append((CUSTOM_TOPIC, 1_000 + k, bytes(16)))
            writer.flush()
    return written


def cut(folder: Path, size: int) -> None:
    """Truncate the bag's MCAP to ``size`` bytes: what a killed writer leaves (its metadata.yaml
    is from an earlier flush)."""
    mcap = next(folder.glob("*.mcap"))
    data = mcap.read_bytes()
    mcap.write_bytes(data[:size])


def read_with_rosbags(folder: Path) -> list[tuple[str, int, bytes]]:
    with AnyReader([folder]) as reader:
        return [(c.topic, t, bytes(raw)) for c, t, raw in reader.messages()]


def metadata_counts(folder: Path) -> dict[str, int]:
    info = yaml.safe_load((folder / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    return {
        t["topic_metadata"]["name"]: t["message_count"] for t in info["topics_with_message_count"]
    }


@pytest.fixture(scope="module")
def reference_bag(tmp_path_factory) -> tuple[Path, list]:
    folder = tmp_path_factory.mktemp("ref") / "bag"
    return folder, write_bag(folder)


def test_truncated_at_any_byte_recovers_a_complete_prefix(reference_bag, tmp_path):
    folder, written = reference_bag
    size = next(folder.glob("*.mcap")).stat().st_size
    rng = random.Random(8)
    random_cuts = max(3, PROPERTY_EXAMPLES // 12)  # 25 by default, 3 in make test-fast
    offsets = sorted(
        {rng.randrange(8, size) for _ in range(random_cuts)} | {0, 3, 8, 9, size - 1, size - 30}
    )
    previous = -1
    for offset in offsets:
        damaged = tmp_path / f"damaged_{offset}"
        shutil.copytree(folder, damaged)
        cut(damaged, offset)
        with pytest.raises(Exception):
            read_with_rosbags(damaged)  # as the writer left it, rosbags refuses the file
        out = tmp_path / f"recovered_{offset}"
        report = recover_bag(damaged, out)
        got = read_with_rosbags(out)
        assert got == sorted(written[: len(got)], key=lambda m: m[1]) or got == written[: len(got)]
        assert [m[2] for m in got] == [
            m[2] for m in written[: len(got)]
        ]  # a prefix, byte for byte
        assert report.messages == len(got) >= previous  # a longer cut never recovers less
        previous = len(got)
        description = describe_bag(out)
        assert description.complete and description.message_count == len(got)
        assert sum(metadata_counts(out).values()) == len(got)
        # every topic is kept, even with 0 messages; one whose channel record was cut comes from
        # the stale metadata.yaml, with its installed definition, or is reported left out if not
        # installed
        kept = set(metadata_counts(out))
        assert kept == {*TOPICS, CUSTOM_TOPIC} or (
            kept == set(TOPICS) and "left out" in report.stop_reasons[-1]
        )
    assert previous >= len(written) - 21  # the last cut loses at most the last chunk


def test_in_place_keeps_the_original_and_is_idempotent(reference_bag, tmp_path):
    folder, written = reference_bag
    damaged = tmp_path / "bag"
    shutil.copytree(folder, damaged)
    size = next(damaged.glob("*.mcap")).stat().st_size
    cut(damaged, size * 2 // 3)
    original = next(damaged.glob("*.mcap")).read_bytes()
    report = recover_bag(damaged)
    assert report.output == damaged and not report.complete and report.stop_reasons
    kept = damaged / ("bag_0.mcap" + DAMAGED_SUFFIX)
    assert report.damaged_files == [kept] and kept.read_bytes() == original
    assert sorted(p.name for p in damaged.iterdir()) == [
        "bag_0.mcap",
        "bag_0.mcap.damaged",
        "metadata.yaml",
    ]
    got = read_with_rosbags(damaged)
    assert 0 < len(got) < len(written) and [m[2] for m in got] == [
        m[2] for m in written[: len(got)]
    ]
    assert [(m.topic, m.log_time_ns, m.data) for m in iter_bag_messages(damaged)] == got
    again = recover_bag(damaged)
    assert again.complete and again.output is None and again.messages == len(got)


def test_schemas_qos_and_type_hashes_survive(reference_bag, tmp_path):
    folder, _ = reference_bag
    damaged = tmp_path / "bag"
    shutil.copytree(folder, damaged)
    cut(damaged, next(damaged.glob("*.mcap")).stat().st_size - 100)
    recover_bag(damaged, tmp_path / "out")
    before, after = describe_bag(folder).topics, describe_bag(tmp_path / "out").topics
    for topic in (*TOPICS, CUSTOM_TOPIC):
        assert after[topic].schema == before[topic].schema
        assert after[topic].type_hash == before[topic].type_hash
        assert after[topic].offered_qos_profiles == before[topic].offered_qos_profiles
        assert after[topic].type_name == before[topic].type_name


def test_a_recovery_that_fails_midway_leaves_no_out_folder(reference_bag, tmp_path, monkeypatch):
    import face_filter.io.bag.recover as bag_recover

    folder, _ = reference_bag
    damaged = tmp_path / "bag"
    shutil.copytree(folder, damaged)
    cut(damaged, next(damaged.glob("*.mcap")).stat().st_size - 100)
    real_write = bag_recover._write

    def write_then_fail(target, *args):
        real_write(target, *args)
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(bag_recover, "_write", write_then_fail)
    with pytest.raises(OSError, match="No space left"):
        recover_bag(damaged, tmp_path / "out")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bag"]


def chunk_spans(mcap: Path) -> list[tuple[int, int, int, int]]:
    """(start, end, first and last log time) of each chunk, from the undamaged file's chunk
    index (mcap's reader), in file order."""
    with mcap.open("rb") as stream:
        summary = make_reader(stream).get_summary()
    return [
        (
            c.chunk_start_offset,
            c.chunk_start_offset + c.chunk_length,
            c.message_start_time,
            c.message_end_time,
        )
        for c in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
    ]


def messages_outside(written, spans, lost: list[bool]):
    """The written messages whose chunk is not ``lost`` (a chunk holds the messages of its
    log-time span: the times only grow, one flush a chunk)."""
    gone = [(t0, t1) for (_, _, t0, t1), hit in zip(spans, lost) if hit]
    return [m for m in written if not any(t0 <= m[1] <= t1 for t0, t1 in gone)]


# (case, where: the file's middle or a chunk's first byte, bytes overwritten, fill)
DAMAGE = [
    ("a flipped byte inside a chunk (its CRC fails)", "middle", 1, "flip"),
    ("4 kB of zeros in the middle", "middle", 4096, "zeros"),
    ("4 kB of random bytes on a chunk's opcode (its framing gone)", "chunk start", 4096, "random"),
]


@pytest.mark.parametrize(
    "where, length, fill", [d[1:] for d in DAMAGE], ids=[d[0] for d in DAMAGE]
)
def test_damage_in_the_middle_costs_only_the_chunks_it_touches(tmp_path, where, length, fill):
    """Recovery resynchronises past the damage, as mcap recover does (it kept only the prefix
    before the first corrupt chunk: 945 of 2100 messages after a 4 kB overwrite). The bound is
    from the undamaged file's chunk index: every message of a chunk the damage does not touch."""
    folder = tmp_path / "bag"
    written = write_bag(folder, chunks=100, per_chunk=20)
    mcap = next(folder.glob("*.mcap"))
    spans = chunk_spans(mcap)
    data = bytearray(mcap.read_bytes())
    at = len(data) // 2 if where == "middle" else spans[len(spans) // 2][0]
    rng = random.Random(at)
    if fill == "flip":
        data[at] ^= 0xFF
    else:
        data[at : at + length] = bytes(length) if fill == "zeros" else rng.randbytes(length)
    mcap.write_bytes(bytes(data))
    lost = [start < at + length and at < end for start, end, _, _ in spans]
    expected = messages_outside(written, spans, lost)
    assert 0 < sum(lost) <= 2 and len(written) > 2000
    report = recover_bag(folder, tmp_path / "out")
    assert any("skipped bytes" in reason for reason in report.stop_reasons), report
    got = read_with_rosbags(tmp_path / "out")
    assert [m[2] for m in got] == [m[2] for m in sorted(expected, key=lambda m: m[1])]
    assert report.messages == len(expected) >= len(written) - 2 * 21


def test_complete_bag_and_bad_inputs(reference_bag, tmp_path):
    folder, written = reference_bag
    report = recover_bag(folder)
    assert report.complete and report.output is None and report.messages == len(written)
    bare = next(folder.glob("*.mcap"))
    with pytest.raises(BagError, match="--out"):
        recover_bag(bare)
    assert recover_bag(bare, tmp_path / "from_bare").messages == len(written)
    with pytest.raises(FileExistsError):
        recover_bag(folder, tmp_path / "from_bare")
    with pytest.raises(BagError):
        recover_bag(tmp_path / "missing")


def test_command_line(reference_bag, tmp_path, capsys):
    folder, written = reference_bag
    damaged = tmp_path / "bag"
    shutil.copytree(folder, damaged)
    cut(damaged, next(damaged.glob("*.mcap")).stat().st_size // 2)
    assert main(["bag", "recover", str(damaged)]) == 0
    out = capsys.readouterr().out
    assert out.startswith("recovered ") and "kept the original" in out
    assert main(["bag", "recover", str(damaged)]) == 0
    assert "nothing to recover" in capsys.readouterr().out
    assert main(["bag", "recover", str(tmp_path / "nope")]) == 2
