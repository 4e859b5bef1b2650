"""The inputs of ``face-filter annotate VIDEO|BAG``: a bag read into per-face arrays, a video
detected into such a bag first.

A **bag** (rosbag2 folder or ``.mcap``) as ``face-filter detect`` writes it or as a recorded
``landmark_detector_node`` stream: every ``<ns>/<id>/landmarks/measured`` PointCloud2 (x, y, z m)
is a face ``<id>``, with its ``landmarks/measured_2d`` (u, v px) when present; the frames are the
header stamps of the first sensor_msgs/CameraInfo topic (one per frame), else the union of the
faces' stamps (a live stream publishes a face only while its id is open). A face is NaN in the
frames it has no message. The intrinsics are the CameraInfo's (else f = image width of the
overlay's video, or of a 640 × 480 canvas).

A **video** runs the face mesh child (``detector.command.run_detector``) and is written into a
temporary bag by ``detector.command.write_detection_bag``, the exact path of ``face-filter
detect`` (upna54, default intrinsics, 63 mm depth prior); that bag is then read as above, and the
video is the overlay's background.
"""

from __future__ import annotations

import re
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from face_filter.detector.geometry import Intrinsics
from face_filter.io.bag import bag_topic_info, iter_bag_messages
from face_filter.io.pointcloud import cloud_to_points
from face_filter.io.pointcloud_cdr import parse_pointcloud2

VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".webm", ".m4v", ".mpg", ".mpeg")
CLOUD_TYPE = "sensor_msgs/msg/PointCloud2"
CAMERA_INFO_TYPE = "sensor_msgs/msg/CameraInfo"
_MEASURED = re.compile(r"^(?P<ns>.*)/(?P<id>[^/]+)/landmarks/measured$")


def is_video(path: Path) -> bool:
    """A file with a video container's suffix (what ``face-filter detect`` reads with OpenCV)."""
    return path.is_file() and path.suffix.lower() in VIDEO_SUFFIXES


@dataclass
class Face:
    """One face id: measured landmarks (F, N, 3) m and pixels (F, N, 2) px, NaN where absent."""

    face_id: str
    topic: str
    z_m: np.ndarray
    z_px: np.ndarray

    @property
    def detected(self) -> np.ndarray:
        """(F,) the face has at least one finite landmark in the frame."""
        return np.isfinite(self.z_m).all(axis=-1).any(axis=-1)


@dataclass
class Recording:
    """What one input holds: frame stamps (F,) ns, faces, intrinsics, the input bag (copied into
    the output bag) and, for a video, the video (the overlay's background)."""

    name: str
    stamps_ns: np.ndarray
    faces: dict[str, Face]
    intrinsics: Intrinsics
    frame_id: str
    bag: Path
    video: Path | None = None
    namespace: str = "/humans/faces"
    notes: list[str] = field(default_factory=list)

    @property
    def n_frames(self) -> int:
        return int(self.stamps_ns.size)


def _stamp_ns(cloud) -> int:
    return int(cloud.header.stamp.sec) * 1_000_000_000 + int(cloud.header.stamp.nanosec)


def _camera_info(cdr: bytes):
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import CameraInfo

    return deserialize_message(cdr, CameraInfo)


def _intrinsics_of(info) -> Intrinsics:
    k = np.asarray(info.k, dtype=float)
    return Intrinsics(
        int(info.width),
        int(info.height),
        float(k[0]),
        float(k[4]),
        float(k[2]),
        float(k[5]),
        info.distortion_model or "plumb_bob",
        tuple(float(c) for c in info.d),
        "the bag's CameraInfo",
    )


def read_recording(bag: Path, name: str, video: Path | None = None) -> Recording:
    """The faces of ``bag`` (module docstring); ValueError naming the bag when it has neither a
    face topic nor a CameraInfo (a video in which no face was found has frames and no face)."""
    topics = bag_topic_info(bag)
    measured = {
        t: m for t in topics if (m := _MEASURED.match(t)) and topics[t].type_name == CLOUD_TYPE
    }
    info_topics = sorted(t for t in topics if topics[t].type_name == CAMERA_INFO_TYPE)
    if not measured and not info_topics:
        raise ValueError(
            f"{bag}: no <namespace>/<id>/landmarks/measured PointCloud2 topic (a bag of "
            f"`face-filter detect` or landmark_detector_node)"
        )
    pixel_topic = {t: t[: -len("measured")] + "measured_2d" for t in measured}
    wanted = set(measured) | {p for p in pixel_topic.values() if p in topics}
    clouds, info, info_stamps, frame_id = _read_messages(bag, wanted, info_topics[:1])
    every = {s for per in clouds.values() for s in per}
    stamps = np.array(sorted(set(info_stamps) or every), dtype=np.int64)
    notes = []
    if info is not None:
        intrinsics = _intrinsics_of(info)
    else:
        width, height = _video_size(video) if video else (640, 480)
        intrinsics = Intrinsics.default(width, height)
        notes.append(f"no CameraInfo in the bag: intrinsics {intrinsics.source}")
    index = {int(s): k for k, s in enumerate(stamps)}
    faces = {}
    for topic, match in sorted(measured.items(), key=lambda item: item[1]["id"]):
        z_m, dropped = _on_frames(clouds[topic], index, 3)
        if pixel_topic[topic] in clouds:
            z_px, _ = _on_frames(clouds[pixel_topic[topic]], index, 2, z_m.shape[1])
        else:
            z_px = project(z_m, intrinsics)
        if dropped:
            notes.append(f"{topic}: {dropped} messages at stamps without a CameraInfo, left out")
        faces[match["id"]] = Face(match["id"], topic, z_m, z_px)
    if not faces:
        notes.append("no face detected in any frame")
    namespace = next(iter(measured.values()))["ns"] if measured else "/humans/faces"
    return Recording(name, stamps, faces, intrinsics, frame_id, bag, video, namespace, notes)


def _read_messages(bag: Path, clouds_wanted: set[str], info_topics: list[str]):
    """({cloud topic: {header stamp ns: points}}, the first CameraInfo or None, every CameraInfo
    header stamp, the clouds' frame_id) of one pass over the bag."""
    clouds: dict[str, dict[int, np.ndarray]] = {t: {} for t in clouds_wanted}
    info_stamps, info, frame_id = [], None, "camera_optical_frame"
    for message in iter_bag_messages(bag, clouds_wanted | set(info_topics)):
        if message.topic in info_topics:
            msg = _camera_info(message.data)
            info = info or msg
            info_stamps.append(msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec)
            continue
        cloud = parse_pointcloud2(message.data)
        fields = ("u", "v") if message.topic.endswith("measured_2d") else ("x", "y", "z")
        clouds[message.topic][_stamp_ns(cloud)] = cloud_to_points(cloud, fields)
        frame_id = cloud.header.frame_id or frame_id
    return clouds, info, info_stamps, frame_id


def _on_frames(by_stamp: dict, index: dict, dim: int, n: int | None = None):
    """(F, N, dim) array of one topic's points on the recording's frames (NaN where it has no
    message), and how many of its messages fell on no frame."""
    if n is None:
        n = len(next(iter(by_stamp.values()))) if by_stamp else 0
    out = np.full((len(index), n, dim), np.nan)
    dropped = 0
    for stamp, points in by_stamp.items():
        if stamp in index:
            out[index[stamp]] = points
        else:
            dropped += 1
    return out, dropped


def project(points_m: np.ndarray, intrinsics: Intrinsics) -> np.ndarray:
    """Pinhole pixels (…, 2) of camera-frame points (…, 3) m: u = f_x X/Z + c_x, v = f_y Y/Z +
    c_y (the inverse of the detector's back-projection, which removes no distortion)."""
    z = points_m[..., 2]
    return np.stack(
        [
            intrinsics.fx * points_m[..., 0] / z + intrinsics.cx,
            intrinsics.fy * points_m[..., 1] / z + intrinsics.cy,
        ],
        axis=-1,
    )


def _video_size(video: Path) -> tuple[int, int]:
    import av

    with av.open(str(video)) as container:
        stream = container.streams.video[0]
        return stream.codec_context.width, stream.codec_context.height


def detector_python(given: str | Path | None = None) -> Path:
    """The detector environment's python: ``given``, else ``face-filter detect``'s default
    (``$FACE_FILTER_DETECTOR_PYTHON``, else ``.venv-detector/bin/python``)."""
    from face_filter.detector.command import default_detector_python

    return Path(given) if given else default_detector_python()


def detect_video(video: Path, work: Path, detector_python: Path, max_faces: int = 4) -> Path:
    """Run the face mesh on ``video`` and write ``face-filter detect``'s bag into ``work``;
    returns the bag's folder. DetectorFailed if the child fails."""
    from face_filter.core.layouts import LAYOUTS
    from face_filter.detector.command import (
        BagSettings,
        choose_intrinsics,
        run_detector,
        write_detection_bag,
    )

    (detections,) = run_detector(detector_python, [str(video)], max_faces, False, None)
    bag = Path(tempfile.mkdtemp(prefix="detect_", dir=work)) / "bag"
    intrinsics = choose_intrinsics(detections.width, detections.height, None, None)
    write_detection_bag(bag, [detections], [intrinsics], BagSettings(LAYOUTS["upna54"]))
    return bag
