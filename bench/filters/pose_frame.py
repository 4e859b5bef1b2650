"""The head-pose node's work on one camera frame of F faces without rclpy, compiled against numpy
pose filters, interleaved in one process (issue 25).

    .venv/bin/python -m bench.filters.pose_frame [--faces 8 64] [--landmarks 70 478] [--rounds R]

Per frame: each face's serialized cloud (``bench/nodes/many_faces.py``'s ellipsoid model and
motion) is parsed (``parse_pointcloud2``), decoded (``HeadPoseStep.measure``) and the frame goes
through ``pipeline.head_pose.process_frame`` with the node's wants in the bench
(``landmarks/filtered`` only): one batched filter step, the landmarks' CDR. Reported: µs per
message (median over ``frames`` frames, median [min–max] over the rounds) and the share of one
core that F faces at 30 Hz take (µs per message × F × 30). What it leaves out is rclpy's take
and publish of each message and the executor's rounds (bench/analysis.md › Filter node: where a
message's time goes).
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from bench.common import set_stamp  # noqa: E402
from bench.nodes.many_faces import RATE_HZ, ellipsoid_model_mm, face_frames  # noqa: E402
from face_filter.io.pointcloud_cdr import parse_pointcloud2  # noqa: E402
from face_filter.pipeline.head_pose import (  # noqa: E402
    LANDMARKS_TOPIC,
    HeadPoseStep,
    head_pose_settings,
    load_face_model,
    process_frame,
)

WANTED = frozenset({LANDMARKS_TOPIC})


def frame_runner(faces: int, n: int, implementation: str, work: str):
    """A function running frame k of ``faces`` faces through fresh steps."""
    model_mm = ellipsoid_model_mm(n)
    path = Path(work) / f"ellipsoid_{n}.txt"
    np.savetxt(path, model_mm, fmt="%.6f", delimiter="\t")
    os.environ["FACE_FILTER_POSE_KERNEL"] = implementation
    settings = head_pose_settings({"n_landmarks": n, "face_model.path": str(path)})
    face_model = load_face_model(settings)
    steps = [HeadPoseStep(settings, face_model, None, f"face_f{i}") for i in range(faces)]
    os.environ.pop("FACE_FILTER_POSE_KERNEL")
    clouds = [face_frames(model_mm, i % 64, seed=i) for i in range(faces)]

    def frame(k: int) -> None:
        items = []
        for step, cloud in zip(steps, clouds):
            data = cloud[k % len(cloud)]
            set_stamp(data, 1_000_000_000 + k * 33_333_333)
            items.append((step, step.measure(parse_pointcloud2(bytes(data)))))
        process_frame(items, [WANTED] * faces)

    return frame


def run(faces, landmarks, rounds: int, frames: int) -> dict:
    result = {"benchmark": "pose_frame", "load_avg_1_5_15": list(os.getloadavg()), "cases": {}}
    with tempfile.TemporaryDirectory() as work:
        for n in landmarks:
            for f in faces:
                runners = {impl: frame_runner(f, n, impl, work) for impl in ("numba", "numpy")}
                for runner in runners.values():
                    runner(0), runner(1)  # start, first step
                per = {impl: [] for impl in runners}
                k = 2
                for r in range(rounds):
                    for impl in list(runners)[r % 2 :] + list(runners)[: r % 2]:
                        times = []
                        for _ in range(frames):
                            t0 = time.perf_counter()
                            runners[impl](k)
                            times.append(time.perf_counter() - t0)
                            k += 1
                        per[impl].append(float(np.median(times)) / f * 1e6)
                for impl, values in per.items():
                    us = float(np.median(values))
                    result["cases"][f"{f}x{n} {impl}"] = {
                        "us_per_msg": us,
                        "min": min(values),
                        "max": max(values),
                        "core_share_at_30hz": us * 1e-6 * f * RATE_HZ,
                    }
    result["load_avg_1_5_15_end"] = list(os.getloadavg())
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--faces", type=int, nargs="+", default=[8, 64])
    parser.add_argument("--landmarks", type=int, nargs="+", default=[70, 478])
    parser.add_argument("--rounds", type=int, default=4)
    parser.add_argument("--frames", type=int, default=30)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    result = run(args.faces, args.landmarks, args.rounds, args.frames)
    for name, c in result["cases"].items():
        print(
            f"{name:14s} {c['us_per_msg']:7.1f} us/msg [{c['min']:.1f}-{c['max']:.1f}], "
            f"{100 * c['core_share_at_30hz']:.1f} % of a core at 30 Hz"
        )
    print(f"load {result['load_avg_1_5_15']} -> {result['load_avg_1_5_15_end']}")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
