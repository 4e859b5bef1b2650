"""The real-face noise of MediaPipe's 2D landmarks and the head-pose filter's consistency on it.

    .venv/bin/python -m bench.real_video.real_face_pose_noise BAG... [--out out/pose_noise.json]
        [--pixel-noise 1,4,8] [--acceleration 0.3] [--angular-acceleration 1.0]

Each BAG is a ``face-filter detect`` bag (upna54). For its face with the most detections it
reports:

- ``white_px``: the robust white-noise estimate of the 2D landmarks, px: with
  Δ²u_t = u_{t+1} − 2u_t + u_{t−1} over three consecutive detected frames, white noise of σ gives
  var(Δ²u) = 6σ², so σ̂ = 1.4826 · MAD(Δ²u) / √6 per coordinate, median over the 108 coordinates
  (head motion adds to Δ²u: an upper bound on the frame-to-frame noise);
- ``fit_rms_px``: the RMS residual of the filter's measurement prediction after its update
  (rigid face model, bag's intrinsics): what the rigid mean face cannot explain (shape and
  expression), the part of R that white noise misses;
- per ``pose.pixel_noise_std`` σ_px: head_pose's mean NIS per degree of freedom, ν̄/dof =
  mean over updated frames of yᵀS⁻¹y / (2 · visible points), the value that should be ≈ 1 for a
  consistent filter, with its 10th and 90th percentiles over frames.

The filter is head_pose_node's step (``HeadPoseStep``, EKF, ``rigid_head_2d``, the default face
model) with the bag's CameraInfo as the camera, so the numbers are what the node would give on the
same stream.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import CameraInfo

from bench.real_video.white_noise import white_noise_px
from face_filter.io.bag import bag_topics, iter_bag_messages
from face_filter.io.pointcloud import PIXEL_FIELDS, cloud_to_points
from face_filter.io.pointcloud_cdr import parse_pointcloud2
from face_filter.pipeline.head_pose import (
    HeadPoseStep,
    head_pose_settings,
)
from face_filter.pipeline.hri import camera_from_info


def main_face(bag: Path) -> str:
    """The measured_2d topic of the face with the most detected frames."""
    best, best_count = "", -1
    for topic in bag_topics(bag):
        if not topic.endswith("/landmarks/measured_2d"):
            continue
        count = sum(
            bool(np.isfinite(cloud_to_points(parse_pointcloud2(m.data), PIXEL_FIELDS)).any())
            for m in iter_bag_messages(bag, [topic])
        )
        if count > best_count:
            best, best_count = topic, count
    return best


def run_filter(bag: Path, topic: str, values: dict) -> dict:
    """ν̄/dof per updated frame and the post-update residual RMS of the node's step on one face."""
    info = next(iter_bag_messages(bag, ["/camera/camera_info"]))
    camera = camera_from_info(deserialize_message(info.data, CameraInfo))
    settings = head_pose_settings({"model": "rigid_head_2d", **values})
    step = HeadPoseStep.build(settings, camera)
    nis_dof, residual = [], []
    for message in iter_bag_messages(bag, [topic]):
        cloud = parse_pointcloud2(message.data)
        z = cloud_to_points(cloud, PIXEL_FIELDS)
        output = step.process(cloud)
        outcome = output.outcome
        visible = np.isfinite(z).all(axis=1)
        if outcome is None or outcome.nis is None or not visible.any():
            continue
        nis = np.asarray(outcome.nis, dtype=float).ravel()
        if not np.isfinite(nis).all():
            continue
        nis_dof.append(float(nis.sum()) / (2 * visible.sum()))
        pose_filter = step.tracker.filter
        predicted = camera_project(pose_filter.positions, camera)
        residual.append(float(np.sqrt(np.mean((predicted[visible] - z[visible]) ** 2))))
    nis_dof = np.asarray(nis_dof)
    return {
        "frames": int(nis_dof.size),
        "mean_nis_per_dof": float(nis_dof.mean()),
        "nis_per_dof_p10_p90": [float(v) for v in np.percentile(nis_dof, [10, 90])],
        "fit_rms_px": float(np.median(residual)),
    }


def camera_project(points_m: np.ndarray, camera) -> np.ndarray:
    """Pinhole projection (N, 3) m → (N, 2) px."""
    points_m = np.asarray(points_m, dtype=float).reshape(-1, 3)
    f, c = np.asarray(camera.focal_length), np.asarray(camera.principal_point)
    return points_m[:, :2] / points_m[:, 2:3] * f + c


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("bags", nargs="+", type=Path)
    p.add_argument("--out", type=Path, default=Path("out/pose_noise.json"))
    p.add_argument("--pixel-noise", default="1,2,4,6,8")
    p.add_argument("--acceleration", type=float, default=0.3)
    p.add_argument("--angular-acceleration", type=float, default=1.0)
    args = p.parse_args(argv)
    results = {}
    for bag in args.bags:
        topic = main_face(bag)
        pixels = np.array(
            [
                cloud_to_points(parse_pointcloud2(m.data), PIXEL_FIELDS)
                for m in iter_bag_messages(bag, [topic])
            ]
        )
        entry = {"topic": topic, "white_px": white_noise_px(pixels), "runs": {}}
        for sigma in (float(s) for s in args.pixel_noise.split(",")):
            values = {
                "pose.pixel_noise_std": sigma,
                "pose.acceleration_noise_std": args.acceleration,
                "pose.angular_acceleration_noise_std": args.angular_acceleration,
            }
            entry["runs"][str(sigma)] = run_filter(bag, topic, values)
            run = entry["runs"][str(sigma)]
            print(
                f"{bag.name}: sigma_px {sigma:g}: nis/dof {run['mean_nis_per_dof']:.3f} "
                + "(p10-p90 {:.2f}-{:.2f}), ".format(*run["nis_per_dof_p10_p90"])
                + f"fit rms {run['fit_rms_px']:.2f} px, {run['frames']} frames",
                flush=True,
            )
        print(f"{bag.name}: {topic}: white noise {entry['white_px']:.3f} px", flush=True)
        results[bag.name] = entry
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
