"""The files of ``OUT/<input stem>/`` besides the overlay: labels.csv, README.txt, summary.json and
the bag (``bag/``, rosbag2 MCAP).

labels.csv has one row per frame and face with a label (a face from its first to its last
detection), in frame order then face id::

    frame, stamp_s, face_id, detected, x_m, y_m, z_m, qx, qy, qz, qw,
    yaw_deg, yaw_sigma_deg, pitch_deg, pitch_sigma_deg, roll_deg, roll_sigma_deg,
    l0_x_m, l0_y_m, l0_z_m, l0_u_px, l0_v_px, l1_x_m, …

(position and quaternion of the head frame in the camera optical frame, ROS order; the angles are
UPNA's (``core.geometry.rigid_head.rotation_to_upna_angles``, R = Rz(roll)·Ry(yaw)·Rx(pitch)) with
1-σ from
the pose covariance; every smoothed landmark in metres and its pinhole projection in pixels).
The bag holds every message of the input bag unchanged, plus per face
``<ns>/<id>/landmarks/smoothed`` (PointCloud2 x, y, z, var_x, var_y, var_z: the estimate layout
of the landmark filter nodes, ``pipeline.landmarks.estimate_cdr_of``) and
``<ns>/<id>/head_pose/smoothed`` (geometry_msgs/PoseWithCovarianceStamped, the covariance on
(δT, δθ) as head_pose_node publishes it) at the frames with a label, stamped like the input.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from face_filter.io.bag import Rosbag2Writer, bag_topic_info, iter_bag_messages, offered_qos_yaml
from face_filter.outputs import write_json
from face_filter.tools.annotate_input import CLOUD_TYPE, Recording, project

POSE_TYPE = "geometry_msgs/msg/PoseWithCovarianceStamped"
SMOOTHED = "landmarks/smoothed"
HEAD_POSE = "head_pose/smoothed"
_HEAD = ["frame", "stamp_s", "face_id", "detected", "x_m", "y_m", "z_m", "qx", "qy", "qz", "qw"]
_ANGLES = ["yaw_deg", "yaw_sigma_deg", "pitch_deg", "pitch_sigma_deg", "roll_deg"]
_ANGLES += ["roll_sigma_deg"]


def label_columns(n_landmarks: int) -> list[str]:
    """The header of labels.csv (module docstring)."""
    per = ("x_m", "y_m", "z_m", "u_px", "v_px")
    return _HEAD + _ANGLES + [f"l{i}_{c}" for i in range(n_landmarks) for c in per]


def _format(value) -> str:
    if isinstance(value, str):
        return value
    return "" if not np.isfinite(value) else f"{value:.9g}"


def write_labels(path: Path, recording: Recording, estimates: dict) -> int:
    """Write labels.csv; returns the number of rows."""
    n = next(iter(estimates.values())).landmarks_m.shape[1] if estimates else 0
    lines = [",".join(label_columns(n))]
    stamps_s = recording.stamps_ns / 1e9
    for frame in range(recording.n_frames):
        for face_id, est in estimates.items():
            if not est.labelled[frame]:
                continue
            w, x, y, z = est.pose.quat[frame]
            roll, yaw, pitch = est.angles_deg[frame]
            s_roll, s_yaw, s_pitch = est.angle_sigma_deg[frame]
            points = est.landmarks_m[frame]
            pixels = project(points, recording.intrinsics)
            values = [frame, stamps_s[frame], face_id]
            values += [int(recording.faces[face_id].detected[frame])]
            values += [*est.pose.position_m[frame], x, y, z, w]
            values += [yaw, s_yaw, pitch, s_pitch, roll, s_roll]
            values += np.concatenate([points, pixels], axis=-1).ravel().tolist()
            lines.append(",".join(v if isinstance(v, str) else _format(float(v)) for v in values))
    path.write_text("\n".join(lines) + "\n")
    return len(lines) - 1


README = """\
face-filter annotate: labels of {source}

Files
- labels.csv: one row per frame and face with a label (a face id from its first to its last
  detection; detected = 1 where the face mesh saw it in that frame, 0 where the smoother filled
  a gap). Empty cells: no value (e.g. the head pose of a face the pose filter could not follow).
- overlay.mp4: every input frame ({frames} frames) with the raw landmarks (red rings), the smoothed
  landmarks (green dots), the head axes (x red, y green, z blue, 5 cm) and the face id.
- bag/: rosbag2 MCAP: the input's messages, and per face {ns}/<id>/{smoothed} (PointCloud2 x, y,
  z m with var_x, var_y, var_z m^2) and {ns}/<id>/{head_pose} (PoseWithCovarianceStamped).
- summary.json: per face its frames, and jitter and lag of the smoothed landmarks against raw.

Units and frames
- frame: 0-based index of the input frame; stamp_s: its stamp, s (the video's presentation time,
  or the bag's header stamp).
- x_m, y_m, z_m: position of the head frame's origin (near the head's rotation centre) in the
  camera optical frame "{frame_id}" (x right, y down, z forward), metres.
- qx, qy, qz, qw: orientation of the head frame in the camera frame (p_camera = R p_head + T);
  the head frame is the camera frame for a frontal head{gauge}.
- yaw_deg, pitch_deg, roll_deg: UPNA angles of R = Rz(roll) Ry(yaw) Rx(pitch), degrees, each with
  its 1-sigma (*_sigma_deg) from the smoother's covariance.
- l<i>_x_m, l<i>_y_m, l<i>_z_m: smoothed landmark i (layout order, {n} points), camera frame, m;
  l<i>_u_px, l<i>_v_px: its pinhole projection with fx {fx:.6g}, fy {fy:.6g}, cx {cx:.6g},
  cy {cy:.6g} px ({intrinsics}), no distortion.
- Depth is from the face-size prior of the detector (63 mm between the pupils): metres scale with
  the true/assumed interpupillary distance; pixels are exact.

Smoother: {smoother}; settings: the real_faces profile (face_filter/pipeline/profiles.py).
"""


def write_readme(path: Path, recording: Recording, estimates: dict, smoother: str) -> None:
    n = next(iter(estimates.values())).landmarks_m.shape[1] if estimates else 0
    i = recording.intrinsics
    gauge = (
        " (the estimated face model is turned onto the mean face of"
        " face_filter/data/face_model.py)"
        if n == 54
        else " (the face model's axes are those of the head in its first frames)"
    )
    source = recording.video or recording.bag
    path.write_text(
        README.format(
            source=Path(source).name,
            frames=recording.n_frames,
            ns=recording.namespace,
            smoothed=SMOOTHED,
            head_pose=HEAD_POSE,
            frame_id=recording.frame_id,
            gauge=gauge,
            n=n,
            fx=i.fx,
            fy=i.fy,
            cx=i.cx,
            cy=i.cy,
            intrinsics=i.source,
            smoother=smoother,
        )
    )


def write_summary(path: Path, recording: Recording, faces: list[dict], extra: dict) -> dict:
    """summary.json: the faces' entries and the coverage of the frames."""
    labelled = np.zeros(recording.n_frames, dtype=bool)
    detected = np.zeros(recording.n_frames, dtype=bool)
    for face in faces:
        labelled[face["first_frame"] : face["last_frame"] + 1] = True
    for face in recording.faces.values():
        detected |= face.detected
    summary = {
        "input": str(recording.video or recording.bag),
        "frames": recording.n_frames,
        "frames_with_detection": int(detected.sum()),
        "frames_labelled": int(labelled.sum()),
        "coverage_of_frames": float(labelled.mean()) if recording.n_frames else float("nan"),
        "coverage_of_detected_frames": float(labelled[detected].mean())
        if detected.any()
        else float("nan"),
        **extra,
        "notes": recording.notes,
        "faces": faces,
    }
    write_json(path, summary)
    return summary


def _pose_cdr(est, frame: int, stamp_ns: int, frame_id: str) -> bytes:
    from geometry_msgs.msg import PoseWithCovarianceStamped
    from rclpy.serialization import serialize_message

    msg = PoseWithCovarianceStamped()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(stamp_ns), 1_000_000_000)
    msg.header.frame_id = frame_id
    p = msg.pose.pose
    p.position.x, p.position.y, p.position.z = (float(v) for v in est.pose.position_m[frame])
    w, x, y, z = (float(v) for v in est.pose.quat[frame])
    p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w = x, y, z, w
    msg.pose.covariance = np.ascontiguousarray(est.pose.P[frame, :6, :6], dtype=float).ravel()
    return bytes(serialize_message(msg))


def write_bag(folder: Path, recording: Recording, estimates: dict) -> None:
    """The output bag (module docstring); ``folder`` must not exist."""
    from face_filter.io.pointcloud_cdr import float32_cloud_cdr
    from face_filter.pipeline.landmarks import ESTIMATE_FIELDS

    qos = offered_qos_yaml()
    with Rosbag2Writer(folder) as writer:
        for topic, info in bag_topic_info(recording.bag).items():
            writer.add_topic(
                topic,
                info.type_name,
                info.serialization_format,
                info.offered_qos_profiles,
                info.schema,
                info.type_hash,
            )
        for face_id in estimates:
            base = f"{recording.namespace}/{face_id}"
            writer.add_topic(f"{base}/{SMOOTHED}", CLOUD_TYPE, offered_qos_profiles=qos)
            writer.add_topic(f"{base}/{HEAD_POSE}", POSE_TYPE, offered_qos_profiles=qos)
        outputs = iter(_output_messages(recording, estimates, float32_cloud_cdr, ESTIMATE_FIELDS))
        pending = next(outputs, None)
        for message in iter_bag_messages(recording.bag):
            while pending is not None and pending[2] <= message.log_time_ns:
                writer.write(*pending)
                pending = next(outputs, None)
            writer.write(message.topic, message.data, message.log_time_ns)
        while pending is not None:
            writer.write(*pending)
            pending = next(outputs, None)


def _output_messages(recording: Recording, estimates: dict, cloud_cdr, fields):
    """(topic, cdr, log time) of the smoothed outputs in stamp order (log time = header stamp,
    as ``face-filter detect`` writes its bags)."""
    for frame, stamp in enumerate(recording.stamps_ns.tolist()):
        sec, nanosec = divmod(int(stamp), 1_000_000_000)
        for face_id, est in estimates.items():
            if not est.labelled[frame]:
                continue
            base = f"{recording.namespace}/{face_id}"
            buffer = np.empty((est.landmarks_m.shape[1], len(fields)), dtype="<f4")
            buffer[:, :3], buffer[:, 3:] = est.landmarks_m[frame], est.variances_m2[frame]
            cdr = cloud_cdr(buffer, fields, sec, nanosec, recording.frame_id)
            yield f"{base}/{SMOOTHED}", cdr, int(stamp)
            if np.isfinite(est.pose.quat[frame]).all():
                yield (
                    f"{base}/{HEAD_POSE}",
                    _pose_cdr(est, frame, stamp, recording.frame_id),
                    int(stamp),
                )
