"""SIGINT arriving while evaluator_node records and scores a message: the message is finished
whole, so summary.json, mse.csv and the bag hold the same scores.

The signal is raised at fixed points of the handler (just before and just after a score's bag
write), in a process set up as ``evaluator_node``'s ``main`` sets it up (SIGINT's disposition, then
``rclpy.init`` with its signal handlers), so the race of the crash test is replayed exactly, every
run.
"""

from __future__ import annotations

import csv
import json
import subprocess
import sys

from bench.reliability.crashes import bag_counts_rosbags, metadata_counts

MSE = "/evaluation/mse"
TRUTH = "/landmarks/ground_truth"
FILTERED = "/landmarks/filtered"
FRAMES = 4

# Runs in its own process: rclpy's signal handlers belong to the process, and SIGINT's default
# action would end pytest. Prints what escaped the handler and whether rclpy saw the signal.
SCRIPT = """
import json, signal, sys, time
import numpy as np
import rclpy
from rclpy.parameter import Parameter
from rclpy.serialization import serialize_message
from face_filter.io.pointcloud import landmarks_to_cloud
from face_filter.nodes import evaluator

out, frames = sys.argv[1], int(sys.argv[2])
evaluator.stop_on_sigint_as_on_sigterm()  # as main() does, before rclpy.init
rclpy.init()
node = evaluator.EvaluatorNode(parameter_overrides=[Parameter("output_dir", value=out)])
write = node.bag.write
sigint_at = {1: "before", 2: "after"}  # score number: SIGINT just before / after its bag write
scores = 0

def write_with_sigint(topic, data, log_time_ns):
    global scores
    if topic != node.mse_pub.topic_name:
        return write(topic, data, log_time_ns)
    scores += 1
    if sigint_at.get(scores) == "before":
        signal.raise_signal(signal.SIGINT)
    write(topic, data, log_time_ns)
    if sigint_at.get(scores) == "after":
        signal.raise_signal(signal.SIGINT)

node.bag.write = write_with_sigint
rng = np.random.default_rng(3)
escaped = []
for k in range(frames):
    points = rng.normal(0.0, 0.05, (54, 3)) + [0.0, 0.0, 0.6]
    data = serialize_message(landmarks_to_cloud(points, 1_700_000_000_000_000_000 + k, "cam"))
    for topic in ("/landmarks/ground_truth", "/landmarks/filtered"):
        try:
            node._handle_message(topic, data)
        except KeyboardInterrupt:
            escaped.append(f"{topic} frame {k}")
deadline = time.monotonic() + 5.0
while rclpy.ok() and time.monotonic() < deadline:  # rclpy shuts down from its own thread
    time.sleep(0.01)
shut_down = not rclpy.ok()
node.destroy_node()
rclpy.try_shutdown()
print(json.dumps({"escaped": escaped, "context_shut_down": shut_down}))
"""


def test_sigint_during_a_score_leaves_summary_csv_and_bag_equal(ros_env, tmp_path):
    out = tmp_path / "eval"
    proc = subprocess.run(
        [sys.executable, "-c", SCRIPT, str(out), str(FRAMES)],
        env=ros_env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout.strip().splitlines()[-1])
    assert report["escaped"] == []  # no KeyboardInterrupt cut a message short
    assert report["context_shut_down"]  # rclpy still stopped the node on SIGINT

    summary = json.loads((out / "summary.json").read_text())
    with (out / "mse.csv").open() as stream:
        rows = list(csv.DictReader(stream))
    assert summary["topics"][FILTERED]["frames"] == FRAMES
    assert [int(row["frame"]) for row in rows if row["topic"] == FILTERED] == list(range(FRAMES))
    assert metadata_counts(out / "bag") == {MSE: FRAMES, TRUTH: FRAMES, FILTERED: FRAMES} | {
        "/landmarks/measured": 0
    }
    assert bag_counts_rosbags(out / "bag") == {MSE: FRAMES, TRUTH: FRAMES, FILTERED: FRAMES}
