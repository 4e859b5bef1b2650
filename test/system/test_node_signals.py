"""Every stop signal a user can send stops a node cleanly: exit code 0, no traceback, and the
evaluator's outputs complete (its bag read by rosbags, summary.json written). SIGHUP (a closed
terminal, ``kill -HUP``) ended the process on the spot, rclpy handling only SIGINT and SIGTERM:
the bag was left without its summary ("File end magic is invalid") and summary.json missing."""

from __future__ import annotations

import json
import signal
import time

import pytest
from ros_env import ros_args
from rosbags.highlevel import AnyReader

# (node, signal): the evaluator for its outputs, a filter node for the plain stop
CASES = [
    ("evaluator_node", signal.SIGHUP),
    ("evaluator_node", signal.SIGTERM),
    ("evaluator_node", signal.SIGINT),
    ("ukf_node", signal.SIGHUP),
]


@pytest.mark.parametrize("node, sig", CASES, ids=[f"{n}-{s.name}" for n, s in CASES])
def test_a_stop_signal_ends_the_node_cleanly(launch, tmp_path, node, sig):
    out = tmp_path / "eval"
    args = ros_args(output_dir=str(out)) if node == "evaluator_node" else []
    proc = launch(node, *args)
    deadline = time.monotonic() + 30.0
    while "[INFO]" not in proc.stderr():  # up: its start-up line is out
        assert proc.alive() and time.monotonic() < deadline, proc.stderr()
        time.sleep(0.05)
    proc.send_signal(sig)
    assert proc.wait(timeout_s=20) == 0, proc.stderr()
    assert "Traceback" not in proc.stderr()
    if node == "evaluator_node":
        assert json.loads((out / "summary.json").read_text())["write_errors"] == {}
        with AnyReader([out / "bag"]) as reader:
            assert reader.message_count == 0
