"""head_pose_node's start-up to its first output, numpy against compiled pose filters, warm and
cold numba cache, interleaved (issue 25).

    .venv/bin/python -m bench.filters.pose_startup [--rounds R] [--filter ekf|ukf]

Each round starts ``head_pose_node`` (rigid_head_3d, the synthetic database's 54-point model) four
ways, in a rotated order: ``numpy`` (``FACE_FILTER_POSE_KERNEL=numpy``), ``aot`` (the
ahead-of-time build, ``make venv``; skipped when there is none), ``warm`` (numba's JIT,
``FACE_FILTER_POSE_KERNEL=jit``, the kernels loaded from a cache an untimed first start filled:
NUMBA_CACHE_DIR in this run's work folder) and ``cold`` (the JIT with an empty cache: every
kernel it runs is compiled). A probe
publishes a 54-point cloud every 20 ms from before the start; the figures are the wall time from
the process's spawn to the first ``landmarks/filtered`` that answers it (the filter's start:
Kabsch, and the landmark estimates' kernel) and to the second (the first predict + update, whose
kernels a cold JIT compiles then) (the probe's discovery is
in all alike). Target: warm ≤ 2 s (the default, aot when built, else the warm JIT); the cold
figure is reported.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from bench.common import (  # noqa: E402
    bench_session,
    landmark_frames,
    log,
    machine,
    main_for,
    ros_context,
    set_stamp,
)

WARM_LIMIT_S = 2.0
PERIOD_S = 0.02
TIMEOUT_S = 300.0
VARIANTS = ("numpy", "aot", "warm", "cold")


def first_output_s(
    session: Any, context: Any, env: dict, kind: str, frames: list
) -> tuple[float, float]:
    """Spawn head_pose_node with ``env`` and time its first and second answers."""
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from sensor_msgs.msg import PointCloud2

    from face_filter.nodes.common import landmark_qos

    node = Node("pose_startup_probe", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    qos = landmark_qos("reliable", 10)
    publisher = node.create_publisher(PointCloud2, "/hp/landmarks/measured", qos)
    answers: list[float] = []
    node.create_subscription(
        PointCloud2,
        "/hp/landmarks/filtered",
        lambda _: answers.append(time.perf_counter()),
        qos,
        raw=True,
    )
    start = time.perf_counter()
    process = session.start(
        "head_pose",
        ["@head_pose_node"],
        ["-r", "__ns:=/hp", "-p", f"filter_type:={kind}"],
        env={**session.env, **env},
    )
    try:
        k = 0
        while len(answers) < 2:
            session.check_alive()
            if time.perf_counter() - start > TIMEOUT_S:
                raise RuntimeError(f"no answer within {TIMEOUT_S} s")
            data = frames[k % len(frames)]
            set_stamp(data, time.time_ns())
            publisher.publish(bytes(data))
            k += 1
            end = time.perf_counter() + PERIOD_S
            while time.perf_counter() < end and len(answers) < 2:
                executor.spin_once(timeout_sec=0.005)
        return answers[0] - start, answers[1] - start
    finally:
        process.stop()
        session.processes.remove(process)
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()


def run(rounds: int = 3, filter: str = "ekf", keep: bool = False) -> dict[str, Any]:
    frames = landmark_frames(50)
    result: dict[str, Any] = {"benchmark": "pose_startup", "filter": filter, "rounds": rounds}
    result["machine"] = machine()
    from face_filter.core.pose import kernel_aot as pose_kernel_aot

    variants = [v for v in VARIANTS if v != "aot" or pose_kernel_aot.load() is not None]
    times: dict[str, list[float]] = {v: [] for v in variants}
    updated: dict[str, list[float]] = {v: [] for v in variants}
    with tempfile.TemporaryDirectory(prefix="pose_startup_") as work:
        warm_dir = Path(work) / "warm"
        with bench_session(keep) as session, ros_context(session) as context:
            env_of = {
                "numpy": lambda: {"FACE_FILTER_POSE_KERNEL": "numpy"},
                "aot": lambda: {"FACE_FILTER_POSE_KERNEL": "numba"},
                "warm": lambda: {
                    "FACE_FILTER_POSE_KERNEL": "jit",
                    "NUMBA_CACHE_DIR": str(warm_dir),
                },
                "cold": lambda: {
                    "FACE_FILTER_POSE_KERNEL": "jit",
                    "NUMBA_CACHE_DIR": tempfile.mkdtemp(dir=work),
                },
            }
            fill_s = first_output_s(session, context, env_of["warm"](), filter, frames)[1]
            log(f"filling the warm cache: {fill_s:.1f} s")
            for r in range(rounds):
                order = variants[r % len(variants) :] + variants[: r % len(variants)]
                for variant in order:
                    t, t2 = first_output_s(session, context, env_of[variant](), filter, frames)
                    times[variant].append(t)
                    updated[variant].append(t2)
                    load = os.getloadavg()[0]
                    log(f"round {r}: {variant} {t:.2f} s, updated {t2:.2f} s (load {load:.1f})")
    result["first_output_s"] = {
        v: {"median": float(np.median(t)), "min": min(t), "max": max(t)} for v, t in times.items()
    }
    result["first_updated_output_s"] = {
        v: {"median": float(np.median(t)), "min": min(t), "max": max(t)}
        for v, t in updated.items()
    }
    default = "aot" if "aot" in times else "warm"
    warm = max(
        result["first_output_s"][default]["median"],
        result["first_updated_output_s"][default]["median"],
    )
    result["target"] = {
        "what": f"start-up to first output, {default}",
        "value_s": warm,
        "limit_s": WARM_LIMIT_S,
        "met": warm <= WARM_LIMIT_S,
    }
    result["load_avg_end"] = list(os.getloadavg())
    return result


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--filter", default="ekf", choices=["ekf", "ukf"])
    parser.add_argument("--keep", action="store_true", help="keep the node logs")
    return parser


if __name__ == "__main__":
    main_for(run, build_parser)
