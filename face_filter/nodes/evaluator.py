"""The evaluator node: scores estimate topics against ground truth and records everything.

Subscribes (raw, CDR bytes) to ``landmarks/ground_truth``, ``measured_topic`` (scored too: the raw
baseline) and each of ``estimate_topics``. Every message is written into ``OUT/bag/`` (rosbag2,
MCAP) exactly as received, then goes through the evaluator's step
(:class:`face_filter.pipeline.evaluation.EvaluationStep`): decoded from those bytes and matched
to the ground-truth message with the same header stamp, in bounded buffers (``max_pending``
messages each; evictions are counted).

Each match gives one per-frame MSE (mm², :func:`face_filter.core.metrics.mse_mm2`):
- published on ``evaluation/mse`` as ``diagnostic_msgs/DiagnosticArray``: one message per
  (topic, frame) match, ``header.stamp`` = the frame's stamp, ``header.frame_id`` = the
  ground truth's, one ``DiagnosticStatus`` named after the scored topic (resolved name) with
  values ``mse_mm2``, ``rmse_mm``, ``frame``, ``stamp_ns``; also recorded into the bag;
- appended to ``OUT/mse.csv`` (``topic,stamp_ns,frame,mse_mm2``; ``frame`` = 0-based index of
  the ground-truth message in arrival order), flushed every ``FLUSH_PERIOD_S``.

A write failure (a full disk, a file-size limit) does not stop the node. The bag's first failed
write logs one error line and ends the recording: the bag is closed at shutdown with what it held
before, while scoring goes on. ``mse.csv`` is written in batches, each whole or not at all
(:class:`AppendFile`): a batch that does not fit is kept in memory and tried again at each flush
and at shutdown, so the file has every score once there is room. After any write failure the
process exits with ``WRITE_FAILURE_EXIT_CODE`` instead of 0, and summary.json says what failed
(``write_errors``).

On shutdown (SIGINT, SIGTERM) it writes ``OUT/summary.json`` and closes the bag and the CSV.
Both signals stop it the same way (:func:`stop_on_sigint_as_on_sigterm`): rclpy shuts the context
down, the message in hand is recorded and scored whole, and the executor returns. So every score
is in summary.json, ``mse.csv`` and the bag alike, and every recorded message is counted.
"""

from __future__ import annotations

import json
import os
import signal
import sys
from collections.abc import Sequence
from functools import partial
from pathlib import Path
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import PointCloud2

from face_filter.io.bag import BagError, Rosbag2Writer, offered_qos_yaml
from face_filter.io.bag.recover import recover_bag
from face_filter.nodes.common import (
    ParamSpec,
    StartupError,
    create_draining_subscription,
    landmark_qos,
    qos_specs,
    run_node,
)
from face_filter.nodes.lifecycle import ManagedNode
from face_filter.pipeline.evaluation import CSV_HEADER, EvaluationStep

CLOUD_TYPE = "sensor_msgs/msg/PointCloud2"
MSE_TYPE = "diagnostic_msgs/msg/DiagnosticArray"
TRUTH_TOPIC = "landmarks/ground_truth"
MSE_TOPIC = "evaluation/mse"
FLUSH_PERIOD_S = 0.5
# Exit code after a shutdown that followed a write failure (the outputs are short of something).
WRITE_FAILURE_EXIT_CODE = 1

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
        self.write_errors: dict[str, str] = {}
        super().__init__(node_name, EVALUATOR_SPECS, **node_kwargs)

    def _configure(self) -> None:
        """Check the topics and ``output_dir``; open the bag and mse.csv."""
        self.truth_topic = self.resolve_topic_name(TRUTH_TOPIC)
        self.scored_topics = self._scored_topics()
        self.out_dir = self._output_dir()  # last: a refused start-up leaves no folder behind
        self.step = EvaluationStep(
            self.truth_topic,
            self.scored_topics,
            self.params["max_pending"],
            self.resolve_topic_name(MSE_TOPIC),
            self.get_name(),
        )
        self._closed = False
        # What failed to be written, by output (bag, mse.csv, summary.json): each logged once.
        self.write_errors: dict[str, str] = {}
        try:
            self.bag = Rosbag2Writer(self.out_dir / "bag", flush_period_s=FLUSH_PERIOD_S)
            self.csv = AppendFile(self.out_dir / "mse.csv")
        except OSError as err:
            raise StartupError(
                f"invalid parameter 'output_dir' = {self.params['output_dir']!r}: cannot write "
                f"{err.filename or self.out_dir} ({err.strerror or err})"
            ) from None
        self.csv.append(CSV_HEADER)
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
        self.create_timer(FLUSH_PERIOD_S, self._flush_csv)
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
        for folder in (out, *out.parents):
            if folder.exists() and not folder.is_dir():
                where = "is a file" if folder == out else f"is under {folder}, a file"
                raise StartupError(
                    f"invalid parameter 'output_dir' = {text!r}: {where}, not a folder"
                )
        if (out / "bag").exists():
            raise StartupError(
                f"invalid parameter 'output_dir' = {text!r}: {out / 'bag'} already "
                "exists; choose a new folder or remove it"
            )
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise StartupError(
                f"invalid parameter 'output_dir' = {text!r}: cannot create it "
                f"({err.strerror or err})"
            ) from None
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
        """Record the CDR bytes; the step decodes, matches and scores; each score goes to the
        CSV, its evaluation/mse message to the bag and the topic."""
        self._record(topic, data)
        result = self.step.process(topic, data)
        if result.rejection:
            self.get_logger().warning(result.rejection, throttle_duration_sec=5.0)
        for score, output in zip(result.scores, result.outputs):
            self._record(output.topic, output.payload)
            self.csv.append(score.csv_row)
            try:
                self.mse_pub.publish(output.payload)  # published as the recorded bytes
            except RuntimeError:  # rclpy's RCLError: SIGINT/SIGTERM shut the context down
                if self.context.ok():  # mid-callback; the score is recorded (bag, CSV, summary)
                    raise

    # -- writing ----------------------------------------------------------------------------------
    def _record(self, topic: str, data: bytes) -> None:
        """Append one message to the bag, unless an earlier write failed (then nothing more is
        recorded: the bag keeps what it held); the first failure logs one line."""
        if "bag" in self.write_errors:
            return
        try:
            self.bag.write(topic, data, self.get_clock().now().nanoseconds)
        except (OSError, BagError) as err:
            self._write_failed("bag", err, "recording stopped; scoring goes on")

    def _flush_csv(self) -> None:
        """Write the scores appended since the last flush to mse.csv (each batch whole or not at
        all); the first failure logs one line, later ones retry quietly."""
        err = self.csv.flush()
        if err is not None and "mse.csv" not in self.write_errors:
            self._write_failed(
                "mse.csv", err, "its scores are kept in memory and written once there is room"
            )

    def _write_failed(self, output: str, err: BaseException, consequence: str) -> None:
        """Remember and log (once per output) a write failure."""
        if output in self.write_errors:
            return
        reason = _write_error_text(err)
        self.write_errors[output] = reason
        self.get_logger().error(f"cannot write {self.out_dir / output}: {reason}; {consequence}")

    def _seal_bag(self) -> None:
        """After a failed write the writer closed the bag at its last flush that reached the
        disk; if even that found no room, rewrite what the file holds as a complete bag
        (``face-filter bag recover``, in place: the original kept as ``*.mcap.damaged``; a bag
        that is complete is left alone)."""
        folder = self.out_dir / "bag"
        try:
            report = recover_bag(folder)
        except (OSError, BagError) as err:
            self.get_logger().error(
                f"cannot close {folder} ({_write_error_text(err)}): run "
                f"`face-filter bag recover {folder}` once there is room"
            )
            return
        self.get_logger().info(
            f"{folder}: closed with the {report.messages} messages before the failure"
        )

    # -- shutdown ---------------------------------------------------------------------------------
    def summary(self) -> dict[str, Any]:
        """What summary.json holds: per scored topic the MSE statistics and message counts."""
        return {
            **self.step.summary(),
            "bag": "bag",
            "mse_csv": "mse.csv",
            "write_errors": dict(self.write_errors),
        }

    def close(self) -> None:
        """Write summary.json, close the CSV and the bag (idempotent)."""
        if self._closed:
            return
        self._closed = True
        try:
            self.bag.close()
        except (OSError, BagError) as err:
            self._write_failed("bag", err, "recording stopped")
        if "bag" in self.write_errors:
            self._seal_bag()
        self._flush_csv()
        self.csv.close()
        missing = self.csv.pending_rows()
        if missing:
            self.get_logger().error(
                f"{self.out_dir / 'mse.csv'} is missing its last {missing} rows "
                f"({self.write_errors.get('mse.csv', 'write failed')}); summary.json has them"
            )
        try:
            (self.out_dir / "summary.json").write_text(json.dumps(self.summary(), indent=2) + "\n")
        except OSError as err:
            self._write_failed("summary.json", err, "no summary")


class AppendFile:
    """A text file written in batches, each whole or not at all (the CSV of scores).

    :meth:`append` only queues text; :meth:`flush` writes everything queued with unbuffered
    writes. If a write fails (a full disk, a file-size limit), the file is cut back to its
    previous length, the batch stays queued, and the error is returned: the file is always a
    prefix of the appended text that ends at a batch boundary.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self._file = path.open("wb", buffering=0)
        self._size = 0
        self._pending: list[str] = []

    def append(self, text: str) -> None:
        """Queue ``text`` for the next :meth:`flush`."""
        self._pending.append(text)

    def pending_rows(self) -> int:
        """How many appended texts are not in the file yet."""
        return len(self._pending)

    def flush(self) -> OSError | None:
        """Write what is queued; None on success, else the error (nothing of it written)."""
        if not self._pending or self._file.closed:
            return None
        data = memoryview("".join(self._pending).encode())
        written = 0
        try:
            while written < len(data):
                written += self._file.write(data[written:])
        except OSError as err:
            try:
                os.ftruncate(self._file.fileno(), self._size)
            except OSError:
                pass
            return err
        self._size += written
        self._pending.clear()
        return None

    def close(self) -> None:
        """Close the file (what is still queued stays unwritten)."""
        self._file.close()


def _write_error_text(err: BaseException) -> str:
    """A write error in words: ``No space left on device``, ``File too large``, ... (the OSError
    behind a BagError when there is one)."""
    while not isinstance(err, OSError) and err.__cause__ is not None:
        err = err.__cause__
    if isinstance(err, OSError) and err.strerror:
        return err.strerror
    return " ".join(str(err).split())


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
    """``evaluator_node``: exit code 0 after a clean shutdown, ``WRITE_FAILURE_EXIT_CODE`` if an
    output could not be written whole."""
    stop_on_sigint_as_on_sigterm()
    nodes: list[EvaluatorNode] = []

    def make_node() -> EvaluatorNode:
        nodes.append(EvaluatorNode())
        return nodes[-1]

    code = run_node(make_node, args)
    if code == 0 and nodes and nodes[0].write_errors:
        code = WRITE_FAILURE_EXIT_CODE
    sys.exit(code)
