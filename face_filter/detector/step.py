"""The landmark detector's step: one face-mesh frame → the messages of every open face, as CDR
bytes (:class:`~face_filter.pipeline.step.Output`), what ``landmark_detector_node`` publishes.

For a frame's meshes (``FacesRecord.points``, (478, 3) u, v, z px each), the intrinsics and the
stamp: the faces get their ids (:class:`~face_filter.detector.association.FaceAssociator`), the
layout's points are measured (:func:`~face_filter.detector.geometry.measure`, face-size depth
prior ``ipd_m``), and the outputs are, in order: ``camera_info`` (the intrinsics used, when
asked), then per open face ``<faces_namespace>/<id>/landmarks/measured`` (x, y, z m) and
``.../landmarks/measured_2d`` (u, v px), all-NaN for an open face not seen in the frame, then
``<faces_namespace>/tracked`` (hri_msgs/IdsList of the open ids). The step sits in detector/
beside the association and geometry it drives (the package's entry points alone import
detector/).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from face_filter.core.faces import face_topic
from face_filter.detector.association import FaceAssociator
from face_filter.detector.command import MEASURED, MEASURED_2D, camera_info_cdr
from face_filter.detector.geometry import measure
from face_filter.io.cdr import CdrWriter
from face_filter.io.pointcloud_cdr import float32_cloud_cdr, pointcloud2_cdr
from face_filter.pipeline.step import Output

CAMERA_INFO = "camera_info"  # the node maps it onto its CameraInfo publisher, if any
PIXEL_FIELDS = ("u", "v")


def ids_list_cdr(ids: Sequence[str], stamp_ns: int, frame_id: str) -> bytes:
    """The CDR bytes of an hri_msgs/IdsList: header, ``string[] ids``."""
    writer = CdrWriter()
    writer.header(*divmod(int(stamp_ns), 1_000_000_000), frame_id)
    writer.uint32(len(ids))
    for face_id in ids:
        writer.string(face_id)
    return writer.bytes()


@dataclass(frozen=True)
class DetectionResult:
    """A frame's outputs (module docstring) and the ids of the faces open after it."""

    outputs: tuple[Output, ...]
    open_ids: tuple[str, ...]


class DetectionStep:
    """Face ids, measurement and messages of one frame after another (module docstring)."""

    def __init__(
        self,
        layout,
        gate: float,
        max_missed: int,
        ipd_m: float,
        faces_namespace: str,
        frame_id: str,
        camera_info: bool = False,
    ) -> None:
        self.layout = layout
        self.associator = FaceAssociator(gate, max_missed)
        self.ipd_m = ipd_m
        self.namespace = faces_namespace
        self.frame_id = frame_id
        self.camera_info = camera_info

    def reset(self) -> None:
        """Close every face (a restarted face mesh, a deactivation); new ids keep counting up."""
        self.associator.reset()

    def topic(self, face_id: str, name: str) -> str:
        return face_topic(self.namespace, face_id, name)

    @property
    def tracked_topic(self) -> str:
        return f"{self.namespace}/tracked"

    def process(self, meshes: Sequence[np.ndarray], camera, stamp_ns: int) -> DetectionResult:
        """One frame's face meshes seen through ``camera`` (``detector.geometry.Intrinsics``) at
        ``stamp_ns``."""
        ids = self.associator.step(list(meshes))
        metres, pixels = measure(meshes, self.layout, camera, self.ipd_m)
        open_ids = tuple(self.associator.open_ids())
        frame_id = self.frame_id
        sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
        outputs = []
        if self.camera_info:
            outputs.append(
                Output(CAMERA_INFO, camera_info_cdr(camera, stamp_ns, frame_id), stamp_ns)
            )
        n = self.layout.n_landmarks
        for face_id in open_ids:
            if face_id in ids:
                row = ids.index(face_id)
                points_m, points_px = metres[row], pixels[row]
            else:
                points_m, points_px = np.full((n, 3), np.nan), np.full((n, 2), np.nan)
            measured = pointcloud2_cdr(points_m, sec, nanosec, frame_id)
            flat = float32_cloud_cdr(
                np.asarray(points_px, dtype="<f4"), PIXEL_FIELDS, sec, nanosec, frame_id
            )
            outputs.append(Output(self.topic(face_id, MEASURED), measured, stamp_ns))
            outputs.append(Output(self.topic(face_id, MEASURED_2D), flat, stamp_ns))
        tracked = ids_list_cdr(open_ids, stamp_ns, frame_id)
        outputs.append(Output(self.tracked_topic, tracked, stamp_ns))
        return DetectionResult(tuple(outputs), open_ids)
