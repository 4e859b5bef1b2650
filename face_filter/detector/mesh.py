"""MediaPipe face mesh over the frames of a video file or camera.

The functions that read video or run the mesh import cv2 and mediapipe when called, so they run
in ``.venv-detector`` (``make detector``); :class:`Detections`, :func:`save_detections` and
:func:`load_detections` are numpy only: the hand-over file that both environments read. The mesh
is the legacy ``mediapipe.solutions.face_mesh.FaceMesh``, whose models ship in the mediapipe
0.10.21 wheel (no download), with ``refine_landmarks=True`` (478 points: the iris centres feed
the depth prior) and ``static_image_mode=False`` (tracking between frames) unless asked
otherwise. :class:`FaceMeshDetector` adds the faces of the small-face pass
(:mod:`face_filter.detector.small_faces`: faces too small for the mesh's own detector, meshed on
a region found by the full-range detector or tracked from the previous frame) unless
``small_faces=False``; ``Detections.det_small`` says which detections it found.

Each frame's stamp is the container's presentation time (OpenCV ``CAP_PROP_POS_MSEC`` after the
frame is read), in integer nanoseconds from the file's start; a camera, whose backend gives no
such time, is stamped with the monotonic clock from its first frame.
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

MESH_POINTS = 478


@dataclass
class Detections:
    """Raw face-mesh output of one video: per frame its stamp and detection time, per detection
    its frame and (478, 3) points (u px, v px, z_px = MediaPipe z · width)."""

    source: str
    width: int
    height: int
    fps: float
    stamps_ns: np.ndarray  # (F,) int64
    process_ms: np.ndarray  # (F,) float64, face-mesh wall time per frame
    cpu_ms: np.ndarray  # (F,) float64, face-mesh CPU time per frame (all the process's threads)
    det_frame: np.ndarray  # (D,) int64, frame index of each detection
    det_points: np.ndarray  # (D, 478, 3) float32
    det_small: np.ndarray | None = None  # (D,) bool, found by the small-face pass; None: unknown
    cuts: np.ndarray | None = None  # (F,) bool, the frame starts a new shot; None: unknown


def save_detections(path: str | Path, detections: Detections, **extra: np.ndarray) -> None:
    """Write ``detections`` as an ``.npz`` of its fields (``source`` as a 0-d string array), plus
    the ``extra`` arrays."""
    np.savez(
        path,
        **extra,
        source=np.array(detections.source),
        width=np.array(detections.width),
        height=np.array(detections.height),
        fps=np.array(detections.fps),
        stamps_ns=detections.stamps_ns.astype(np.int64),
        process_ms=detections.process_ms.astype(np.float64),
        cpu_ms=detections.cpu_ms.astype(np.float64),
        det_frame=detections.det_frame.astype(np.int64),
        det_points=detections.det_points.astype(np.float32),
        **{
            name: getattr(detections, name).astype(bool)
            for name in ("det_small", "cuts")
            if getattr(detections, name) is not None
        },
    )


def load_detections(path: str | Path) -> Detections:
    """The :class:`Detections` that :func:`save_detections` wrote (numpy only)."""
    with np.load(path, allow_pickle=False) as data:
        return Detections(
            str(data["source"]),
            int(data["width"]),
            int(data["height"]),
            float(data["fps"]),
            data["stamps_ns"],
            data["process_ms"],
            data["cpu_ms"],
            data["det_frame"],
            data["det_points"].reshape(-1, MESH_POINTS, 3),
            data["det_small"].astype(bool) if "det_small" in data.files else None,
            data["cuts"].astype(bool) if "cuts" in data.files else None,
        )


def open_source(source: str):
    """``cv2.VideoCapture`` of a file, or of camera N when ``source`` is an integer; ValueError
    with one line when it cannot be opened."""
    import cv2

    camera = source.isdigit()
    if not camera and not Path(source).is_file():
        raise ValueError(f"video {source}: no such file")
    capture = cv2.VideoCapture(int(source) if camera else source)
    if not capture.isOpened():
        raise ValueError(f"video {source}: OpenCV cannot open it")
    return capture


def iter_frames(source: str, max_frames: int | None = None) -> Iterator[tuple[int, np.ndarray]]:
    """(stamp ns, RGB frame) of each frame of ``source`` (module docstring for the stamps)."""
    import cv2

    capture = open_source(source)
    camera = source.isdigit()
    start_ns = None
    try:
        count = 0
        while max_frames is None or count < max_frames:
            ok, frame_bgr = capture.read()
            if not ok:
                break
            if camera:
                now = time.monotonic_ns()
                start_ns = now if start_ns is None else start_ns
                stamp_ns = now - start_ns
            else:
                stamp_ns = round(capture.get(cv2.CAP_PROP_POS_MSEC) * 1e6)
            yield stamp_ns, cv2.cvtColor(frame_bgr, cv2.COLOR_BGR2RGB)
            count += 1
    finally:
        capture.release()


def video_properties(source: str) -> tuple[int, int, float, int]:
    """(width, height, fps, frame count; 0 when unknown) of ``source``."""
    import cv2

    capture = open_source(source)
    try:
        return (
            int(capture.get(cv2.CAP_PROP_FRAME_WIDTH)),
            int(capture.get(cv2.CAP_PROP_FRAME_HEIGHT)),
            float(capture.get(cv2.CAP_PROP_FPS) or 0.0),
            max(int(capture.get(cv2.CAP_PROP_FRAME_COUNT)), 0),
        )
    finally:
        capture.release()


class FaceMeshDetector:
    """One MediaPipe ``FaceMesh`` (refined, 478 points): RGB frame -> list of (478, 3) points.

    Parameters
    ----------
    max_faces
        ``max_num_faces``.
    static
        ``static_image_mode``: detect afresh in every frame instead of tracking.
    min_detection_confidence, min_tracking_confidence
        MediaPipe's thresholds (the small-face pass uses the same: detection score, face
        presence).
    small_faces
        Add the faces of :class:`~face_filter.detector.small_faces.SmallFacePass`; after each
        :meth:`detect`, ``last_small`` is how many of its faces (the last ones) it found.

    After each :meth:`detect`, ``last_cut`` says whether the frame starts a new shot
    (:mod:`face_filter.detector.cuts`); the small-face pass then forgets the previous faces.
    """

    def __init__(
        self,
        max_faces: int = 4,
        static: bool = False,
        min_detection_confidence: float = 0.5,
        min_tracking_confidence: float = 0.5,
        small_faces: bool = True,
    ) -> None:
        import mediapipe as mp

        from face_filter.detector.cuts import ShotCuts
        from face_filter.detector.small_faces import SmallFacePass

        self._mesh = mp.solutions.face_mesh.FaceMesh(
            static_image_mode=static,
            max_num_faces=max_faces,
            refine_landmarks=True,
            min_detection_confidence=min_detection_confidence,
            min_tracking_confidence=min_tracking_confidence,
        )
        self.small_faces = None
        if small_faces:
            self.small_faces = SmallFacePass(
                max_faces,
                min_presence=min_tracking_confidence,
                min_detection_confidence=min_detection_confidence,
            )
        self.last_small = 0
        self._cuts = ShotCuts()
        self.last_cut = False

    def __enter__(self) -> FaceMeshDetector:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def close(self) -> None:
        self._mesh.close()
        if self.small_faces is not None:
            self.small_faces.close()

    def detect(self, frame_rgb: np.ndarray) -> list[np.ndarray]:
        """The (478, 3) points (u px, v px, z_px) of each face in ``frame_rgb`` (H, W, 3 uint8)."""
        height, width = frame_rgb.shape[:2]
        self.last_cut = self._cuts(frame_rgb)
        result = self._mesh.process(np.ascontiguousarray(frame_rgb))
        faces = []
        for face in result.multi_face_landmarks or ():
            normalised = np.array([(p.x, p.y, p.z) for p in face.landmark], dtype=np.float64)
            faces.append(normalised * np.array([width, height, width]))
        small = []
        if self.small_faces is not None:
            if self.last_cut:
                self.small_faces.new_shot()
            faces, small = self.small_faces.run(frame_rgb, faces)
        self.last_small = len(small)
        return faces + small


def detect_frames(
    frames: Iterable[tuple[int, np.ndarray]],
    detector: FaceMeshDetector,
    source: str,
    fps: float = 0.0,
    progress=None,
) -> Detections:
    """Run ``detector`` on every (stamp ns, RGB frame); ``progress()`` is called once a frame."""
    stamps, times, cpu, det_frame, det_points, det_small, cuts = [], [], [], [], [], [], []
    width = height = 0
    for index, (stamp_ns, frame) in enumerate(frames):
        height, width = frame.shape[:2]
        start, start_cpu = time.perf_counter(), time.process_time()
        faces = detector.detect(frame)
        times.append((time.perf_counter() - start) * 1e3)
        cpu.append((time.process_time() - start_cpu) * 1e3)
        stamps.append(stamp_ns)
        det_frame.extend([index] * len(faces))
        det_points.extend(faces)
        small = getattr(detector, "last_small", 0)
        det_small.extend([False] * (len(faces) - small) + [True] * small)
        cuts.append(bool(getattr(detector, "last_cut", False)))
        if progress is not None:
            progress()
    return Detections(
        source,
        width,
        height,
        fps,
        np.array(stamps, dtype=np.int64),
        np.array(times, dtype=np.float64),
        np.array(cpu, dtype=np.float64),
        np.array(det_frame, dtype=np.int64),
        np.array(det_points, dtype=np.float32).reshape(-1, MESH_POINTS, 3),
        np.array(det_small, dtype=bool),
        np.array(cuts, dtype=bool),
    )
