"""The landmark publisher node: plays one UPNA-layout sequence as PointCloud2 messages.

Frame k of loop i (i = 0 without ``loop``) is published on ``landmarks/ground_truth`` (the truth
x_k) and ``landmarks/measured`` (z_k = x_k + σ_m·ε_k with ε from
``standard_normal_noise(seed, user, video, realization=i, (T, 54, 3))``, exactly the offline
experiment's noise), both stamped ``frame_stamps_ns(...)[i·T + k]`` from the node clock at
playback start, in metres, frame ``frame_id``.

With ``publish_2d`` it also publishes ``landmarks/measured_2d``: the pinhole projections
π(x_k) of the true landmarks with the dataset's ``Camera_parameters.mat`` intrinsics plus pixel
noise, u = π(x_k) + σ_px·ε from ``data.noise.pixel_measurements(..., seed, user, video,
realization=i)`` — the 2D pose experiment's own stream — as FLOAT32 ``u``, ``v`` (px), same stamp
and frame.

Pacing: ``rate_scale`` k > 0 plays at k × real time by the clock; 0 publishes each frame as soon
as every subscriber has acknowledged the previous one (``Publisher.wait_for_all_acked``), so no
sample is overwritten in a KEEP_LAST writer history. Without ``loop`` the node exits by itself
(code 0) once the last frame is acknowledged. Playback starts once each topic has
``wait_for_subscribers`` matched subscribers (``landmarks/measured``:
max(``wait_for_subscribers``, ``wait_for_measured_subscribers``); ``landmarks/measured_2d``:
max(``wait_for_subscribers``, ``wait_for_measured_2d_subscribers``)). At rate_scale 0 with none
of these set, it waits for one subscriber of ``landmarks/measured`` (the acknowledgements that
pace it come from subscribers: without one every frame would go to nobody at once), for at most
``subscriber_timeout_s``, then exits with code 1 and one error line.
"""

from __future__ import annotations

import os
import sys
import tempfile
import threading
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from rclpy.duration import Duration
from sensor_msgs.msg import PointCloud2

from face_filter.core.pose.models import project
from face_filter.core.tracker import frame_stamps_ns
from face_filter.data.noise import gaussian_measurements, pixel_measurements
from face_filter.data.sequence import ground_truth_m, open_database
from face_filter.data.upna import DatasetError
from face_filter.io.pointcloud import landmarks_to_cloud, pixels_to_cloud
from face_filter.nodes.common import (
    ParamSpec,
    StartupError,
    landmark_qos,
    qos_specs,
    run_node,
)
from face_filter.nodes.lifecycle import ManagedNode

# Fast DDS answers wait_for_all_acked only after its next heartbeat, every 3 s by default; this
# profile makes the publisher's writers heartbeat every 1 ms while data is unacknowledged, so
# rate_scale 0 runs at about one frame per reader response delay (≈ 5 ms) instead of 3 s.
FASTDDS_PROFILE = """<?xml version="1.0" encoding="UTF-8" ?>
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_writer profile_name="face_filter_publisher" is_default_profile="true">
    <times><heartbeatPeriod><sec>0</sec><nanosec>1000000</nanosec></heartbeatPeriod></times>
  </data_writer>
</profiles>
"""
FASTDDS_RMWS = ("", "rmw_fastrtps_cpp", "rmw_fastrtps_dynamic_cpp")
FASTDDS_PROFILE_VARIABLES = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")
FRAME_ACK_TIMEOUT_S = 1.0
FINAL_ACK_TIMEOUT_S = 10.0
SUBSCRIBER_POLL_S = 0.01

PUBLISHER_SPECS = (
    ParamSpec(
        "dataset",
        "",
        "UPNA-layout root folder; empty = the embedded synthetic database",
        read_only=True,
    ),
    ParamSpec("user", 1, "User number (1-based)", low=1, high=99, read_only=True),
    ParamSpec("video", 1, "Video number (1-based)", low=1, high=99, read_only=True),
    ParamSpec(
        "face_model_path",
        "",
        "Path of a 54x3 face model file (mm) replacing the user's; empty = none",
        read_only=True,
    ),
    ParamSpec(
        "fps",
        30.0,
        "Frame rate of the sequence, Hz; stamps are start + k/fps",
        low=0.1,
        high=10000.0,
        read_only=True,
    ),
    ParamSpec(
        "rate_scale",
        1.0,
        "Playback speed: 1 = real time, k = k times faster, 0 = as fast as acknowledged "
        "delivery allows",
        low=0.0,
        high=1000.0,
        read_only=True,
    ),
    ParamSpec(
        "loop",
        False,
        "Replay forever (noise realization = loop index); otherwise exit after the last frame",
        read_only=True,
    ),
    ParamSpec(
        "noise_std",
        0.001,
        "sigma_m of the Gaussian noise added to landmarks/measured, m",
        low=0.0,
        high=1.0,
        read_only=True,
    ),
    ParamSpec(
        "seed",
        0,
        "Noise seed (same seed and sigma_m, same noise as the offline experiment)",
        low=0,
        high=2**31 - 1,
        read_only=True,
    ),
    ParamSpec(
        "wait_for_subscribers",
        0,
        "Start only once each topic has this many matched subscribers",
        low=0,
        high=1000,
        read_only=True,
    ),
    ParamSpec(
        "subscriber_timeout_s",
        30.0,
        "rate_scale 0 with no wait_for_* set: how long to wait for a first subscriber of "
        "landmarks/measured (frames are paced by its acknowledgements; without one they would "
        "all go to nobody) before exiting with an error, s; 0 = forever",
        low=0.0,
        high=1.0e6,
        read_only=True,
    ),
    ParamSpec(
        "wait_for_measured_subscribers",
        0,
        "Start only once landmarks/measured has at least this many matched subscribers",
        low=0,
        high=1000,
        read_only=True,
    ),
    ParamSpec(
        "publish_2d",
        False,
        "Also publish landmarks/measured_2d: pinhole projections (u, v, px) of the "
        "true landmarks with the dataset's Camera_parameters.mat, plus pixel noise",
        read_only=True,
    ),
    ParamSpec(
        "pixel_noise_std",
        1.0,
        "sigma_px of the Gaussian noise added to landmarks/measured_2d, px (same seed, same "
        "noise as the pose2d experiment)",
        low=0.0,
        high=100.0,
        read_only=True,
    ),
    ParamSpec(
        "wait_for_measured_2d_subscribers",
        0,
        "With publish_2d: start only once landmarks/measured_2d has at least this many "
        "matched subscribers",
        low=0,
        high=1000,
        read_only=True,
    ),
    ParamSpec(
        "frame_id", "camera_optical_frame", "header.frame_id of every topic", read_only=True
    ),
    *qos_specs("landmarks/ground_truth, landmarks/measured and landmarks/measured_2d"),
)


class PublisherNode(ManagedNode):
    """Plays a sequence on a worker thread; ``done`` resolves to the exit code (module
    docstring). Managed (:mod:`face_filter.nodes.lifecycle`): configure loads the sequence,
    activate creates the publishers and starts a playback from the first frame, deactivate stops
    it."""

    def __init__(self, node_name: str = "publisher_node", **node_kwargs) -> None:
        self._stop = threading.Event()
        self._worker: threading.Thread | None = None
        super().__init__(node_name, PUBLISHER_SPECS, **node_kwargs)

    def _configure(self) -> None:
        self.truth_m, self.truth_px = self._load_truth()

    def _activate(self) -> None:
        """The publishers, and a playback from the first frame on a worker thread."""
        qos = landmark_qos(self.params["qos_reliability"], self.params["qos_depth"])
        self.truth_pub = self.create_publisher(PointCloud2, "landmarks/ground_truth", qos)
        self.measured_pub = self.create_publisher(PointCloud2, "landmarks/measured", qos)
        self.measured_2d_pub = (
            self.create_publisher(PointCloud2, "landmarks/measured_2d", qos)
            if self.params["publish_2d"]
            else None
        )
        self.frames_published = 0
        self._stop = threading.Event()
        self._worker = threading.Thread(target=self._play, name="playback", daemon=True)
        self._worker.start()

    def _deactivate(self) -> None:
        """Stop the playback thread (before the base destroys the publishers)."""
        self._stop.set()
        if self._worker is not None:
            self._worker.join(timeout=FINAL_ACK_TIMEOUT_S)

    def _cleanup(self) -> None:
        self.truth_m = self.truth_px = None

    def _load_truth(self) -> tuple[np.ndarray, np.ndarray | None]:
        """Ground truth (T, 54, 3) m of the chosen sequence and, with ``publish_2d``, its
        projection (T, 54, 2) px by the dataset's camera; StartupError naming the bad parameter."""
        p = self.params
        try:
            db = open_database(p["dataset"], p["face_model_path"] or None)
            truth = ground_truth_m(db, p["user"], p["video"])
            camera = db.camera() if p["publish_2d"] else None
        except (DatasetError, OSError) as err:
            raise StartupError(
                f"cannot play dataset={p['dataset']!r} user={p['user']} "
                f"video={p['video']} face_model_path={p['face_model_path']!r}: {err}"
            ) from None
        self.get_logger().info(
            f"user {p['user']} video {p['video']}: {truth.shape[0]} frames from {db.root}"
        )
        if camera is None:
            return truth, None
        return truth, project(truth, camera.focal_length, camera.principal_point)

    # -- playback (worker thread) -----------------------------------------------------------------
    def _play(self) -> None:
        """Wait for subscribers, play (looping if asked), wait for the last acknowledgements."""
        try:
            if not self._wait_for_subscribers():
                return
            start_ns = self.get_clock().now().nanoseconds
            start_s = time.monotonic()
            self.get_logger().info(
                f"playing at rate_scale {self.params['rate_scale']:g}"
                f"{', looping' if self.params['loop'] else ''}"
            )
            loop_index = 0
            while self._play_once(loop_index, start_ns, start_s) and self.params["loop"]:
                loop_index += 1
            if not self._stop.is_set():
                self._wait_acked(FINAL_ACK_TIMEOUT_S)
                self.get_logger().info(f"published {self.frames_published} frames; done")
                self.done.set_result(0)
        except Exception as err:  # noqa: BLE001 — publish fails once the context is shut down
            if not self._stop.is_set() and self.context.ok():
                self.get_logger().error(f"playback failed: {err!r}")
                self.done.set_result(1)

    def _wait_for_subscribers(self) -> bool:
        """Block until both topics have enough matched subscribers; False if stopped first."""
        wanted_truth = self.params["wait_for_subscribers"]
        wanted = [
            (self.truth_pub, wanted_truth),
            (self.measured_pub, max(wanted_truth, self.params["wait_for_measured_subscribers"])),
        ]
        if self.measured_2d_pub is not None:
            wanted.append(
                (
                    self.measured_2d_pub,
                    max(wanted_truth, self.params["wait_for_measured_2d_subscribers"]),
                )
            )
        deadline_s = None
        if self.params["rate_scale"] == 0.0 and not any(count for _, count in wanted):
            wanted[1] = (self.measured_pub, 1)
            timeout_s = self.params["subscriber_timeout_s"]
            deadline_s = time.monotonic() + timeout_s if timeout_s else None
        if any(count for _, count in wanted):
            self.get_logger().info(
                "waiting for "
                + ", ".join(f"{count} subscriber(s) on {pub.topic_name}" for pub, count in wanted)
            )
        while any(pub.get_subscription_count() < count for pub, count in wanted):
            if deadline_s is not None and time.monotonic() > deadline_s:
                self.get_logger().error(
                    f"rate_scale 0 paces frames by acknowledgements, and nothing subscribed to "
                    f"{self.measured_pub.topic_name} within subscriber_timeout_s = "
                    f"{self.params['subscriber_timeout_s']} s: start the filter first, or set "
                    "wait_for_subscribers"
                )
                self.done.set_result(1)
                return False
            if self._stop.wait(SUBSCRIBER_POLL_S):
                return False
        return True

    def _play_once(self, loop_index: int, start_ns: int, start_s: float) -> bool:
        """Publish every frame of loop ``loop_index``; False if stopped on the way."""
        p = self.params
        n_frames = self.truth_m.shape[0]
        measured_m = gaussian_measurements(
            self.truth_m,
            p["noise_std"],
            p["seed"],
            p["user"],
            p["video"],
            [loop_index],
        )[0]
        measured_px = (
            None
            if self.truth_px is None
            else pixel_measurements(
                self.truth_px, p["pixel_noise_std"], p["seed"], p["user"], p["video"], [loop_index]
            )[0]
        )
        stamps_ns = frame_stamps_ns((loop_index + 1) * n_frames, p["fps"], start_ns)[
            loop_index * n_frames :
        ]
        for k, (truth, measured, stamp_ns) in enumerate(zip(self.truth_m, measured_m, stamps_ns)):
            if not self._pace(int(stamp_ns) - start_ns, start_s):
                return False
            self.truth_pub.publish(landmarks_to_cloud(truth, int(stamp_ns), p["frame_id"]))
            self.measured_pub.publish(landmarks_to_cloud(measured, int(stamp_ns), p["frame_id"]))
            if measured_px is not None:
                self.measured_2d_pub.publish(
                    pixels_to_cloud(measured_px[k], int(stamp_ns), p["frame_id"])
                )
            self.frames_published += 1
        return True

    def _pace(self, offset_ns: int, start_s: float) -> bool:
        """Hold the next frame: until its scaled play time, or (rate_scale 0) until the previous
        one is acknowledged. False if stopped meanwhile."""
        rate_scale = self.params["rate_scale"]
        if rate_scale == 0.0:
            if self.frames_published and not self._wait_acked(FRAME_ACK_TIMEOUT_S):
                self.get_logger().warning(
                    f"a subscriber did not acknowledge within {FRAME_ACK_TIMEOUT_S} s; going on",
                    throttle_duration_sec=5.0,
                )
            return not self._stop.is_set()
        delay_s = start_s + offset_ns * 1e-9 / rate_scale - time.monotonic()
        return not self._stop.wait(max(delay_s, 0.0))

    def _wait_acked(self, timeout_s: float) -> bool:
        """True once every subscriber acknowledged everything published on every topic."""
        timeout = Duration(nanoseconds=int(timeout_s * 1e9))
        publishers = [self.truth_pub, self.measured_pub] + (
            [self.measured_2d_pub] if self.measured_2d_pub else []
        )
        acked = [pub.wait_for_all_acked(timeout) for pub in publishers]
        return all(acked)


def use_prompt_fastdds_acknowledgements() -> None:
    """Point Fast DDS at :data:`FASTDDS_PROFILE` unless the user set a profile or another rmw.

    Must run before ``rclpy.init``; other rmw implementations acknowledge promptly on their own.
    """
    if os.environ.get("RMW_IMPLEMENTATION", "") not in FASTDDS_RMWS:
        return
    if any(os.environ.get(name) for name in FASTDDS_PROFILE_VARIABLES):
        return
    folder = Path(tempfile.gettempdir()) / f"face_filter-{os.getuid()}"
    folder.mkdir(exist_ok=True)
    path = folder / "fastdds_publisher.xml"
    if not path.is_file() or path.read_text() != FASTDDS_PROFILE:
        temp = path.with_suffix(f".{os.getpid()}.tmp")
        temp.write_text(FASTDDS_PROFILE)
        temp.replace(path)
    os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(path)


def main(args: Sequence[str] | None = None) -> None:
    """``publisher_node``."""
    use_prompt_fastdds_acknowledgements()
    sys.exit(run_node(PublisherNode, args))
