"""evaluator_node under a write failure: a file-size limit (RLIMIT_FSIZE, SIGXFSZ ignored, as a
quota or a small filesystem gives) that the bag reaches while mse.csv stays below it.

Wanted (issue #21): one error line and no traceback; the bag closed and readable with what it held
before the failure (a prefix of what was sent); scoring goes on, so mse.csv has every score;
summary.json names the failure; exit code ``WRITE_FAILURE_EXIT_CODE`` after SIGTERM.
"""

from __future__ import annotations

import json
import signal
import sys

import numpy as np
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from ros_env import ros_args, spin_until
from rosbags.highlevel import AnyReader
from sensor_msgs.msg import PointCloud2

from face_filter.io.pointcloud import landmarks_to_cloud
from face_filter.nodes.common import landmark_qos
from face_filter.nodes.evaluator import WRITE_FAILURE_EXIT_CODE
from face_filter.tools.processes import NodeProcess, node_executable

POINTS = 500  # 6 kB a cloud: the bag outgrows the limit in a few hundred messages
FRAMES = 150
T0_NS = 1_700_000_000_000_000_000
# Above Fast DDS's shared-memory segment files (about 0.5 MB, sized with ftruncate, which the
# limit applies to too), below the bag (3 clouds a frame: about 2.7 MB), far above mse.csv.
FSIZE_LIMIT = 1_500_000
TOPICS = {"truth": "/landmarks/ground_truth", "measured": "/landmarks/measured"}

LIMITED = (
    "import os, resource, signal, sys\n"
    "signal.signal(signal.SIGXFSZ, signal.SIG_IGN)\n"
    "resource.setrlimit(resource.RLIMIT_FSIZE, (int(sys.argv[1]), int(sys.argv[1])))\n"
    "os.execv(sys.argv[2], sys.argv[2:])\n"
)


def cloud(k: int, offset_m: float) -> np.ndarray:
    rng = np.random.default_rng(k)
    return rng.normal(scale=0.05, size=(POINTS, 3)) + [0.0, 0.0, 0.6] + offset_m


def test_a_file_size_limit_stops_recording_but_not_scoring(ros_env, ros_context, tmp_path):
    out = tmp_path / "eval"
    command = [sys.executable, "-c", LIMITED, str(FSIZE_LIMIT), node_executable("evaluator_node")]
    args = ros_args(output_dir=str(out), estimate_topics="[landmarks/est]", qos_depth=1000)
    proc = NodeProcess("evaluator_node", args, ros_env, tmp_path, command=command)
    node = Node("write_failure_feeder", context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    qos = landmark_qos("reliable", 1000)
    pubs = {
        key: node.create_publisher(PointCloud2, topic, qos)
        for key, topic in {**TOPICS, "est": "/landmarks/est"}.items()
    }
    try:
        spin_until(
            executor,
            lambda: all(p.get_subscription_count() >= 1 for p in pubs.values()),
            30.0,
            what="the evaluator's subscriptions",
        )
        for k in range(FRAMES):
            stamp_ns = T0_NS + k * 33_333_333
            pubs["truth"].publish(landmarks_to_cloud(cloud(k, 0.0), stamp_ns, "camera"))
            pubs["measured"].publish(landmarks_to_cloud(cloud(k, 0.001), stamp_ns, "camera"))
            pubs["est"].publish(landmarks_to_cloud(cloud(k, 0.0005), stamp_ns, "camera"))
            executor.spin_once(timeout_sec=0.005)
        spin_until(
            executor,
            lambda: len(csv_rows(out)) == 2 * FRAMES or not proc.alive(),
            60.0,
            what=f"{2 * FRAMES} scores in mse.csv",
        )
        assert proc.alive(), proc.stderr()
        code = proc.stop(signal.SIGTERM)
    finally:
        proc.stop(signal.SIGKILL if proc.alive() else signal.SIGTERM)
        node.destroy_node()
    stderr = proc.stderr()
    errors = [line for line in stderr.splitlines() if "[ERROR]" in line]
    assert code == WRITE_FAILURE_EXIT_CODE, stderr
    assert "Traceback" not in stderr
    assert len(errors) == 1 and "bag: File too large; recording stopped" in errors[0], stderr
    # Every score, each frame's measured and estimate rows, once.
    rows = csv_rows(out)
    assert sorted((topic, frame) for topic, frame in rows) == sorted(
        (topic, k) for k in range(FRAMES) for topic in ("/landmarks/measured", "/landmarks/est")
    )
    summary = json.loads((out / "summary.json").read_text())
    assert summary["write_errors"] == {"bag": "File too large"}
    assert summary["topics"]["/landmarks/est"]["frames"] == FRAMES
    # The bag: closed, readable, a prefix of the ground truth as sent, short of the whole stream.
    with AnyReader([out / "bag"]) as reader:
        stamps = [
            reader.deserialize(raw, conn.msgtype).header.stamp
            for conn, _, raw in reader.messages()
            if conn.topic == TOPICS["truth"]
        ]
    frames = [(s.sec * 10**9 + s.nanosec - T0_NS) // 33_333_333 for s in stamps]
    # what the 0.5 s flushes put on disk before the limit, in order: none at all when the
    # machine is loaded enough that the limit comes first; never the whole stream
    assert len(frames) < FRAMES
    assert frames == list(range(len(frames)))


def csv_rows(out) -> list[tuple[str, int]]:
    path = out / "mse.csv"
    if not path.exists():
        return []
    lines = path.read_text().splitlines()
    assert not lines or lines[0] == "topic,stamp_ns,frame,mse_mm2"
    return [(line.split(",")[0], int(line.split(",")[2])) for line in lines[1:]]
