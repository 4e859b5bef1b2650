"""Where a filter node's per-message time goes, step by step, hot and at 30 Hz (cold).

In one process, no ROS graph: the steps of ``FilterNode._handle_measurement`` on real serialized
54-point clouds, each timed with ``perf_counter``: parse the CDR (``parse_pointcloud2``), decode
(``cloud_to_points`` + the unpadded check + stamp), ``tracker.process`` (predict + update),
write the estimate's CDR (``estimate_cdr``), the diagnostics window; and what the relay does
instead with the same bytes: rclpy's deserialize and serialize of the message.
"hot" runs the messages back to back; "cold" leaves a 1/30 s gap before each (busy-waiting, so
the CPU stays awake: what is lost is the caches' and predictors' state, as in a node at 30 Hz).
Also the rclpy executor's cost of one empty ``spin_once`` for the relay and for the filter node
(every message costs at least one), and the step of each filter kind.

    .venv/bin/python -m bench.nodes.node_step_breakdown [--quick]
"""

from __future__ import annotations

import argparse
import time
import timeit
from typing import Any

import numpy as np

from bench.common import (
    bench_session,
    landmark_frames,
    log,
    machine,
    main_for,
    ros_context,
    set_stamp,
)  # noqa: E402

GAP_S = 1.0 / 30.0
T0_NS = 1_700_000_000_000_000_000


def _busy_wait(seconds: float) -> None:
    end = time.perf_counter() + seconds
    while time.perf_counter() < end:
        pass


def breakdown(kind: str, hot: int, cold: int) -> dict[str, dict[str, float]]:
    """Median µs of each step, hot and cold, for filter ``kind``."""
    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import PointCloud2

    from face_filter.core.filters import make_filter
    from face_filter.core.filters.models import FilterConfig
    from face_filter.core.tracker import LandmarkTracker
    from face_filter.io import filter_messages as fm
    from face_filter.io.pointcloud import cloud_stamp_ns, cloud_to_points
    from face_filter.io.pointcloud_cdr import parse_pointcloud2
    from face_filter.nodes.filter_node import DiagnosticWindow

    frames = landmark_frames()
    tracker = LandmarkTracker(
        make_filter(kind, FilterConfig(), 54, shared_covariance=True)
    )  # as make_tracker builds it
    window = DiagnosticWindow()
    steps = (
        "parse",
        "decode",
        "track",
        "encode",
        "diagnostics_window",
        "relay_deserialize",
        "relay_serialize",
    )
    samples: dict[tuple[str, str], list[float]] = {}
    warm = 50
    for k in range(warm + hot + cold):
        regime = "hot" if k < warm + hot else "cold"
        if regime == "cold":
            _busy_wait(GAP_S)
        data = frames[k % len(frames)]
        set_stamp(data, T0_NS + k * 33_333_333)
        raw = bytes(data)
        t = [time.perf_counter()]
        msg = parse_pointcloud2(raw)
        t.append(time.perf_counter())
        z_m = cloud_to_points(msg, expected_count=54)
        fm.require_unpadded(msg)
        stamp_ns = cloud_stamp_ns(msg)
        t.append(time.perf_counter())
        outcome = tracker.process(z_m, stamp_ns)
        t.append(time.perf_counter())
        fm.estimate_cdr(tracker.filter, msg.header)
        t.append(time.perf_counter())
        window.add_processed(1e-4, outcome)
        t.append(time.perf_counter())
        relayed = deserialize_message(raw, PointCloud2)
        t.append(time.perf_counter())
        serialize_message(relayed)
        t.append(time.perf_counter())
        if k >= warm:
            for i, step in enumerate(steps):
                samples.setdefault((regime, step), []).append(t[i + 1] - t[i])
    result = {}
    for regime in ("hot", "cold"):
        medians = {step: float(np.median(samples[(regime, step)]) * 1e6) for step in steps}
        medians["filter_work"] = sum(medians[step] for step in steps[:5])
        medians["relay_work"] = medians["relay_deserialize"] + medians["relay_serialize"]
        medians["added_over_relay"] = medians["filter_work"] - medians["relay_work"]
        result[regime] = medians
    return result


def spin_overhead(repeat: int) -> dict[str, float]:
    """µs of one empty ``spin_once`` (wait-set rebuild and a zero wait) with each node alone."""
    from rclpy.executors import SingleThreadedExecutor

    from bench.nodes.relay_node import RelayNode
    from face_filter.nodes.filter_node import FilterNode

    with bench_session() as session, ros_context(session, prompt_heartbeats=False) as context:
        nodes = {
            "relay": RelayNode(context=context),
            "ukf_node": FilterNode("ukf", "ukf_node", context=context),
        }
        executors = {}
        for name, node in nodes.items():
            executors[name] = SingleThreadedExecutor(context=context)
            executors[name].add_node(node)
        best = dict.fromkeys(nodes, float("inf"))
        for _ in range(7):  # alternate, keep the best of each: the machine is shared
            for name, executor in executors.items():
                seconds = timeit.timeit(lambda: executor.spin_once(timeout_sec=0), number=repeat)
                best[name] = min(best[name], seconds / repeat * 1e6)
        for name, executor in executors.items():
            executor.shutdown()
            nodes[name].destroy_node()
    result = best
    return result


def run(quick: bool = False, hot: int | None = None, cold: int | None = None) -> dict[str, Any]:
    hot = hot or (300 if quick else 2000)
    cold = cold or (60 if quick else 300)
    result: dict[str, Any] = {
        "benchmark": "node_step_breakdown",
        "quick": quick,
        "machine": machine(),
        "unit": "us, median per message",
        "hot_messages": hot,
        "cold_messages": cold,
        "cold_gap_s": GAP_S,
    }
    for kind in ("ukf", "ekf"):
        result[kind] = breakdown(kind, hot, cold)
    result["empty_spin_once_us"] = spin_overhead(500 if quick else 2000)
    lines = [
        f"{'us':<24}"
        + "".join(f"{k + ' ' + r:>11}" for k in ("ukf", "ekf") for r in ("hot", "cold"))
    ]
    for step in result["ukf"]["hot"]:
        lines.append(
            f"{step:<24}"
            + "".join(
                f"{result[k][r][step]:>11.1f}" for k in ("ukf", "ekf") for r in ("hot", "cold")
            )
        )
    lines.append(
        "empty spin_once: "
        + ", ".join(f"{n} {v:.1f} us" for n, v in result["empty_spin_once_us"].items())
    )
    log("\n".join(lines))
    return result


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--hot", type=int, help="back-to-back messages (default 2000)")
    parser.add_argument("--cold", type=int, help="messages after a 1/30 s gap (default 300)")
    return parser


if __name__ == "__main__":
    main_for(run, build_parser)
