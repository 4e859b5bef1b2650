"""Peak RSS of ``face-filter analyze`` on a generated bag of at least ``--size-mb`` (default 200).

Writes ground truth, measured and filtered (x, y, z + variances) landmark clouds at 30 fps into a
rosbag2 folder with ``Rosbag2Writer`` (chunks of 1 MiB, as the evaluator records), then runs
``face-filter analyze`` on it as a child process and reads the child's peak RSS from
``os.wait4`` (``ru_maxrss``, KiB on Linux). The same run on a 300-frame bag gives the baseline
(interpreter, rclpy, numpy, matplotlib), so the difference is what streaming the bag costs.

    .venv/bin/python -m bench.tools.analyze_memory [--size-mb 200] [--work DIR] [--keep]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from rclpy.serialization import serialize_message

from face_filter.io.bag import Rosbag2Writer
from face_filter.io.pointcloud import landmarks_to_cloud

N = 54
FRAME_NS = 33_333_333
T0_NS = 1_700_000_000_000_000_000
CLOUD = "sensor_msgs/msg/PointCloud2"
TOPICS = ("/landmarks/ground_truth", "/landmarks/measured", "/landmarks/filtered")
BYTES_PER_MIB = 1024 * 1024
BASELINE_FRAMES = 300


def write_bag(
    folder: Path, min_size_mib: float | None, frames: int | None = None
) -> tuple[int, int]:
    """A bag of ``frames`` frames, or of frames until the file reaches ``min_size_mib``.
    Returns (frames, messages)."""
    rng = np.random.default_rng(0)
    base = rng.normal(0.0, 0.05, (N, 3)) + [0.0, 0.0, 0.6]
    variances = {name: np.full(N, 1e-7) for name in ("var_x", "var_y", "var_z")}
    written = 0
    with Rosbag2Writer(folder, flush_period_s=3600.0) as writer:
        for topic in TOPICS:
            writer.add_topic(topic, CLOUD)
        k = 0
        while (frames is None or k < frames) and (
            min_size_mib is None
            or k % 1000
            or writer.mcap_path.stat().st_size < min_size_mib * BYTES_PER_MIB
        ):
            stamp_ns = T0_NS + k * FRAME_NS
            truth = base + 0.01 * np.sin(k / 50.0)
            noise = rng.normal(0.0, 0.001, (2, N, 3))
            clouds = (
                landmarks_to_cloud(truth, stamp_ns, "cam"),
                landmarks_to_cloud(truth + noise[0], stamp_ns, "cam"),
                landmarks_to_cloud(truth + 0.3 * noise[1], stamp_ns, "cam", variances),
            )
            for offset, (topic, cloud) in enumerate(zip(TOPICS, clouds)):
                writer.write(topic, serialize_message(cloud), stamp_ns + 1000 * (offset + 1))
                written += 1
            k += 1
    return k, written


def peak_rss_of_analyze(bag: Path, out: Path) -> tuple[float, float]:
    """(peak RSS in MiB, wall time in s) of ``face-filter analyze BAG --out OUT`` as a child."""
    command = [
        str(Path(sys.prefix) / "bin" / "face-filter"),
        "analyze",
        str(bag),
        "--out",
        str(out),
    ]
    start_s = time.perf_counter()
    child = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    _, status, usage = os.wait4(child.pid, 0)
    wall_s = time.perf_counter() - start_s
    child.returncode = os.waitstatus_to_exitcode(status)
    if child.returncode != 0:
        raise SystemExit(f"face-filter analyze exited with {child.returncode}")
    return usage.ru_maxrss / 1024.0, wall_s


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--size-mb", type=float, default=200.0, help="minimum bag size, MiB")
    parser.add_argument("--work", type=Path, help="work folder (default: a temporary one)")
    parser.add_argument("--keep", action="store_true", help="keep the generated bags")
    args = parser.parse_args()
    work = args.work or Path(tempfile.mkdtemp(prefix="analyze_memory_"))
    work.mkdir(parents=True, exist_ok=True)
    try:
        start_s = time.perf_counter()
        frames, messages = write_bag(work / "big", args.size_mb)
        generate_s = time.perf_counter() - start_s
        write_bag(work / "small", None, BASELINE_FRAMES)
        size_mib = (work / "big" / "big_0.mcap").stat().st_size / BYTES_PER_MIB
        baseline_mib, baseline_s = peak_rss_of_analyze(work / "small", work / "out_small")
        peak_mib, wall_s = peak_rss_of_analyze(work / "big", work / "out_big")
        report = {
            "bag_mib": round(size_mib, 1),
            "frames": frames,
            "messages": messages,
            "generate_s": round(generate_s, 1),
            "analyze_wall_s": round(wall_s, 1),
            "analyze_msgs_per_s": round(messages / wall_s),
            "peak_rss_mib": round(peak_mib, 1),
            "baseline_frames": BASELINE_FRAMES,
            "baseline_peak_rss_mib": round(baseline_mib, 1),
            "baseline_wall_s": round(baseline_s, 1),
        }
        print(json.dumps(report, indent=2))
    finally:
        if not args.keep:
            shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
