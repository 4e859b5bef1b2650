"""Crash scenarios of ``make reliability`` and the CI tests: evaluator_node stopped by a signal or
SIGKILL mid-stream (what its bag holds, what recovery gives back), ukf_node and publisher_node
killed and restarted; shared pieces in ``bench/reliability/scenarios.py``.
"""

from __future__ import annotations

import random
import signal
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import PointCloud2

from bench.common import DEEP_HISTORY, ros_args
from bench.common import VenvNodeProcess as NodeProcess
from bench.reliability.scenarios import (
    FRAME_NS,
    T0_NS,
    Client,
    ScenarioError,
    offline_estimates,
    same_message,
    valid_frames,
)
from face_filter.nodes.common import landmark_qos

TRUTH, MEASURED, FILTERED, MSE = (
    "/landmarks/ground_truth",
    "/landmarks/measured",
    "/landmarks/filtered",
    "/evaluation/mse",
)
CLOUD_TOPICS = (TRUTH, MEASURED, FILTERED)


class Feeder:
    """Publishes ground truth, measured and filtered frames (the same valid frame on all three,
    so every frame is scored twice) at a fixed rate, counting what it published."""

    def __init__(self, client: Client, depth: int = 1000) -> None:
        self.client = client
        self.pubs = [client.publisher(topic, depth) for topic in CLOUD_TOPICS]
        self.frames = valid_frames(300)
        self.published = 0
        self.publish_times_ns: list[int] = []

    def wait_matched(self, procs: tuple[NodeProcess, ...], timeout_s: float = 30.0) -> None:
        self.client.spin_until(
            lambda: all(p.get_subscription_count() >= 1 for p in self.pubs),
            timeout_s,
            "the evaluator's subscriptions",
            procs,
        )

    def publish_frame(self) -> None:
        k = self.published
        frame = self.frames[k % len(self.frames)]
        frame.header.stamp.sec, frame.header.stamp.nanosec = divmod(
            T0_NS + k * FRAME_NS, 1_000_000_000
        )
        for pub in self.pubs:
            pub.publish(frame)
        self.publish_times_ns.append(time.time_ns())
        self.published += 1

    def run(
        self,
        duration_s: float,
        rate_hz: float,
        procs: tuple[NodeProcess, ...] = (),
        stop: Callable[[], bool] = lambda: False,
    ) -> None:
        start = time.monotonic()
        while time.monotonic() - start < duration_s and not stop():
            self.publish_frame()
            next_s = start + self.published / rate_hz
            while time.monotonic() < next_s:
                self.client.executor.spin_once(
                    timeout_sec=max(0.0, min(0.002, next_s - time.monotonic()))
                )


def bag_counts_rosbags(folder: Path) -> dict[str, int]:
    """Messages per topic as rosbags reads them (raises if it cannot)."""
    from rosbags.highlevel import AnyReader

    counts: dict[str, int] = {}
    with AnyReader([folder]) as reader:
        for connection, _, _ in reader.messages():
            counts[connection.topic] = counts.get(connection.topic, 0) + 1
    return counts


def metadata_counts(folder: Path) -> dict[str, int]:
    import yaml

    info = yaml.safe_load((folder / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    return {
        t["topic_metadata"]["name"]: t["message_count"] for t in info["topics_with_message_count"]
    }


@dataclass
class SignalReport:
    signal: str
    exit_code: int
    published_frames: int
    received: dict[str, int]  # summary.json, per cloud topic
    scored: int  # summary.json frames over the scored topics
    metadata: dict[str, int]
    rosbags: dict[str, int]
    mcap_summary: dict[str, int]


SCORING_TIMEOUT_S = 30.0
MIN_SCORED = 50  # evaluation/mse messages per scored topic seen before the signal


def evaluator_signal(
    env: dict[str, str],
    log_dir: Path,
    sig: signal.Signals,
    rate_hz: float = 200.0,
    before_s: float = 1.0,
    seed: int = 0,
) -> SignalReport:
    """Stream into evaluator_node, send ``sig`` at a random moment while still streaming (so
    messages are in flight while it shuts down), then compare summary.json, metadata.yaml, the MCAP
    summary and what rosbags reads."""
    import json

    from face_filter.io.bag import bag_topics

    rng = random.Random(seed)
    out = log_dir / f"eval_{sig.name}_{seed}"
    evaluator = NodeProcess("evaluator_node", ros_args(output_dir=str(out)), env, log_dir)
    client = Client(int(env["ROS_DOMAIN_ID"]))
    scores: dict[str, int] = dict.fromkeys((MEASURED, FILTERED), 0)

    def on_score(msg: DiagnosticArray) -> None:
        for status in msg.status:
            scores[status.name] = scores.get(status.name, 0) + 1

    client.node.create_subscription(
        DiagnosticArray, MSE, on_score, landmark_qos("reliable", DEEP_HISTORY)
    )
    try:
        feeder = Feeder(client)
        feeder.wait_matched((evaluator,))
        # The signal goes at a random moment, but only once the evaluator scores both topics: a
        # loaded machine may hold its first callbacks back past ``before_s``.
        signal_at = time.monotonic() + before_s * rng.uniform(0.5, 1.5)
        feeder.run(
            SCORING_TIMEOUT_S,
            rate_hz,
            (evaluator,),
            stop=lambda: time.monotonic() >= signal_at and min(scores.values()) > MIN_SCORED,
        )
        if min(scores.values()) <= MIN_SCORED:
            raise ScenarioError(
                f"evaluator_node scored {scores} within {SCORING_TIMEOUT_S} s of streaming"
            )
        evaluator.send_signal(sig)
        feeder.run(2.0, rate_hz, stop=lambda: not evaluator.alive())
        code = evaluator.proc.wait(10.0)
    finally:
        client.close()
        evaluator.stop()
    summary = json.loads((out / "summary.json").read_text())
    received = {t: v["received"] for t, v in summary["topics"].items()}
    received[summary["ground_truth"]["topic"]] = summary["ground_truth"]["received"]
    scored = sum(v["frames"] for v in summary["topics"].values())
    return SignalReport(
        sig.name,
        code,
        feeder.published,
        received,
        scored,
        metadata_counts(out / "bag"),
        bag_counts_rosbags(out / "bag"),
        {t: c for t, (_, c) in bag_topics(out / "bag").items()},
    )


@dataclass
class KillRun:
    run: int
    killed_after_s: float
    published_frames: int
    readable_as_is: bool  # rosbags read the bag the killed writer left
    recovered: bool  # rosbags reads it after ``face-filter bag recover`` (or as is)
    recovered_truth_frames: int
    prefix_ok: bool  # the recovered ground-truth stamps are the first frames published, no gap
    lost_s: float  # kill time − last recovered log time
    lost_frames: int  # frames published more than 50 ms before the kill and not recovered


def evaluator_sigkill(
    env: dict[str, str],
    log_dir: Path,
    runs: int,
    rate_hz: float = 100.0,
    max_before_s: float = 3.0,
    seed: int = 0,
    use_cli: bool = False,
) -> list[KillRun]:
    """``runs`` times: start evaluator_node, stream for a random 0.2 … ``max_before_s`` s, SIGKILL
    it, then read its bag with rosbags, recover it if rosbags refuses it, and measure the loss."""
    import subprocess
    import sys

    from face_filter.io.bag import iter_bag_messages
    from face_filter.io.bag.recover import recover_bag
    from face_filter.io.pointcloud import cloud_stamp_ns

    rng = random.Random(seed)
    results = []
    for run in range(runs):
        out = log_dir / f"kill_{seed}_{run}"
        evaluator = NodeProcess("evaluator_node", ros_args(output_dir=str(out)), env, log_dir)
        # A new participant each run: an old one would still count the killed evaluator's readers
        # as matched until their lease expires, and stream into the void.
        client = Client(int(env["ROS_DOMAIN_ID"]))
        try:
            feeder = Feeder(client)
            feeder.wait_matched((evaluator,))
            before_s = rng.uniform(0.2, max_before_s)
            feeder.run(before_s, rate_hz, (evaluator,))
            kill_ns = time.time_ns()
            evaluator.kill()
        finally:
            client.close()
        bag = out / "bag"
        try:
            bag_counts_rosbags(bag)
            readable = True
        except Exception:  # noqa: BLE001 — rosbags' own errors (AnyReaderError, ...)
            readable = False
        if not readable:
            if use_cli:
                subprocess.run(
                    [str(Path(sys.prefix) / "bin" / "face-filter"), "bag", "recover", str(bag)],
                    check=True,
                    capture_output=True,
                )
            else:
                recover_bag(bag)
        try:
            bag_counts_rosbags(bag)
            recovered = True
        except Exception:  # noqa: BLE001
            recovered = False
        messages = list(iter_bag_messages(bag)) if recovered else []
        truth = [
            cloud_stamp_ns(deserialize_message(m.data, PointCloud2))
            for m in messages
            if m.topic == TRUTH
        ]
        expected = [T0_NS + k * FRAME_NS for k in range(len(truth))]
        last_ns = max((m.log_time_ns for m in messages), default=None)
        settled = sum(t < kill_ns - 50_000_000 for t in feeder.publish_times_ns)
        results.append(
            KillRun(
                run,
                before_s,
                feeder.published,
                readable,
                recovered,
                len(truth),
                truth == expected,
                (kill_ns - last_ns) / 1e9 if last_ns else before_s,
                max(0, settled - len(truth)),
            )
        )
    return results


# --- restarts ------------------------------------------------------------------------------------


@dataclass
class FilterRestartReport:
    frames: int  # ground-truth frames the evaluator scored
    evaluator_exit_code: int
    evaluator_alive_throughout: bool
    filtered_before_kill: int
    filtered_after_restart: int
    missed_frames: int  # measurements with no estimate (the filter was down)
    before_equals_clean_run: bool  # estimates before the kill: the uninterrupted offline filter's
    after_equals_restarted_oracle: bool  # after: an offline filter started at the restarted node's
    # first frame (found as the latest start that reproduces every estimate after the restart)
    restart_first_frame: int | None
    unrecorded_after_restart: (
        int  # estimates the new node published before the evaluator matched it
    )
    reconverged_after_frames: int | None  # frames after the restarted node's first one from which
    # every per-frame MSE is within 1 % of the uninterrupted filter's
    max_difference_um: list[
        float
    ]  # per frame from the restart, max |x_restarted − x_clean|, µm (first 12)


def _bag_clouds(bag: Path, topic: str) -> list[PointCloud2]:
    from face_filter.io.bag import iter_bag_messages

    return [deserialize_message(m.data, PointCloud2) for m in iter_bag_messages(bag, [topic])]


def _stamp(msg: PointCloud2) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def filter_restart(
    env: dict[str, str],
    log_dir: Path,
    rate_scale: float = 2.0,
    kill_at_frame: int = 90,
    restart_delay_s: float = 0.0,
) -> FilterRestartReport:
    """publisher_node → ukf_node → evaluator_node on the embedded sequence (300 frames, 30 fps);
    ukf_node is SIGKILLed once the client has seen ``kill_at_frame`` measurements and started again
    after ``restart_delay_s``; the evaluator's bag is then compared with offline filters."""
    from face_filter.core.metrics import mse_mm2
    from face_filter.io.pointcloud import cloud_to_points

    out = log_dir / "restart_eval"
    filter_args = ros_args(diagnostics_period_s=0.2)
    evaluator = NodeProcess("evaluator_node", ros_args(output_dir=str(out)), env, log_dir)
    ukf = NodeProcess("ukf_node", filter_args, env, log_dir)
    client = Client(int(env["ROS_DOMAIN_ID"]))
    alive = True
    publisher = None
    try:
        measured = client.collect(MEASURED)
        scored: list[DiagnosticArray] = []
        client.node.create_subscription(
            DiagnosticArray, MSE, scored.append, landmark_qos("reliable", 1000)
        )
        node = client.node
        client.spin_until(
            lambda: (
                node.count_subscribers(MEASURED) >= 3
                and node.count_subscribers(FILTERED) >= 1
                and node.count_publishers(FILTERED) >= 1
            ),
            30.0,
            "evaluator and ukf_node",
            (evaluator, ukf),
        )
        client.spin_until(
            lambda: client.matched_by("/ukf_node", FILTERED),
            10.0,
            "ukf_node's writer to match the evaluator",
            (evaluator, ukf),
        )
        publisher = NodeProcess(
            "publisher_node",
            ros_args(
                rate_scale=rate_scale, wait_for_subscribers=1, wait_for_measured_subscribers=3
            ),
            env,
            log_dir,
        )
        client.spin_until(
            lambda: len(measured) >= kill_at_frame, 60.0, "the stream", (evaluator, ukf, publisher)
        )
        ukf.kill()
        time.sleep(restart_delay_s)
        ukf = NodeProcess("ukf_node", filter_args, env, log_dir)
        client.spin_until(
            lambda: len(measured) >= 300, 60.0, "the end of the sequence", (evaluator, ukf)
        )
        count = -1
        while count != len(scored):  # until evaluation/mse is quiet for 1 s
            count = len(scored)
            end = time.monotonic() + 1.0
            while time.monotonic() < end:
                client.executor.spin_once(timeout_sec=0.05)
        alive = evaluator.alive()
    finally:
        client.close()
        if publisher is not None:
            # done; its final wait for acknowledgements would wait for the dead reader
            publisher.kill()
        ukf.stop()
        code = evaluator.stop()
    truth = {_stamp(m): cloud_to_points(m) for m in _bag_clouds(out / "bag", TRUTH)}
    measurements = _bag_clouds(out / "bag", MEASURED)
    estimates = {_stamp(m): m for m in _bag_clouds(out / "bag", FILTERED)}
    clean = dict(zip(map(_stamp, measurements), offline_estimates(measurements)))
    stamps = [_stamp(m) for m in measurements]
    have = [s in estimates for s in stamps]
    first_gap = have.index(False) if False in have else len(have)
    restart_index = next((i for i in range(first_gap, len(have)) if have[i]), len(have))
    before = [s for s in stamps[:first_gap]]
    after = [s for s in stamps[restart_index:] if s in estimates]
    # The new node's first estimates can go out before the evaluator has matched it: its first
    # frame is the latest start whose offline filter reproduces every recorded estimate.
    start, restarted = None, {}
    for candidate in range(restart_index, first_gap - 1, -1):
        trial = dict(zip(stamps[candidate:], offline_estimates(measurements[candidate:])))
        if all(same_message(estimates[s], trial[s]) for s in after):
            start, restarted = candidate, trial
            break
    fields = ("x", "y", "z")

    def mse(msg: PointCloud2, stamp_ns: int) -> float:
        return float(mse_mm2(cloud_to_points(msg, fields), truth[stamp_ns]))

    since = stamps[start:] if start is not None else []
    within = [
        abs(mse(restarted[s], s) - mse(clean[s], s)) <= 0.01 * mse(clean[s], s) for s in since
    ]
    reconverged = next((i for i in range(len(within)) if all(within[i:])), None)
    differences = [
        float(
            np.nanmax(
                np.abs(cloud_to_points(restarted[s], fields) - cloud_to_points(clean[s], fields))
            )
        )
        * 1e6
        for s in since[:12]
    ]
    return FilterRestartReport(
        frames=len(truth),
        evaluator_exit_code=code,
        evaluator_alive_throughout=alive,
        filtered_before_kill=len(before),
        filtered_after_restart=len(after),
        missed_frames=sum(not h for h in have),
        before_equals_clean_run=all(same_message(estimates[s], clean[s]) for s in before),
        after_equals_restarted_oracle=start is not None,
        restart_first_frame=start,
        unrecorded_after_restart=restart_index - start if start is not None else 0,
        reconverged_after_frames=reconverged,
        max_difference_um=differences,
    )


@dataclass
class PublisherRestartReport:
    diagnostics: dict[str, str]
    phases: list[
        dict[str, object]
    ]  # per publisher run: rate_scale, frames seen, first stamp, outcome


def publisher_restart(
    env: dict[str, str], log_dir: Path, max_gap_s: float = 0.3
) -> PublisherRestartReport:
    """ukf_node (``max_gap_s``) fed by publisher A (real time, SIGKILLed), then B (20× real time
    for 240 frames: its stamps run 7.6 s ahead of the clock; SIGINT), then C (real time). A → B is
    a forward gap of the restart time (> ``max_gap_s``): re-initialised by the gap rule; B → C
    jumps back by what B ran ahead (> reset_jump_s = 1 s): reset by the jump rule. Returns the
    diagnostics and, per run, whether the estimate of its first frame is that frame's measurement
    (a re-initialisation).
    """
    # Depth 1000 on every queue: a 20x run is 600 Hz, and a writer of the default depth 100
    # overwrites what a reader starved by load has not acknowledged yet (a lost frame is a gap).
    ukf = NodeProcess(
        "ukf_node",
        ros_args(diagnostics_period_s=0.2, max_gap_s=max_gap_s, qos_depth=DEEP_HISTORY),
        env,
        log_dir,
    )
    client = Client(int(env["ROS_DOMAIN_ID"]))
    phases: list[dict[str, object]] = []
    try:
        measured, filtered = client.collect(MEASURED), client.collect(FILTERED)
        client.collect(TRUTH)
        client.spin_until(
            lambda: client.node.count_subscribers(MEASURED) >= 2, 30.0, "ukf_node", (ukf,)
        )
        client.spin_until(
            lambda: client.matched_by("/ukf_node", FILTERED),
            10.0,
            "ukf_node's writer to match our subscription",
            (ukf,),
        )
        for rate, frames, stop_signal in (
            (1.0, 30, signal.SIGKILL),
            (20.0, 240, signal.SIGINT),
            (1.0, 30, signal.SIGINT),
        ):
            seen = len(measured)
            publisher = NodeProcess(
                "publisher_node",
                ros_args(
                    rate_scale=rate,
                    qos_depth=DEEP_HISTORY,
                    wait_for_subscribers=1,
                    wait_for_measured_subscribers=2,
                ),
                env,
                log_dir,
            )
            client.spin_until(
                lambda: len(measured) >= seen + frames,
                60.0,
                f"{frames} frames at {rate}x",
                (ukf, publisher),
            )
            publisher.stop(stop_signal)
            client.spin_quiet(measured, 0.3)  # what it sent before it died has arrived
            phases.append({"rate_scale": rate, "first_index": seen, "stop": stop_signal.name})
        # The node may miss the last messages a killed publisher sent to the client: wait until its
        # count of received messages stops growing, not for the client's count.
        client.spin_until(lambda: "/ukf_node" in client.diagnostics, 10.0, "diagnostics", (ukf,))
        received = None
        while received != client.diagnostics["/ukf_node"]["received"]:
            received = client.diagnostics["/ukf_node"]["received"]
            client.spin_quiet([], 0.5)
        diagnostics = dict(client.diagnostics["/ukf_node"])
        answered = int(diagnostics["received"]) - int(diagnostics["dropped_stale"])
        client.spin_until(lambda: len(filtered) >= answered, 5.0, "the last estimates", (ukf,))
        by_stamp = {
            _stamp(deserialize_message(m, PointCloud2)): deserialize_message(m, PointCloud2)
            for m in filtered
        }
        from face_filter.io.pointcloud import cloud_to_points

        for phase in phases:
            first = deserialize_message(measured[phase["first_index"]], PointCloud2)
            estimate = by_stamp.get(_stamp(first))
            phase["first_stamp_ns"] = _stamp(first)
            phase["reinitialised"] = estimate is not None and np.array_equal(
                cloud_to_points(estimate), cloud_to_points(first), equal_nan=True
            )
        for previous, phase in zip(phases, phases[1:]):
            last = deserialize_message(measured[phase["first_index"] - 1], PointCloud2)
            phase["jump_s"] = (phase["first_stamp_ns"] - _stamp(last)) / 1e9
    finally:
        client.close()
        ukf.stop()
    return PublisherRestartReport(diagnostics, phases)
