"""A video played as a camera through landmark_detector_node → head_pose_node → /tf, as the
README's "From a camera to /tf" section starts them (nothing about the camera but its topic).

    .venv/bin/python -m bench.real_video.camera_to_tf VIDEO [--fps 30,60]
        [--reliability reliable,best_effort] [--fov 50] [--max-frames N]
        [--fastdds-profile XML] [--out FILE]

For each (fps, reliability) it starts both nodes in a domain of their own, plays the video with
:class:`face_filter.tools.camera_player.CameraPlayer` (true intrinsics: f from ``--fov``, the
principal point at the centre), then stops the detector with SIGINT, and reports:

- ``posed``: the fraction of the video's frames whose stamp came back on /tf (face_f00000);
- ``latency_frames_p50`` / ``_p95``: /tf arrival − image publication, × fps;
- ``error_mm_max`` / ``error_deg_max`` (and p95): the /tf pose against the chain's own landmarks
  posed offline with the true intrinsics given explicitly (``reference_poses``);
- the detector's last /diagnostics (``dropped_images``, rates, face-mesh time);
- ``clean_stop``: the detector's stderr after Ctrl-C has no "not published" line, and how many
  WARN lines it printed (MediaPipe's chatter is DEBUG).

head_pose_node runs with the real-face values (``PROFILES['real_faces']['head_pose']``). Timings
are wall clock on whatever else loads the machine: say so beside them.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import tempfile
from pathlib import Path

import numpy as np
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor

from face_filter.detector.command import default_detector_python
from face_filter.pipeline.profiles import profile_values
from face_filter.tools import processes
from face_filter.tools.camera_player import (
    CameraPlayer,
    pose_errors,
    read_video,
    reference_poses,
)


def head_pose_values() -> dict:
    return {"model": "rigid_head_2d", **profile_values("real_faces", "head_pose")}


def cloud_latency_frames(result) -> np.ndarray:
    """(measured_2d arrival − image publication) × fps: the detector's share of the latency."""
    from face_filter.io.pointcloud_cdr import parse_pointcloud2

    latency = []
    for data, arrival in zip(result.clouds, result.cloud_arrival_ns, strict=True):
        header = parse_pointcloud2(data).header
        stamp = header.stamp.sec * 1_000_000_000 + header.stamp.nanosec
        if stamp in result.published_ns:
            latency.append((arrival - result.published_ns[stamp]) * result.fps / 1e9)
    return np.array(latency)


def live_nis_per_dof(result) -> float:
    """Mean of head_pose_node's windowed ``mean_nis`` (yᵀS⁻¹y per update) / (2 · 54)."""
    values = [float(d["mean_nis"]) for d in result.pose_diagnostics if d.get("mean_nis") != "nan"]
    return float(np.mean(values)) / (2 * 54) if values else float("nan")


def run_one(frames, fps: float, k, reliability: str, env: dict, log_dir: Path) -> dict:
    """One play of the module docstring; its numbers."""
    detector_args = processes.ros_arguments(
        {"source": "topic", "detector_python": str(default_detector_python())}
    )
    pose_args = processes.ros_arguments({"face_id_source": "namespace", **head_pose_values()})
    context = Context()
    rclpy.init(context=context, domain_id=int(env["ROS_DOMAIN_ID"]))
    with processes.ProcessGroup(env, log_dir) as group:
        detector = group.start("landmark_detector_node", detector_args)
        group.start("head_pose_node", pose_args)
        player = CameraPlayer(frames, fps, k, reliability, context=context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(player)
        try:
            result = player.play(executor, tail_s=3.0)
            tracked_publishers = player.count_publishers("/humans/faces/tracked")
        finally:
            executor.shutdown()
            player.destroy_node()
            context.try_shutdown()
        detector.send_signal(signal.SIGINT)
        detector.wait(30)
        stderr = detector.stderr()
    counted = {s: result.posed[s] for s in result.published_ns if s in result.posed}
    reference = reference_poses(result.clouds, k, head_pose_values())
    position_mm, angle_deg = pose_errors(counted, reference)
    latency = result.latency_frames()
    cloud_latency = cloud_latency_frames(result)
    health = result.diagnostics[-1] if result.diagnostics else {}
    return {
        "fps": fps,
        "reliability": reliability,
        "frames": len(result.published_ns),
        "posed": result.posed_fraction,
        "latency_frames_p50": float(np.median(latency)),
        "latency_frames_p95": float(np.percentile(latency, 95)),
        "latency_ms_p50": float(np.median(latency) * 1e3 / fps),
        "landmarks_latency_frames_p50": float(np.median(cloud_latency)),
        "landmarks_latency_frames_p95": float(np.percentile(cloud_latency, 95)),
        "error_mm_max": float(position_mm.max()),
        "error_mm_p95": float(np.percentile(position_mm, 95)),
        "error_deg_max": float(angle_deg.max()),
        "error_deg_p95": float(np.percentile(angle_deg, 95)),
        "depth_m_median": float(np.median([p.translation[2] for p in counted.values()])),
        "tracked_publishers": tracked_publishers,
        "detector_images": int(health.get("images", 0)),
        "images_published": result.warmup_frames + len(result.published_ns),
        "detector_frames": int(health.get("frames", 0)),
        "clouds": len(result.clouds),
        "tf_answers": len(result.posed),
        "detector_diagnostics": health,
        # head_pose's mean NIS over its /diagnostics windows, per degree of freedom (2 x 54 px)
        "live_nis_per_dof": live_nis_per_dof(result),
        "detection_ms_windows": [d["detection_ms_mean"] for d in result.diagnostics],
        "output_rate_windows": [d["output_rate_hz"] for d in result.diagnostics],
        "dropped_images_max": max(int(d["dropped_images"]) for d in result.diagnostics),
        "clean_stop": "not published" not in stderr,
        "detector_warn_lines": sum("[WARN]" in line for line in stderr.splitlines()),
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("video", type=Path)
    p.add_argument("--fps", default="30,60")
    p.add_argument("--reliability", default="reliable,best_effort")
    p.add_argument("--fov", type=float, default=50.0, help="the camera's horizontal FOV, deg")
    p.add_argument("--max-frames", type=int, default=None)
    p.add_argument(
        "--fastdds-profile",
        type=Path,
        help="FASTRTPS_DEFAULT_PROFILES_FILE of every participant (config/fastdds_large_images.xml"
        "); none = Fast DDS's defaults (512 kB shared-memory segments)",
    )
    p.add_argument("--out", type=Path, default=Path("out/camera_to_tf.json"))
    args = p.parse_args(argv)
    frames, _ = read_video(args.video, args.max_frames)
    height, width = frames[0].shape[:2]
    f = (width / 2) / math.tan(math.radians(args.fov) / 2)
    k = (f, f, (width - 1) / 2, (height - 1) / 2)
    runs = []
    with tempfile.TemporaryDirectory(prefix="camera_to_tf_") as tmp:
        for fps in (float(v) for v in args.fps.split(",")):
            for reliability in args.reliability.split(","):
                with processes.reserved_domain_id() as domain:
                    env = processes.isolated_environment(domain, Path(tmp) / "ros_logs")
                    if args.fastdds_profile:
                        profile = str(args.fastdds_profile.resolve())
                        env["FASTRTPS_DEFAULT_PROFILES_FILE"] = profile
                    saved = dict(os.environ)
                    os.environ.clear()
                    os.environ.update(env)  # this process's participant: the same transport
                    try:
                        run = run_one(frames, fps, k, reliability, env, Path(tmp) / "logs")
                    finally:
                        os.environ.clear()
                        os.environ.update(saved)
                run.update(video=args.video.name, size=f"{width}x{height}", fov_deg=args.fov)
                run["load_average_1min"] = os.getloadavg()[0]  # the machine is shared
                run["fastdds_profile"] = args.fastdds_profile.name if args.fastdds_profile else ""
                runs.append(run)
                print(
                    json.dumps({k: v for k, v in run.items() if k != "detector_diagnostics"}),
                    flush=True,
                )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(runs, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
