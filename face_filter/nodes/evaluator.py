"""The evaluator node: scores estimate topics against ground truth and records everything.

Subscribes (raw, CDR bytes) to ``landmarks/ground_truth``, ``measured_topic`` (scored too: the raw
baseline) and each of ``estimate_topics``. Every message is written into ``OUT/bag/`` (rosbag2,
MCAP) exactly as received, then decoded from those bytes (:mod:`face_filter.io.pointcloud_cdr`)
and matched to the ground-truth message with the same header stamp, in bounded buffers
(``max_pending`` messages each; evictions are counted).

Each match gives one per-frame MSE (mm², :func:`face_filter.core.metrics.mse_mm2`):
- published on ``evaluation/mse`` as ``diagnostic_msgs/DiagnosticArray``: one message per
  (topic, frame) match, ``header.stamp`` = the frame's stamp, ``header.frame_id`` = the
  ground truth's, one ``DiagnosticStatus`` named after the scored topic (resolved name) with
  values ``mse_mm2``, ``rmse_mm``, ``frame``, ``stamp_ns``; also recorded into the bag;
- appended to ``OUT/mse.csv`` (``topic,stamp_ns,frame,mse_mm2``; ``frame`` = 0-based index of
  the ground-truth message in arrival order), flushed every ``FLUSH_PERIOD_S``.

On shutdown (SIGINT, SIGTERM) it writes ``OUT/summary.json`` and closes the bag and the CSV.
Both signals stop it the same way (:func:`stop_on_sigint_as_on_sigterm`): rclpy shuts the context
down, the message in hand is recorded and scored whole, and the executor returns. So every score
is in summary.json, ``mse.csv`` and the bag alike, and every recorded message is counted.
"""

from __future__ import annotations

import json
import math
import signal
import sys
from array import array
from collections.abc import Sequence
from functools import partial
from pathlib import Path
from typing import IO, Any

from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import PointCloud2

from face_filter.core.matching import Match, StampMatcher, mse_statistics
from face_filter.core.metrics import mse_mm2
from face_filter.io.bag import Rosbag2Writer, offered_qos_yaml
from face_filter.io.diagnostics_cdr import OK, Status, diagnostic_array_cdr
from face_filter.io.pointcloud import MalformedCloudError, cloud_stamp_ns, cloud_to_points
from face_filter.io.pointcloud_cdr import parse_pointcloud2
from face_filter.nodes.common import (
    ParamSpec,
    StartupError,
    create_draining_subscription,
    landmark_qos,
    qos_specs,
    run_node,
)
from face_filter.nodes.lifecycle import ManagedNode

CLOUD_TYPE = "sensor_msgs/msg/PointCloud2"
MSE_TYPE = "diagnostic_msgs/msg/DiagnosticArray"
TRUTH_TOPIC = "landmarks/ground_truth"
MSE_TOPIC = "evaluation/mse"
CSV_HEADER = "topic,stamp_ns,frame,mse_mm2\n"
FLUSH_PERIOD_S = 0.5

EVALUATOR_SPECS = (
    ParamSpec(
        "estimate_topics",
        ["landmarks/filtered"],
        "Estimate topics (PointCloud2) to score",
        read_only=True,
    ),
    ParamSpec(
        "measured_topic",
        "landmarks/measured",
        "Measurement topic: scored as the raw baseline and recorded",
        read_only=True,
    ),
    ParamSpec(
        "output_dir",
        "",
        "Output folder for bag/, mse.csv and summary.json (required)",
        read_only=True,
        constraints="not empty; OUT/bag must not exist",
    ),
    ParamSpec(
        "max_pending",
        2000,
        "Messages buffered per topic while waiting for a match; the oldest are evicted",
        low=1,
        high=1_000_000,
        read_only=True,
    ),
    *qos_specs("the subscribed topics and evaluation/mse"),
)


class EvaluatorNode(ManagedNode):
    """Records and scores landmark topics (module docstring). Managed
    (:mod:`face_filter.nodes.lifecycle`): configure checks the parameters and opens the bag and
    mse.csv, activate subscribes and publishes, deactivate pauses the recording, cleanup (and
    shutdown) writes summary.json and closes the outputs."""

    def __init__(self, node_name: str = "evaluator_node", **node_kwargs) -> None:
        self._closed = True
        super().__init__(node_name, EVALUATOR_SPECS, **node_kwargs)

    def _configure(self) -> None:
        """Check the topics and ``output_dir``; open the bag and mse.csv."""
        self.truth_topic = self.resolve_topic_name(TRUTH_TOPIC)
        self.scored_topics = self._scored_topics()
        self.out_dir = self._output_dir()  # last: a refused start-up leaves no folder behind
        self.matcher = StampMatcher(self.scored_topics, self.params["max_pending"])
        # Every score is kept for the exact medians of summary.json: 8 bytes each (array of C
        # doubles).
        self.mse: dict[str, array] = {topic: array("d") for topic in self.scored_topics}
        self.received: dict[str, int] = {t: 0 for t in (self.truth_topic, *self.scored_topics)}
        self.rejected: dict[str, int] = dict.fromkeys(self.received, 0)
        self._closed = False
        self._truth_frame_id = ""
        self.bag = Rosbag2Writer(self.out_dir / "bag", flush_period_s=FLUSH_PERIOD_S)
        self.csv: IO[str] = (self.out_dir / "mse.csv").open("w")
        self.csv.write(CSV_HEADER)
        self.bag.add_topic(
            self.resolve_topic_name(MSE_TOPIC), MSE_TYPE, offered_qos_profiles=self._qos_yaml()
        )
        for topic in (self.truth_topic, *self.scored_topics):
            self.bag.add_topic(topic, CLOUD_TYPE, offered_qos_profiles=self._qos_yaml())

    def _activate(self) -> None:
        """evaluation/mse, the subscriptions, the CSV's flush timer."""
        qos = landmark_qos(self.params["qos_reliability"], self.params["qos_depth"])
        self.mse_pub = self.create_publisher(DiagnosticArray, MSE_TOPIC, qos)
        for topic in (self.truth_topic, *self.scored_topics):
            # draining: at 1 kHz × 3 topics the executor's per-message cost alone would saturate
            # the node
            create_draining_subscription(
                self, PointCloud2, topic, partial(self._handle_message, topic), qos, raw=True
            )
        self.create_timer(FLUSH_PERIOD_S, self.csv.flush)
        self.get_logger().info(
            f"scoring {', '.join(self.scored_topics)} against {self.truth_topic}; "
            f"writing {self.out_dir}"
        )

    def _cleanup(self) -> None:
        self.close()

    # -- set-up -----------------------------------------------------------------------------------
    def _output_dir(self) -> Path:
        """``output_dir``, created; StartupError if empty or if its bag folder exists."""
        text = self.params["output_dir"]
        if not text:
            raise StartupError(
                "invalid parameter 'output_dir' = '': must be set (the folder for "
                "bag/, mse.csv and summary.json)"
            )
        out = Path(text).expanduser()
        if (out / "bag").exists():
            raise StartupError(
                f"invalid parameter 'output_dir' = {text!r}: {out / 'bag'} already "
                "exists; choose a new folder or remove it"
            )
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise StartupError(f"invalid parameter 'output_dir' = {text!r}: {err}") from None
        return out

    def _scored_topics(self) -> list[str]:
        """Resolved names of the measured topic and the estimate topics, all distinct."""
        if not self.params["estimate_topics"]:
            raise StartupError(
                "invalid parameter 'estimate_topics' = []: must name at least one topic to score"
            )
        names = [self.params["measured_topic"], *self.params["estimate_topics"]]
        try:
            resolved = [self.resolve_topic_name(name) for name in names]
        except RuntimeError as err:  # rclpy's RCLError for an invalid topic name
            raise StartupError(
                f"invalid parameter 'estimate_topics' or 'measured_topic' ({names}): {err}"
            ) from None
        if len(set(resolved + [self.truth_topic])) != len(resolved) + 1:
            raise StartupError(
                f"invalid parameter 'estimate_topics' = {self.params['estimate_topics']!r}: "
                f"topics must be distinct from each other, from measured_topic "
                f"and from {self.truth_topic} (resolved: {resolved})"
            )
        return resolved

    def _qos_yaml(self) -> str:
        """This node's QoS as rosbag2's offered_qos_profiles text."""
        return offered_qos_yaml(
            reliability=self.params["qos_reliability"], depth=self.params["qos_depth"]
        )

    # -- messages ---------------------------------------------------------------------------------
    def _handle_message(self, topic: str, data: bytes) -> None:
        """Record the CDR bytes, decode, match and score."""
        self.bag.write(topic, data, self.get_clock().now().nanoseconds)
        self.received[topic] += 1  # after the bag: a failed write is not counted as recorded
        try:
            msg = parse_pointcloud2(data)
            points_m = cloud_to_points(msg)
            stamp_ns = cloud_stamp_ns(msg)
        except MalformedCloudError as err:
            self._reject(topic, str(err))
            return
        if topic == self.truth_topic:
            self._truth_frame_id = msg.header.frame_id
            matches = self.matcher.add_truth(stamp_ns, points_m)
        else:
            match = self.matcher.add_estimate(topic, stamp_ns, points_m)
            matches = [] if match is None else [match]
        for match in matches:
            self._score(match)

    def _reject(self, topic: str, reason: str) -> None:
        """Count an undecodable message (it stays in the bag) and warn, throttled."""
        self.rejected[topic] += 1
        self.get_logger().warning(
            f"{topic}: rejected message: {reason}", throttle_duration_sec=5.0
        )

    def _score(self, match: Match) -> None:
        """MSE of one match: CSV row, evaluation/mse message (published and recorded)."""
        if match.estimate_m.shape != match.truth_m.shape:
            self._reject(
                match.topic,
                f"{match.estimate_m.shape[0]} points, ground truth has {match.truth_m.shape[0]}",
            )
            return
        mse = float(mse_mm2(match.estimate_m, match.truth_m))
        data = self._mse_message(match, mse)
        # The bag first: a score whose recording failed is in neither the CSV nor summary.json.
        self.bag.write(self.mse_pub.topic_name, data, self.get_clock().now().nanoseconds)
        self.mse[match.topic].append(mse)
        self.csv.write(f"{match.topic},{match.stamp_ns},{match.frame},{mse!r}\n")
        try:
            self.mse_pub.publish(data)  # published as the recorded bytes
        except (
            RuntimeError
        ):  # rclpy's RCLError: SIGINT/SIGTERM shut the context down mid-callback;
            if (
                self.context.ok()
            ):  # the score is recorded (bag, CSV, summary), so counts still agree
                raise

    def _mse_message(self, match: Match, mse: float) -> bytes:
        """The CDR bytes of the evaluation/mse message of one match."""
        values = (
            ("mse_mm2", repr(mse)),
            ("rmse_mm", repr(math.sqrt(mse))),
            ("frame", str(match.frame)),
            ("stamp_ns", str(match.stamp_ns)),
        )
        status = Status(OK, match.topic, f"frame {match.frame}", self.get_name(), values)
        sec, nanosec = divmod(match.stamp_ns, 1_000_000_000)
        return diagnostic_array_cdr(sec, nanosec, self._truth_frame_id, [status])

    # -- shutdown ---------------------------------------------------------------------------------
    def summary(self) -> dict[str, Any]:
        """What summary.json holds: per scored topic the MSE statistics and message counts."""
        topics = {
            topic: {
                **mse_statistics(values),
                "received": self.received[topic],
                "rejected": self.rejected[topic],
                "evicted_unmatched": self.matcher.evicted[topic],
            }
            for topic, values in self.mse.items()
        }
        truth = {
            "topic": self.truth_topic,
            "frames": self.matcher.truth_frames,
            "received": self.received[self.truth_topic],
            "rejected": self.rejected[self.truth_topic],
            "evicted": self.matcher.evicted_truth,
        }
        return {"ground_truth": truth, "topics": topics, "bag": "bag", "mse_csv": "mse.csv"}

    def close(self) -> None:
        """Write summary.json, close the CSV and the bag (idempotent)."""
        if self._closed:
            return
        self._closed = True
        (self.out_dir / "summary.json").write_text(json.dumps(self.summary(), indent=2) + "\n")
        self.csv.close()
        self.bag.close()


def stop_on_sigint_as_on_sigterm() -> None:
    """Make SIGINT stop this process as SIGTERM does: call before ``rclpy.init``.

    rclpy's handlers shut the context down from a thread of their own, and its SIGINT handler then
    calls the handler it replaced, Python's, which raises KeyboardInterrupt in the main thread at
    whatever line it is running: between two writes of one message (the score in ``mse.csv`` and
    summary.json, not in the bag), or inside the MCAP writer's bookkeeping. With SIGINT's Python
    handler reset to the default action, which rclpy does not chain to (as for SIGTERM), no
    exception interrupts a callback: the one in progress finishes and the executor stops at its
    next wait. Before ``rclpy.init`` and after its shutdown, SIGINT ends the process at once.
    """
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def main(args: Sequence[str] | None = None) -> None:
    """``evaluator_node``."""
    stop_on_sigint_as_on_sigterm()
    sys.exit(run_node(EvaluatorNode, args))
