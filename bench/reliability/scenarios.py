"""Reliability scenarios shared by the CI tests (small counts) and ``make reliability``
(``python -m bench.reliability``, the full counts): each runs real node executables as
subprocesses in an isolated DDS domain (``face_filter.tools.processes.isolated_environment``) and
returns a report of plain numbers. The crash scenarios are in ``bench/reliability/crashes.py``.

- :func:`fuzz_filter_node` — malformed messages interleaved with a valid sequence into a running
  ``ukf_node``, next to a second ``ukf_node`` that gets only the valid sequence (the clean run).
- :class:`Client`, :func:`valid_frames`, :func:`offline_estimates`, :func:`same_message`: the
  pieces every scenario uses.
"""

from __future__ import annotations

import random
import signal
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import PointCloud2

from bench.common import DEEP_HISTORY, filter_measurement, ros_args
from bench.common import VenvNodeProcess as NodeProcess
from face_filter.core.filters import make_filter
from face_filter.core.filters.models import FilterConfig
from face_filter.core.tracker import LandmarkTracker
from face_filter.io.pointcloud import landmarks_to_cloud
from face_filter.nodes.common import FILTERED_SUBSCRIBERS_KEY, landmark_qos, writer_matched_all

N = 54
T0_NS = 1_700_000_000_000_000_000
FRAME_NS = 33_333_333


class ScenarioError(AssertionError):
    """A scenario could not run to the end (timeout, a node died); says which and why."""


def valid_frames(n_frames: int, seed: int = 0) -> list[PointCloud2]:
    """A valid landmark sequence at 30 fps: a slowly moving face, 1 mm noise, some occlusions."""
    rng = np.random.default_rng(seed)
    base = rng.normal(0.0, 0.05, (N, 3)) + [0.0, 0.0, 0.6]
    frames = []
    for k in range(n_frames):
        z = base + 0.01 * np.sin(k / 20.0) + rng.normal(0.0, 0.001, (N, 3))
        if k % 7 == 3:
            z[rng.integers(0, N, 3)] = np.nan  # occluded landmarks are valid input
        frames.append(landmarks_to_cloud(z, T0_NS + k * FRAME_NS, "camera_optical_frame"))
    return frames


def offline_estimates(frames: list[PointCloud2], kind: str = "ukf") -> list[PointCloud2]:
    """What a filter node publishes for ``frames`` (the node's own step, offline)."""
    tracker = LandmarkTracker(make_filter(kind, FilterConfig(), N))
    return [filter_measurement(tracker, msg, N)[1] for msg in frames]


def same_message(a: bytes | PointCloud2, b: bytes | PointCloud2) -> bool:
    """Equal as messages: every field, the data byte for byte. (Serialised CDR is not compared
    as bytes: rclpy leaves the alignment padding after each PointField name uninitialised.)"""

    def message(m):
        return deserialize_message(m, PointCloud2) if isinstance(m, bytes) else m

    return message(a) == message(b)


class Client:
    """This process's node in the scenario's domain: publishers, raw subscriptions, diagnostics."""

    def __init__(self, domain_id: int, name: str = "reliability_client") -> None:
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = Node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.diagnostics: dict[str, dict[str, str]] = {}
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, 100)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        self.context.try_shutdown()

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            self.diagnostics[status.name.split(":")[0]] = {
                kv.key: kv.value for kv in status.values
            }

    def matched_by(self, node_name: str, topic: str) -> bool:
        """Whether ``node_name``'s ``topic`` writer has matched, by its last /diagnostics, every
        subscription of ``topic`` this client sees (``nodes.common.writer_matched_all``)."""
        matched = self.diagnostics.get(node_name, {}).get(FILTERED_SUBSCRIBERS_KEY)
        return writer_matched_all(None if matched is None else int(matched), self.node, topic)

    def publisher(self, topic: str, depth: int = 100):
        return self.node.create_publisher(PointCloud2, topic, landmark_qos("reliable", depth))

    def collect(self, topic: str, depth: int = DEEP_HISTORY) -> list[bytes]:
        """Every message on ``topic``, raw."""
        received: list[bytes] = []
        self.node.create_subscription(
            PointCloud2, topic, received.append, landmark_qos("reliable", depth), raw=True
        )
        return received

    def spin_quiet(self, messages: list, quiet_s: float, timeout_s: float = 10.0) -> None:
        """Spin until ``messages`` has not grown for ``quiet_s`` (at most ``timeout_s``)."""
        deadline = time.monotonic() + timeout_s
        count, since = len(messages), time.monotonic()
        while time.monotonic() - since < quiet_s and time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.01)
            if len(messages) != count:
                count, since = len(messages), time.monotonic()

    def _drain(self, condition: Callable[[], bool], seconds: float) -> None:
        """Spin for at most ``seconds`` or until ``condition`` holds."""
        deadline = time.monotonic() + seconds
        while not condition() and time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.01)

    def spin_until(
        self,
        condition: Callable[[], bool],
        timeout_s: float,
        what: str,
        procs: tuple[NodeProcess, ...] = (),
    ) -> None:
        deadline = time.monotonic() + timeout_s
        while not condition():
            for proc in procs:
                if not proc.alive():
                    self._drain(condition, 1.0)  # what it sent before it exited may be queued
                    if condition():
                        return
                    raise ScenarioError(
                        f"{proc.name} exited with {proc.returncode} while waiting for "
                        f"{what}; stderr: {proc.stderr()[-2000:]}"
                    )
            if time.monotonic() > deadline:
                raise ScenarioError(
                    f"timed out after {timeout_s} s waiting for {what}; last diagnostics: "
                    f"{self.diagnostics}"
                )
            self.executor.spin_once(timeout_sec=0.01)


@dataclass
class FuzzReport:
    malformed_sent: int
    valid_sent: int
    kinds: dict[str, int]
    fuzzed_diagnostics: dict[str, str]
    clean_diagnostics: dict[str, str]
    estimates_equal_clean_run: bool
    estimates_equal_offline: bool
    alive_at_end: bool
    exit_code: int
    warning_lines: int
    wall_s: float
    mismatched_frames: list[int] = field(default_factory=list)


def fuzz_filter_node(
    env: dict[str, str],
    log_dir: Path,
    n_malformed: int,
    n_frames: int = 300,
    seed: int = 0,
    max_burst: int = 40,
    timeout_s: float = 600.0,
) -> FuzzReport:
    """``n_malformed`` malformed messages (``hostile_messages``) in random bursts of at most
    ``max_burst`` between the ``n_frames`` valid frames, into ``ukf_node``; ``ukf_clean`` (same
    executable, remapped) gets only the valid frames. After each valid frame the client waits for
    both estimates, so at most ``max_burst`` + 1 messages are in flight and no KEEP_LAST queue
    (depth 100) can overflow: every message reaches the node."""
    from bench.reliability.hostile_messages import malformed_cloud

    start_s = time.monotonic()
    rng = random.Random(seed)
    frames = valid_frames(n_frames, seed)
    cuts = sorted(rng.randrange(n_malformed + 1) for _ in range(n_frames - 1))
    bursts = [b - a for a, b in zip([0, *cuts], [*cuts, n_malformed])]
    while max(bursts) > max_burst:  # spread over-long bursts onto their neighbours
        i = bursts.index(max(bursts))
        j = min(range(len(bursts)), key=lambda k: bursts[k])
        moved = bursts[i] - max_burst
        bursts[i] -= moved
        bursts[j] += moved
    params = dict(diagnostics_period_s=0.2)
    fuzzed = NodeProcess("ukf_node", ros_args(**params), env, log_dir)
    clean = NodeProcess(
        "ukf_node",
        [
            *ros_args(**params),
            "-r",
            "__node:=ukf_clean",
            "-r",
            "landmarks/measured:=clean/measured",
            "-r",
            "landmarks/filtered:=clean/filtered",
        ],
        env,
        log_dir,
    )
    procs = (fuzzed, clean)
    client = Client(int(env["ROS_DOMAIN_ID"]))
    kinds: dict[str, int] = {}
    try:
        pub, clean_pub = client.publisher("landmarks/measured"), client.publisher("clean/measured")
        out, clean_out = client.collect("landmarks/filtered"), client.collect("clean/filtered")
        client.spin_until(
            lambda: (
                pub.get_subscription_count()
                and clean_pub.get_subscription_count()
                and client.node.count_publishers("/landmarks/filtered")
                and client.node.count_publishers("/clean/filtered")
            ),
            30.0,
            "the filter nodes",
            procs,
        )
        client.spin_until(
            lambda: (
                client.matched_by("/ukf_node", "/landmarks/filtered")
                and client.matched_by("/ukf_clean", "/clean/filtered")
            ),
            10.0,
            "both nodes' writers to match our subscriptions",
            procs,
        )
        for k, (frame, burst) in enumerate(zip(frames, bursts)):
            for _ in range(burst):
                msg, kind = malformed_cloud(rng)
                kinds[kind] = kinds.get(kind, 0) + 1
                pub.publish(msg)
            pub.publish(frame)
            clean_pub.publish(frame)
            client.spin_until(
                lambda: len(out) > k and len(clean_out) > k,
                30.0,
                f"the estimates of frame {k}",
                procs,
            )
        total = n_malformed + n_frames
        client.spin_until(
            lambda: (
                int(client.diagnostics.get("/ukf_node", {}).get("received", -1)) >= total
                and int(client.diagnostics.get("/ukf_clean", {}).get("received", -1)) >= n_frames
            ),
            10.0,
            "the final diagnostics",
            procs,
        )
        alive = all(p.alive() for p in procs)
        expected = offline_estimates(frames)
        mismatched = [
            k
            for k, (a, b, c) in enumerate(zip(out, clean_out, expected))
            if not (same_message(a, b) and same_message(a, c))
        ]
        report = FuzzReport(
            malformed_sent=n_malformed,
            valid_sent=n_frames,
            kinds=dict(sorted(kinds.items())),
            fuzzed_diagnostics=client.diagnostics["/ukf_node"],
            clean_diagnostics=client.diagnostics["/ukf_clean"],
            estimates_equal_clean_run=len(out) == len(clean_out) == n_frames
            and all(same_message(a, b) for a, b in zip(out, clean_out)),
            estimates_equal_offline=len(out) == n_frames
            and all(same_message(a, c) for a, c in zip(out, expected)),
            alive_at_end=alive,
            exit_code=0,
            warning_lines=0,
            wall_s=0.0,
            mismatched_frames=mismatched,
        )
    finally:
        client.close()
        codes = [p.stop(signal.SIGINT) for p in procs]
    report.exit_code = codes[0]
    report.warning_lines = sum(
        "rejected malformed message" in line for line in fuzzed.stderr().splitlines()
    )
    report.wall_s = time.monotonic() - start_s
    return report
