"""The small-face pass: faces the face mesh's own detector misses, found and meshed on a region.

MediaPipe's face mesh finds faces with its short-range BlazeFace model on the whole frame scaled
to 128 × 128, so a face smaller than about a fifth of the frame is not found (on a 640 × 360
video: faces under ≈ 60–90 px; the wide shots of real footage). Its landmark model, though, runs
on a region of interest (ROI) cropped from the full-resolution frame and scaled to 192 × 192,
and works on faces of 20 px once given a region. This pass gives it the regions:

- **Tracked regions.** Every face of the previous frame (the mesh's and this pass's) that the
  mesh did not find again in this frame is looked for in the region of its last landmarks.
- **Searched regions.** While a face seen in the last :data:`EXPECT_FRAMES` frames is not found
  again (the frames for which ``face-filter detect``'s association keeps its id open), and
  otherwise every :data:`SEARCH_EVERY` frames, MediaPipe's full-range BlazeFace detector
  (``model_selection=1``, 192 × 192 input, faces up to ≈ 5 m) runs on the whole frame, and each
  detection not already covered by a face becomes a region.

- **New faces, refined.** A face the mesh's detector has just found (not in the mesh's previous
  frame), and a searched one, has landmarks fitted in the detector's box, whose scale is off
  for a face near the detector's resolution limit: on the Hamilton clip such a first frame had
  an eye distance of 47 px against 33 px once tracked, so a depth of 0.85 m against 1.27 m (the
  depth prior goes as 1 / eye distance), a 0.4 m step into every filter. MediaPipe's tracking
  corrects it over the next 3–4 frames (each frame's region from the previous landmarks); the
  pass reaches that fixed point in the same frame (:meth:`SmallFacePass.refine`). A refinement
  that finds no face keeps the mesh's landmarks: this pass never removes a mesh detection.

A region is MediaPipe's own: from a detection, the box's centre, turned so that the eyes
(keypoints 0, 1) are level, a square of 1.5 × the box's long side
(``FaceDetectionFrontDetectionToRoi``); from landmarks, the same around their bounding box,
turned by the eye corners 33 → 263 (``FaceLandmarkLandmarksToRoi``). The landmarks come from
MediaPipe's ``FaceLandmarkCpu`` subgraph (the face mesh's landmark stage, with attention: 478
points) fed the frame and the region, so they are in the frame's normalised coordinates and
z in units of the frame's width, exactly as the face mesh returns them; a region whose face
presence score is under ``min_presence`` (the face mesh's ``min_tracking_confidence``) gives
none. The crop and upscale (by 192 / side) happen inside MediaPipe with its own interpolation.

The pass runs only when the mesh found fewer faces than the recent frames had, or on the
schedule, so a close-up video whose face the mesh tracks costs one full-range detection every
:data:`SEARCH_EVERY` frames. A face found here is one more (478, 3) detection of the frame, in
the mesh's layout (u px, v px, z_px): downstream code does not know which pass found it.
Detector environment (imports mediapipe when built); the geometry functions are numpy only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: frames between two full-range searches while no face is lost (a new small face is found
#: within this many frames; each search costs about one face-mesh frame on 2 cores)
SEARCH_EVERY = 10
#: frames a face is expected after it was last seen: the association's ``max_missed``
EXPECT_FRAMES = 15
#: a new face's refinement (:meth:`SmallFacePass.refine`): at most this many landmark runs, until
#: the region's side changes by under this fraction (measured: 154 → 132 → 119 → 112 → 109 →
#: 109 px on a face the mesh's detector had just found, eye distance 47.4 → 34.8 → 32.4 → 33.3
#: → 33.0 px; a close-up's 511 → 513 → 515)
REFINE_STEPS, REFINE_TOLERANCE = 4, 0.02
ROI_SCALE = 1.5  # MediaPipe's RectTransformationCalculator scale for faces
_EYE_CORNERS = (33, 263)  # FaceLandmarkLandmarksToRoi's rotation keypoints

_GRAPH = """
input_stream: "IMAGE:image"
input_stream: "ROI:roi"
input_side_packet: "WITH_ATTENTION:with_attention"
output_stream: "LANDMARKS:face_landmarks"
node {
  calculator: "FaceLandmarkCpu"
  input_stream: "IMAGE:image"
  input_stream: "ROI:roi"
  input_side_packet: "WITH_ATTENTION:with_attention"
  output_stream: "LANDMARKS:face_landmarks"
}
"""


@dataclass(frozen=True)
class Region:
    """A square region of interest in pixels: centre, side, rotation (rad, MediaPipe's sense:
    the angle that turns the face upright)."""

    cx: float
    cy: float
    side: float
    rotation: float = 0.0


def _rotation(x0: float, y0: float, x1: float, y1: float) -> float:
    """MediaPipe's ``DetectionsToRectsCalculator`` rotation with target angle 0:
    −atan2(−(y1 − y0), x1 − x0), wrapped to [−π, π)."""
    angle = -math.atan2(-(y1 - y0), x1 - x0)
    return angle - 2 * math.pi * math.floor((angle + math.pi) / (2 * math.pi))


def region_of_box(
    box: tuple[float, float, float, float], right_eye, left_eye, scale: float = ROI_SCALE
) -> Region:
    """The region of a detection box (x_min, y_min, width, height) px with its eye keypoints
    (x, y) px: centre of the box, side ``scale`` × its long side, eyes level."""
    x, y, w, h = box
    return Region(x + w / 2, y + h / 2, scale * max(w, h), _rotation(*right_eye, *left_eye))


def region_of_landmarks(points: np.ndarray, scale: float = ROI_SCALE) -> Region:
    """The region of (478, 2+) landmarks px: centre of their bounding box, side ``scale`` × its
    long side, turned by the eye corners 33 → 263."""
    uv = np.asarray(points, dtype=float)[:, :2]
    low, high = uv.min(axis=0), uv.max(axis=0)
    (cx, cy), (w, h) = (low + high) / 2, high - low
    start, end = uv[_EYE_CORNERS[0]], uv[_EYE_CORNERS[1]]
    return Region(float(cx), float(cy), scale * float(max(w, h)), _rotation(*start, *end))


def covers(points: np.ndarray, x: float, y: float) -> bool:
    """Whether (x, y) px lies inside the bounding box of (N, 2+) points."""
    uv = np.asarray(points)[:, :2]
    low, high = uv.min(axis=0), uv.max(axis=0)
    return bool(low[0] <= x <= high[0] and low[1] <= y <= high[1])


def same_face(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether two detections (N, 2+) px are one face: either's centroid inside the other's
    bounding box."""
    ca, cb = np.asarray(a)[:, :2].mean(axis=0), np.asarray(b)[:, :2].mean(axis=0)
    return covers(b, *ca) or covers(a, *cb)


class RegionMesh:
    """MediaPipe's face landmark stage on a given region: (RGB frame, :class:`Region`) -> (478, 3)
    points (u px, v px, z_px) or None (module docstring)."""

    def __init__(self, min_presence: float = 0.5) -> None:
        from mediapipe.python.solution_base import SolutionBase

        self._graph = SolutionBase(
            graph_config=_GRAPH,
            side_inputs={"with_attention": True},
            calculator_params={"facelandmarkcpu__ThresholdingCalculator.threshold": min_presence},
            outputs=["face_landmarks"],
        )

    def close(self) -> None:
        self._graph.close()

    def landmarks(self, frame_rgb: np.ndarray, region: Region) -> np.ndarray | None:
        from mediapipe.framework.formats import rect_pb2

        height, width = frame_rgb.shape[:2]
        roi = rect_pb2.NormalizedRect(
            x_center=region.cx / width,
            y_center=region.cy / height,
            width=region.side / width,
            height=region.side / height,
            rotation=region.rotation,
        )
        result = self._graph.process({"image": np.ascontiguousarray(frame_rgb), "roi": roi})
        if result.face_landmarks is None:
            return None
        points = np.array([(p.x, p.y, p.z) for p in result.face_landmarks.landmark])
        return points * np.array([width, height, width])


class FullRangeDetector:
    """MediaPipe's full-range BlazeFace: RGB frame -> the :class:`Region` of each face."""

    def __init__(self, min_confidence: float = 0.5) -> None:
        import mediapipe as mp

        self._detector = mp.solutions.face_detection.FaceDetection(
            min_detection_confidence=min_confidence, model_selection=1
        )

    def close(self) -> None:
        self._detector.close()

    def regions(self, frame_rgb: np.ndarray) -> list[Region]:
        height, width = frame_rgb.shape[:2]
        out = []
        for detection in self._detector.process(np.ascontiguousarray(frame_rgb)).detections or ():
            data = detection.location_data
            b, keys = data.relative_bounding_box, data.relative_keypoints
            box = (b.xmin * width, b.ymin * height, b.width * width, b.height * height)
            right, left = (
                (keys[0].x * width, keys[0].y * height),
                (keys[1].x * width, keys[1].y * height),
            )
            out.append(region_of_box(box, right, left))
        return out


class SmallFacePass:
    """The pass of the module docstring over a sequence of frames (keeps the previous frame's
    faces). ``run(frame, mesh_faces)`` returns the mesh's faces (those new to the mesh refined)
    and the faces it adds."""

    def __init__(
        self,
        max_faces: int = 4,
        search_every: int = SEARCH_EVERY,
        expect_frames: int = EXPECT_FRAMES,
        min_presence: float = 0.5,
        min_detection_confidence: float = 0.5,
    ) -> None:
        self.max_faces = int(max_faces)
        self.search_every = int(search_every)
        self.expect_frames = int(expect_frames)
        self.mesh = RegionMesh(min_presence)
        self._detector = FullRangeDetector(min_detection_confidence)
        self._previous: list[np.ndarray] = []  # the faces of the previous frame
        self._previous_mesh: list[np.ndarray] = []  # of them, the mesh's
        self._unseen = self.expect_frames + 1  # frames since a face went missing
        self._since_search = self.search_every  # search on the first frame

    def close(self) -> None:
        self.mesh.close()
        self._detector.close()

    def new_shot(self) -> None:
        """A shot cut (:mod:`face_filter.detector.cuts`): no face of the previous frame is
        expected, and the whole frame is searched now."""
        self._previous, self._previous_mesh = [], []
        self._unseen = self.expect_frames + 1
        self._since_search = self.search_every

    def _try(self, frame, region: Region, found: list) -> np.ndarray | None:
        """The landmarks of ``region`` if they are a face not already in ``found``."""
        if any(covers(face, region.cx, region.cy) for face in found):
            return None
        points = self.mesh.landmarks(frame, region)
        if points is None or any(same_face(points, face) for face in found):
            return None
        return points

    def refine(self, frame_rgb: np.ndarray, points: np.ndarray) -> np.ndarray:
        """A new face's landmarks on the region of its own landmarks, repeated until the region's
        side changes by under :data:`REFINE_TOLERANCE` (at most :data:`REFINE_STEPS` times):
        the fixed point that MediaPipe's tracking reaches over the next frames (module
        docstring); ``points`` unchanged when the landmark stage finds no face there."""
        region = region_of_landmarks(points)
        for _ in range(REFINE_STEPS):
            refined = self.mesh.landmarks(frame_rgb, region)
            if refined is None:
                break
            points, previous = refined, region
            region = region_of_landmarks(points)
            if abs(region.side - previous.side) < REFINE_TOLERANCE * previous.side:
                break
        return points

    def run(
        self, frame_rgb: np.ndarray, mesh_faces: list[np.ndarray]
    ) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """(the mesh's faces, new ones refined; the faces this pass adds) of one frame (module
        docstring), (478, 3) each, at most ``max_faces`` in all."""
        mesh_faces = [
            face
            if any(same_face(face, previous) for previous in self._previous_mesh)
            else self.refine(frame_rgb, face)
            for face in mesh_faces
        ]
        self._previous_mesh = mesh_faces
        found, added = list(mesh_faces), []
        for previous in self._previous:
            if len(found) >= self.max_faces:
                break
            if any(same_face(previous, face) for face in found):
                continue
            points = self._try(frame_rgb, region_of_landmarks(previous), found)
            if points is not None:
                found.append(points)
                added.append(points)
        # a face went missing: expected for expect_frames frames, searched for in each
        self._unseen = 0 if len(found) < len(self._previous) else self._unseen + 1
        self._since_search += 1
        due = self._unseen <= self.expect_frames or self._since_search >= self.search_every
        if due and len(found) < self.max_faces:
            self._since_search = 0
            for region in self._detector.regions(frame_rgb):
                if len(found) >= self.max_faces:
                    break
                points = self._try(frame_rgb, region, found)
                if points is not None:
                    points = self.refine(frame_rgb, points)
                    found.append(points)
                    added.append(points)
        self._previous = found
        return mesh_faces, added
