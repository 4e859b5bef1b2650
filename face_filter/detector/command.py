"""``face-filter detect VIDEO... --out BAG``: real faces from video files or cameras into a bag.

The face mesh runs in the detector environment (``make detector``) as a child process,
``.venv-detector/bin/python -m face_filter.detector``; this module, in the main environment,
reads its raw detections and writes a rosbag2 MCAP folder ``BAG`` with, for each face id
``<id>`` (ROS4HRI naming, ids by :mod:`face_filter.detector.association`):

- ``/humans/faces/<id>/landmarks/measured``: PointCloud2, FLOAT32 x, y, z, metres, camera optical
  frame (``--frame-id``), the layout's points back-projected with the face-size prior of
  :mod:`face_filter.detector.geometry`;
- ``/humans/faces/<id>/landmarks/measured_2d``: PointCloud2, FLOAT32 u, v, pixels;

and ``/camera/camera_info`` (sensor_msgs/CameraInfo: the intrinsics used, one per frame). The
detections are the face mesh's and its small-face pass's (:mod:`face_filter.detector.small_faces`;
``--no-small-faces``: the mesh's alone); every face id is closed at a shot cut. Every
face topic has one message per frame of its video, all-NaN (occluded) in the frames where that
face was not detected, so no frame is dropped. Stamps (header and log time) are the container's
presentation times; a second video continues one frame period after the first one's last frame.
``--layout`` picks the points (``upna54``, the default, matches the filter's ``n_landmarks`` 54;
``ros4hri70``; ``mediapipe478``). The bag is written to a temporary folder and renamed into place
when complete, so a failure leaves no partial ``BAG``.

Replay one face with ``face-filter replay BAG --filter ukf --measured-topic
/humans/faces/f00000/landmarks/measured --out OUT``.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from face_filter.core.layouts import LAYOUTS, Layout
from face_filter.detector.association import DEFAULT_GATE, DEFAULT_MAX_MISSED, FaceAssociator
from face_filter.detector.geometry import (
    DEFAULT_IPD_M,
    Intrinsics,
    intrinsics_from_camera_info,
    measure,
)

FACES_NAMESPACE = "/humans/faces"
CAMERA_INFO_TOPIC = "/camera/camera_info"
MEASURED = "landmarks/measured"
MEASURED_2D = "landmarks/measured_2d"
CLOUD_TYPE = "sensor_msgs/msg/PointCloud2"
CAMERA_INFO_TYPE = "sensor_msgs/msg/CameraInfo"
DETECTOR_PYTHON_ENV = "FACE_FILTER_DETECTOR_PYTHON"
REPO_ROOT = Path(__file__).resolve().parents[2]


def default_detector_python() -> Path:
    """``$FACE_FILTER_DETECTOR_PYTHON``, else ``.venv-detector/bin/python`` of this checkout."""
    override = os.environ.get(DETECTOR_PYTHON_ENV)
    return Path(override) if override else REPO_ROOT / ".venv-detector" / "bin" / "python"


def child_environment() -> dict[str, str]:
    """The environment of a detector child: this process's, with this face_filter's source
    checkout first on ``PYTHONPATH`` when it runs from one (the child then runs the same
    face_filter code as the parent, whatever its environment has installed); an installed
    face_filter leaves the child to its own."""
    env = dict(os.environ)
    if (REPO_ROOT / "setup.py").is_file():
        env["PYTHONPATH"] = os.pathsep.join(
            [str(REPO_ROOT)] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else [])
        )
    return env


def add_parser(subparsers) -> None:
    """Add the ``detect`` subcommand (``func=run``) to ``face-filter``'s subparsers."""
    p = subparsers.add_parser(
        "detect",
        help="MediaPipe face mesh on video files or cameras into a rosbag2 bag (make detector)",
    )
    p.set_defaults(func=run)
    p.add_argument("videos", nargs="+", metavar="VIDEO", help="video file, or camera index N")
    p.add_argument("--out", required=True, type=Path, help="new rosbag2 folder (must not exist)")
    p.add_argument("--layout", choices=sorted(LAYOUTS), default="upna54")
    camera = p.add_mutually_exclusive_group()
    camera.add_argument("--camera-info", type=Path, help="CameraInfo YAML (camera_calibration)")
    camera.add_argument("--fov", type=float, help="horizontal field of view, degrees")
    p.add_argument(
        "--ipd", type=float, default=DEFAULT_IPD_M, help="interpupillary distance prior, m"
    )
    p.add_argument("--frame-id", default="camera_optical_frame")
    p.add_argument("--max-faces", type=int, default=4)
    p.add_argument(
        "--static",
        action="store_true",
        help="the face mesh in static-image mode (no tracking between frames); the small-face "
        "pass still looks for a lost face in its last region (add --no-small-faces for frames "
        "detected independently)",
    )
    p.add_argument("--max-frames", type=int, help="stop each video after this many frames")
    p.add_argument(
        "--no-small-faces",
        action="store_true",
        help="no small-face pass (faces the face mesh's own detector misses, meshed on regions "
        "of the full-range detector): the face mesh alone",
    )
    p.add_argument(
        "--gate",
        type=float,
        default=DEFAULT_GATE,
        help="association gate, fraction of the face's diagonal",
    )
    p.add_argument(
        "--max-missed",
        type=int,
        default=DEFAULT_MAX_MISSED,
        help="frames without a detection before a face id is closed",
    )
    p.add_argument(
        "--detector-python",
        type=Path,
        default=None,
        help=f"python of the detector environment (default ${DETECTOR_PYTHON_ENV}, "
        "else .venv-detector/bin/python)",
    )


def run(args) -> int:
    """Check the options, run the detector child, write the bag; print one summary per video."""
    if args.out.exists():
        raise FileExistsError(f"--out {args.out} exists; detect writes a new rosbag2 folder")
    if not args.ipd > 0:
        raise ValueError(f"--ipd must be > 0 m, got {args.ipd}")
    if args.max_faces < 1:
        raise ValueError(f"--max-faces must be >= 1, got {args.max_faces}")
    if args.max_frames is not None and args.max_frames < 1:
        raise ValueError(f"--max-frames must be >= 1, got {args.max_frames}")
    if args.fov is not None:
        Intrinsics.from_fov(640, 480, args.fov)  # checks the range now, before detecting
    camera_info = read_camera_info(args.camera_info) if args.camera_info else None
    for video in args.videos:
        if not video.isdigit() and not Path(video).is_file():
            raise ValueError(f"VIDEO {video}: no such file")
    python = args.detector_python or default_detector_python()
    if not python.exists():
        raise ValueError(
            f"no detector environment ({python} is missing): run `make detector` first, "
            f"or pass --detector-python"
        )
    try:
        videos = run_detector(
            python,
            args.videos,
            args.max_faces,
            args.static,
            args.max_frames,
            small_faces=not args.no_small_faces,
        )
    except DetectorFailed as err:
        print(f"face-filter detect: {err}; no bag written", file=sys.stderr)
        return 2
    settings = BagSettings(
        LAYOUTS[args.layout], args.frame_id, args.ipd, args.gate, args.max_missed
    )
    intrinsics = [
        choose_intrinsics(v.width, v.height, camera_info, args.fov, args.camera_info)
        for v in videos
    ]
    summaries = write_detection_bag(args.out, videos, intrinsics, settings)
    for summary in summaries:
        print(summary.line())
    print(f"wrote {args.out}")
    return 0


def die_with_parent() -> None:
    """In a child between fork and exec (Linux): be sent SIGTERM when the parent dies
    (``prctl(PR_SET_PDEATHSIG)``), so a killed ``detect`` or ``annotate`` leaves no face mesh
    running; elsewhere nothing."""
    import ctypes
    import signal

    try:
        ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGTERM))  # 1 = PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


class DetectorFailed(RuntimeError):
    """The detector child exited with a non-zero status (it printed its reason on stderr)."""


def run_detector(
    python: Path,
    videos: list[str],
    max_faces: int,
    static: bool,
    max_frames: int | None,
    small_faces: bool = True,
) -> list:
    """Run the face mesh child ``python -m face_filter.detector`` on ``videos`` (its progress bar
    and errors on this process's stderr; with the small-face pass unless ``small_faces`` is
    false) and return their ``Detections`` in order; DetectorFailed if it exits with an
    error."""
    from face_filter.detector.mesh import load_detections

    with tempfile.TemporaryDirectory(prefix="face_filter_detect_") as tmp:
        command = [str(python), "-m", "face_filter.detector", *videos, "--out-dir", tmp]
        command += ["--max-faces", str(max_faces)]
        command += ["--static"] if static else []
        command += ["--max-frames", str(max_frames)] if max_frames else []
        command += [] if small_faces else ["--no-small-faces"]
        child = subprocess.run(
            command,
            stdout=sys.stdout,
            stderr=sys.stderr,
            env=child_environment(),
            check=False,
            preexec_fn=die_with_parent,
        )
        if child.returncode != 0:
            raise DetectorFailed(f"the detector exited with status {child.returncode}")
        return [load_detections(Path(tmp) / f"{k}.npz") for k in range(len(videos))]


def read_camera_info(path: Path) -> dict:
    """The parsed CameraInfo YAML ``path``; ValueError naming ``--camera-info``."""
    import yaml

    try:
        data = yaml.safe_load(path.read_text())
    except OSError as err:
        raise ValueError(f"--camera-info {path}: {err.strerror}") from None
    except yaml.YAMLError as err:
        raise ValueError(f"--camera-info {path}: not YAML ({err})") from None
    intrinsics_from_camera_info(data, f"--camera-info {path}")  # checked now, before detecting
    return data


def choose_intrinsics(
    width: int,
    height: int,
    camera_info: dict | None,
    fov_deg: float | None,
    camera_info_path: Path | None = None,
    name: str | None = None,
) -> Intrinsics:
    """The intrinsics of a ``width`` × ``height`` video: from the CameraInfo (whose image size
    must match), the field of view, or the default f = width. Errors name ``name`` (default
    ``--camera-info PATH``)."""
    if camera_info is not None:
        name = name or f"--camera-info {camera_info_path}"
        intrinsics = intrinsics_from_camera_info(camera_info, name)
        if (intrinsics.width, intrinsics.height) != (width, height):
            raise ValueError(
                f"{name}: calibrated for {intrinsics.width}x{intrinsics.height}, "
                f"the video is {width}x{height}"
            )
        return intrinsics
    if fov_deg is not None:
        return Intrinsics.from_fov(width, height, fov_deg)
    return Intrinsics.default(width, height)


@dataclass(frozen=True)
class BagSettings:
    """How detections become bag messages."""

    layout: Layout
    frame_id: str = "camera_optical_frame"
    ipd_m: float = DEFAULT_IPD_M
    gate: float = DEFAULT_GATE
    max_missed: int = DEFAULT_MAX_MISSED


@dataclass
class VideoSummary:
    """What one video gave: frames, frames with a face, face ids, detector time, and the
    detections of the small-face pass."""

    source: str
    frames: int
    frames_with_face: int
    face_ids: list[str]
    mean_ms: float
    small_detections: int = 0

    def line(self) -> str:
        return (
            f"{self.source}: {self.frames} frames, a face in {self.frames_with_face}, "
            f"face ids {', '.join(self.face_ids) or 'none'}, face mesh {self.mean_ms:.1f} ms/frame"
            f" ({self.small_detections} faces by the small-face pass)"
        )


def face_topic(face_id: str, name: str) -> str:
    return f"{FACES_NAMESPACE}/{face_id}/{name}"


def associate(detections, gate: float, max_missed: int, associator=None) -> list[str]:
    """The face id of each detection of one video (frames in order); every id is closed at a
    shot cut (``detections.cuts``, :mod:`face_filter.detector.cuts`), so no face continues
    across one."""
    associator = associator or FaceAssociator(gate, max_missed)
    ids: list[str] = []
    frames = detections.det_frame
    cuts = getattr(detections, "cuts", None)
    for frame in range(detections.stamps_ns.size):
        if cuts is not None and cuts[frame]:
            associator.reset()
        rows = np.flatnonzero(frames == frame)
        ids.extend(associator.step([detections.det_points[r] for r in rows]))
    return ids


def face_tracks(detections, ids: list[str], settings: BagSettings, intrinsics: Intrinsics):
    """``{id: (points_m (F, N, 3), pixels (F, N, 2))}`` for one video, NaN where not detected."""
    n_frames = detections.stamps_ns.size
    n = settings.layout.n_landmarks
    tracks: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    metres, pixels = measure(detections.det_points, settings.layout, intrinsics, settings.ipd_m)
    for row, face_id in enumerate(ids):
        if face_id not in tracks:
            tracks[face_id] = (
                np.full((n_frames, n, 3), np.nan),
                np.full((n_frames, n, 2), np.nan),
            )
        frame = detections.det_frame[row]
        tracks[face_id][0][frame] = metres[row]
        tracks[face_id][1][frame] = pixels[row]
    return tracks


def camera_info_cdr(intrinsics: Intrinsics, stamp_ns: int, frame_id: str) -> bytes:
    """CDR bytes of the sensor_msgs/CameraInfo of ``intrinsics``."""
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import CameraInfo

    msg = CameraInfo()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(stamp_ns), 1_000_000_000)
    msg.header.frame_id = frame_id
    msg.width, msg.height = intrinsics.width, intrinsics.height
    msg.distortion_model = intrinsics.distortion_model
    msg.d = [float(c) for c in intrinsics.distortion]
    msg.k = [float(c) for c in intrinsics.k.ravel()]
    msg.r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    msg.p = [float(c) for c in intrinsics.p.ravel()]
    return bytes(serialize_message(msg))


def pixels_cdr(pixels: np.ndarray, stamp_ns: int, frame_id: str) -> bytes:
    """CDR bytes of the u, v PointCloud2 of (N, 2) pixels."""
    from rclpy.serialization import serialize_message

    from face_filter.io.pointcloud import pixels_to_cloud

    return bytes(serialize_message(pixels_to_cloud(pixels, int(stamp_ns), frame_id)))


def write_detection_bag(
    out: Path, videos: list, intrinsics: list[Intrinsics], settings: BagSettings
) -> list[VideoSummary]:
    """Write the bag of the module docstring from each video's detections (in order); the folder
    appears only when complete."""
    from face_filter.io.bag import Rosbag2Writer, offered_qos_yaml
    from face_filter.io.pointcloud_cdr import pointcloud2_cdr

    out = Path(out)
    if out.exists():
        raise FileExistsError(f"--out {out} exists; detect writes a new rosbag2 folder")
    out.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{out.name}.partial-", dir=out.parent))
    summaries = []
    try:
        associator = FaceAssociator(settings.gate, settings.max_missed)
        qos = offered_qos_yaml()
        offset_ns = 0
        with Rosbag2Writer(staging / out.name) as writer:
            writer.add_topic(CAMERA_INFO_TOPIC, CAMERA_INFO_TYPE, offered_qos_profiles=qos)
            for detections, camera in zip(videos, intrinsics, strict=True):
                associator.reset()
                ids = associate(detections, settings.gate, settings.max_missed, associator)
                tracks = face_tracks(detections, ids, settings, camera)
                for face_id in tracks:
                    writer.add_topic(
                        face_topic(face_id, MEASURED), CLOUD_TYPE, offered_qos_profiles=qos
                    )
                    writer.add_topic(
                        face_topic(face_id, MEASURED_2D), CLOUD_TYPE, offered_qos_profiles=qos
                    )
                stamps = detections.stamps_ns.astype(np.int64) + offset_ns
                for frame, stamp in enumerate(stamps):
                    stamp = int(stamp)
                    sec, nanosec = divmod(stamp, 1_000_000_000)
                    writer.write(
                        CAMERA_INFO_TOPIC, camera_info_cdr(camera, stamp, settings.frame_id), stamp
                    )
                    for face_id, (metres, pixels) in tracks.items():
                        cloud = pointcloud2_cdr(metres[frame], sec, nanosec, settings.frame_id)
                        writer.write(face_topic(face_id, MEASURED), cloud, stamp)
                        flat = pixels_cdr(pixels[frame], stamp, settings.frame_id)
                        writer.write(face_topic(face_id, MEASURED_2D), flat, stamp)
                offset_ns = int(stamps[-1]) + _frame_period_ns(detections)
                summaries.append(
                    VideoSummary(
                        detections.source,
                        int(detections.stamps_ns.size),
                        int(np.unique(detections.det_frame).size),
                        list(tracks),
                        float(np.mean(detections.process_ms)),
                        int(np.sum(detections.det_small))
                        if detections.det_small is not None
                        else 0,
                    )
                )
        (staging / out.name).rename(out)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return summaries


def _frame_period_ns(detections) -> int:
    """The median frame period of a video (its fps when it has one frame; else 1/30 s)."""
    if detections.stamps_ns.size > 1:
        return int(np.median(np.diff(detections.stamps_ns)))
    return round(1e9 / detections.fps) if detections.fps > 0 else round(1e9 / 30)
