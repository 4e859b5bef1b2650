"""``landmark_detector_node``'s parameter table and its start-up checks (each error one line
naming the parameter); the node's behaviour: :mod:`face_filter.nodes.landmark_detector_node`."""

from __future__ import annotations

from pathlib import Path

from face_filter.core.layouts import LAYOUTS
from face_filter.detector.association import DEFAULT_GATE, DEFAULT_MAX_MISSED
from face_filter.detector.command import DETECTOR_PYTHON_ENV, default_detector_python
from face_filter.detector.geometry import DEFAULT_IPD_M, intrinsics_from_camera_info
from face_filter.nodes.common import RELIABILITY, ParamSpec, StartupError, qos_specs

PUBLISH_CAMERA_INFO = ("auto", "always", "never")

DETECTOR_SPECS = (
    ParamSpec(
        "source",
        "camera:0",
        "Frames from: a video file path, 'camera:N' (OpenCV camera index N), or 'topic' "
        "(sensor_msgs/Image on image_topic)",
        read_only=True,
        constraints="a video file, camera:N or 'topic'",
    ),
    ParamSpec(
        "image_topic",
        "/camera/image_raw",
        "The camera's images (source 'topic'); its namespace names the camera (camera_info)",
        read_only=True,
    ),
    ParamSpec(
        "camera_info_topic",
        "",
        "The camera's sensor_msgs/CameraInfo: read with source 'topic', published with a file or "
        "camera:N (publish_camera_info auto); empty = beside image_topic (image_transport: "
        "/camera/image_raw -> /camera/camera_info)",
        read_only=True,
    ),
    ParamSpec(
        "publish_camera_info",
        "auto",
        "Publish the intrinsics used: 'auto' = on camera_info_topic with a file or camera:N "
        "(the node is the camera), never with 'topic' (the camera publishes its own); "
        "'always' (with 'topic': on ~/camera_info); 'never'",
        choices=PUBLISH_CAMERA_INFO,
        read_only=True,
    ),
    ParamSpec(
        "image_qos_reliability",
        "best_effort",
        "QoS reliability of the image and CameraInfo subscriptions: 'best_effort' (sensor data; "
        "matches reliable and best-effort cameras) or 'reliable'",
        choices=tuple(RELIABILITY),
        read_only=True,
    ),
    ParamSpec(
        "image_qos_depth",
        5,
        "QoS KEEP_LAST depth of the image subscription, messages (sensor data's 5: a scheduling "
        "hiccup shows as counted drops, not silent ones; the newest frame wins either way)",
        low=1,
        high=1000,
        read_only=True,
    ),
    ParamSpec(
        "faces_namespace",
        "/humans/faces",
        "Prefix of the per-face output topics <faces_namespace>/<id>/landmarks/... (ROS4HRI)",
        read_only=True,
    ),
    ParamSpec(
        "layout",
        "upna54",
        "Which face-mesh points are published: 'upna54' (the filters' 54), 'ros4hri70', "
        "'mediapipe478'",
        choices=tuple(sorted(LAYOUTS)),
        read_only=True,
    ),
    ParamSpec(
        "fov_deg",
        0.0,
        "Horizontal field of view, degrees; 0 = the camera's CameraInfo (source 'topic'), "
        "camera_info_file or f = image width",
        low=0.0,
        high=179.0,
        read_only=True,
    ),
    ParamSpec(
        "camera_info_file",
        "",
        "CameraInfo YAML (camera_calibration) of the camera, over the camera's CameraInfo; "
        "empty = the camera's CameraInfo (source 'topic'), fov_deg or f = image width",
        read_only=True,
    ),
    ParamSpec(
        "ipd_m",
        DEFAULT_IPD_M,
        "Interpupillary-distance prior that scales the depth, m",
        low=0.03,
        high=0.1,
        read_only=True,
    ),
    ParamSpec(
        "max_faces", 4, "Most faces the mesh finds in a frame", low=1, high=16, read_only=True
    ),
    ParamSpec("static", False, "Detect afresh in every frame (no tracking)", read_only=True),
    ParamSpec(
        "gate",
        DEFAULT_GATE,
        "Face-id association gate, fraction of the face's bounding-box diagonal",
        low=0.01,
        high=10.0,
        read_only=True,
    ),
    ParamSpec(
        "max_missed",
        DEFAULT_MAX_MISSED,
        "Frames without a detection before a face id is closed",
        low=0,
        high=100_000,
        read_only=True,
    ),
    ParamSpec(
        "frame_id", "camera_optical_frame", "header.frame_id of every output", read_only=True
    ),
    ParamSpec(
        "rate_scale",
        1.0,
        "A file source plays at this multiple of its frame rate; 0 = as fast as the face mesh",
        low=0.0,
        high=100.0,
        read_only=True,
    ),
    ParamSpec(
        "detector_python",
        "",
        f"Python of the detector environment; empty = ${DETECTOR_PYTHON_ENV}, else "
        ".venv-detector/bin/python of the source checkout (make detector)",
        read_only=True,
    ),
    ParamSpec(
        "max_restarts",
        3,
        "Times a detector child that died is restarted before the node exits",
        low=0,
        high=1000,
        read_only=True,
    ),
    ParamSpec(
        "wait_for_subscribers",
        0,
        "Before each output's first message, wait (up to 30 s) until it has this many matched "
        "subscribers",
        low=0,
        high=1000,
        read_only=True,
    ),
    ParamSpec(
        "diagnostics_period_s",
        1.0,
        "Period of the /diagnostics status (rates, drops, face-mesh time, faces), s",
        low=0.05,
        high=3600.0,
        read_only=True,
    ),
    *qos_specs("the landmark outputs"),
)


def check_source(source: str) -> str:
    if source == "topic":
        return source
    if source.startswith("camera:"):
        if source[len("camera:") :].isdigit():
            return source
        raise StartupError(
            f"invalid parameter 'source' = {source!r}: a camera is camera:N, N an integer"
        )
    if not Path(source).is_file():
        raise StartupError(
            f"invalid parameter 'source' = {source!r}: no such file "
            "(must be a video file, camera:N or 'topic')"
        )
    return source


def check_python(value: str) -> Path:
    python = Path(value) if value else default_detector_python()
    if not python.exists():
        raise StartupError(
            f"invalid parameter 'detector_python' = {value!r}: no detector environment "
            f"({python} is missing): run `make detector` first, or set detector_python"
        )
    return python


def check_camera(path: str, fov_deg: float):
    if not path:
        return None, None
    if fov_deg:
        raise StartupError(
            "invalid parameter 'fov_deg': give fov_deg or camera_info_file, not both"
        )
    import yaml

    name = f"camera_info_file {path}"
    try:
        data = yaml.safe_load(Path(path).read_text())
        intrinsics_from_camera_info(data, f"invalid parameter '{name}'")
    except OSError as err:
        raise StartupError(f"invalid parameter 'camera_info_file' = {path!r}: {err.strerror}")
    except (yaml.YAMLError, ValueError) as err:
        raise StartupError(f"invalid parameter 'camera_info_file' = {path!r}: {err}")
    return data, f"invalid parameter '{name}'"
